#include "cli/run_loop.hpp"
#include "cli/steady_watch.hpp"

#include <unistd.h>

#include <chrono>
#include <csignal>
#include <fstream>
#include <limits>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "cli/signals.hpp"
#include "engine/integrator.hpp"
#include "engine/scene_setup.hpp"
#include "io/checkpoint.hpp"
#include "io/contact_log_writer.hpp"
#include "io/h5md_writer.hpp"
#include "io/xdmf_writer.hpp"

namespace plugflow {

double wall_seconds() {
  using clock = std::chrono::steady_clock;
  return std::chrono::duration<double>(clock::now().time_since_epoch()).count();
}

namespace {
std::string hms(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--:--";
  const auto s = static_cast<long>(seconds);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%02ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  return buf;
}
}  // namespace

void write_run_state(const std::string& out_dir, const std::string& state) {
  const std::string path = out_dir + "/run_state", temporary = path + ".tmp";
  std::ofstream(temporary) << state << "\n";
  std::rename(temporary.c_str(), path.c_str());
}

RunLoop::RunLoop(Simulation& sim, const Scene& scene, std::string scene_toml, std::string out_dir, std::ostream& log,
                 std::unique_ptr<H5mdWriter> dump, std::unique_ptr<ContactLogWriter> contacts,
                 std::unique_ptr<SteadyWatch> steady)
    : sim_(sim), scene_(scene), scene_toml_(std::move(scene_toml)), out_dir_(std::move(out_dir)), log_(log),
      dump_(std::move(dump)), contacts_(std::move(contacts)), steady_(std::move(steady)),
      stderr_tty_(isatty(STDERR_FILENO) != 0) {}

void RunLoop::write_observables() {
  const Observables o = sim_.observe();
  dump_->write_observables(o);
  sim_.check_energy(o);
  if (steady_) steady_->add(o.step, o.time, o.kinetic_translational + o.kinetic_rotational, sim_.grains.mobile_count());
}

// run.until_steady: at the watch's check steps after the tilt, true once
// the flow has been steady for run.sample_time or has stopped.
bool RunLoop::steady_enough() {
  if (!steady_ || end_step() < 0 || sim_.step <= sim_.settings.tilt_step || !steady_->due(sim_.step)) return false;
  steady_->check(sim_.settings.tilt_step);
  if (!steady_->done()) return false;
  say("run.until_steady: " + steady_->verdict() + "; stopping at step " + std::to_string(sim_.step) + " (t = " +
      std::to_string(sim_.time()) + " tau), " + std::to_string(end_step() - sim_.step) +
      " steps before run.steps would end it");
  return true;
}

// Ended contacts go to the log when either end lies in the scene's band:
// after every step, so that the step's few rows pass through buffers that
// stay in the cache. (Drained at thermo rows only, the contacts of a
// thousand steps grew fresh vectors that cost 8000 page faults and their
// copies in 3000 steps of the features bench: bench/README.md, session 27.)
void RunLoop::drain_contacts() {
  if (!contacts_ || sim_.ended_contacts.empty()) return;
  in_band_.clear();
  for (const ContactEnd& c : sim_.ended_contacts) {
    const bool begin_in = c.begin_height >= scene_.contacts_zmin && c.begin_height <= scene_.contacts_zmax;
    const bool end_in = c.end_height >= scene_.contacts_zmin && c.end_height <= scene_.contacts_zmax;
    if (begin_in || end_in) in_band_.push_back(c);
  }
  contacts_->append(in_band_);
  sim_.ended_contacts.clear();
}

void RunLoop::flush_outputs() {
  drain_contacts();
  dump_->flush();
  if (contacts_) contacts_->flush();
}

RunLoop::~RunLoop() = default;

std::int64_t RunLoop::end_step() const {
  // While the pile settles the end is not known yet: steps count from the tilt.
  if (sim_.settings.tilt_step == std::numeric_limits<std::int64_t>::max()) return -1;
  return sim_.settings.tilt_step + scene_.steps;
}

void RunLoop::write_frame(const std::vector<double>& virial) {
  dump_->write_frame(sim_.step, sim_.time(), sim_.grains, virial);
  drain_contacts();
  if (contacts_) contacts_->flush();  // the contact log is flushed with the dump
  write_xdmf(out_dir_ + "/dump.xmf", "dump.h5", sim_.grains.size(), dump_->frame_times());
}

void RunLoop::say(const std::string& line) {
  std::cerr << (stderr_tty_ ? "\n" : "") << line << "\n";
  log_ << line << "\n" << std::flush;
}

void RunLoop::checkpoint(const std::string& why) {
  if (sim_.step == last_checkpoint_step_) return;
  // Everything up to this step reaches the files before the checkpoint names it.
  flush_outputs();
  const double start = wall_seconds();
  const std::string path = checkpoint_path(out_dir_, sim_.step);
  try {
    write_checkpoint(path, sim_, scene_toml_, contacts_ ? contacts_->rows() : 0);
  } catch (const CheckpointWriteError& e) {
    const std::vector<std::string> previous = list_checkpoints(out_dir_);
    throw CheckpointWriteError(std::string(e.what()) + "; " +
                                          (previous.empty() ? std::string("no earlier checkpoint exists")
                                                            : "the previous checkpoint " + previous.front() +
                                                                  " is intact") +
                                          "; the run stopped rather than go on without checkpoints");
  }
  prune_checkpoints(out_dir_, scene_.keep_checkpoints);
  last_checkpoint_step_ = sim_.step;
  wall_last_checkpoint_ = wall_seconds();
  std::ostringstream line;
  line << "checkpoint at step " << sim_.step << " (" << why << ", " << std::setprecision(3)
       << wall_last_checkpoint_ - start << " s): " << path;
  log_ << line.str() << "\n" << std::flush;
}

std::string RunLoop::checkpoint_due(std::int64_t step, double now) const {
  if (scene_.checkpoint_every > 0 && step % scene_.checkpoint_every == 0)
    return "every " + std::to_string(scene_.checkpoint_every) + " steps";
  const double cadence = 60.0 * scene_.checkpoint_minutes;
  if (cadence > 0 && now - wall_last_checkpoint_ >= cadence) return "wall-time cadence";
  return {};
}

bool RunLoop::progress_due(double now) const {
  return now - wall_last_progress_ >= (stderr_tty_ ? 1.0 : 10.0);
}

void RunLoop::progress(bool final) {
  const double now = wall_seconds();
  if (!final && !progress_due(now)) return;
  wall_last_progress_ = now;
  const double rate = static_cast<double>(sim_.step - step_start_) / std::max(1e-9, now - wall_start_);
  const std::int64_t end = end_step();
  const Observables o = sim_.observe();
  std::ostringstream line;
  line << "step " << sim_.step;
  if (end >= 0) line << "/" << end;
  line << std::setprecision(4) << "  t " << sim_.time() << " tau";
  if (end < 0) line << " (settling)";
  line << "  " << std::setprecision(3) << rate << " steps/s  ETA "
       << (end >= 0 ? hms(static_cast<double>(end - sim_.step) / rate) : std::string("after settling"))
       << "  KE " << std::setprecision(5) << o.kinetic_translational + o.kinetic_rotational << "  contacts "
       << sim_.last_measured.contacts << "  builds " << sim_.list.builds();
  const bool tty = stderr_tty_;
  std::cerr << (tty ? "\r" : "") << line.str() << (tty && !final ? "   " : "\n") << std::flush;
  log_ << line.str() << "\n" << std::flush;
}

RunOutcome RunLoop::run() {
  signals::install();  // idempotent; the commands install the handlers earlier
  write_run_state(out_dir_, "running");
  wall_start_ = wall_last_progress_ = wall_last_checkpoint_ = wall_seconds();
  step_start_ = sim_.step;
  std::vector<double> virial;
  if (sim_.step == 0) {
    dump_->write_frame(sim_.step, sim_.time(), sim_.grains,  // the virial in pieces: never 72 B per grain at once
                       [this](std::size_t first, std::size_t count, std::vector<double>& out) {
                         sim_.initial_virial(first, count, out);
                       });
    write_observables();
  }
  // A resume at the step where the run stopped as steady stops again.
  bool stop = steady_enough();
  const double loop_start = wall_seconds();
  while (!stop && (end_step() < 0 || sim_.step < end_step())) {
    const int sig = signals::stop_requested();
    if (sig && !sim_.ahead()) {
      checkpoint(std::string("signal ") + (sig == SIGINT ? "SIGINT" : "SIGTERM"));
      progress(true);
      std::ostringstream line;
      line << "stopped by " << (sig == SIGINT ? "SIGINT" : "SIGTERM") << " at step " << sim_.step
           << " after writing a checkpoint; continue with: plugflow resume " << out_dir_;
      say(line.str());
      write_run_state(out_dir_, "interrupted");
      return RunOutcome::interrupted;
    }
    const std::int64_t next = sim_.step + 1;
    const bool last = end_step() >= 0 && next == end_step();
    const bool dump = scene_.dump_every > 0 && next % scene_.dump_every == 0;
    const bool thermo = next % scene_.thermo_every == 0 || last;
    // A step whose end state nothing below reads may take the next step's
    // opening kick and drift in its own pass (Simulation::advance); a
    // signal, a checkpoint or a progress line that comes due waits for the
    // end of a plain step (at most one step later).
    // A thermo row alone is measured in the fused step (Simulation::observe
    // reads it then); while settling, or with run.until_steady, a row may
    // change the run (the tilt, the stop) and stays a plain step.
    const double now = wall_seconds();
    const bool looked_at = last || dump || sig != 0 || signals::checkpoint_requested() ||
                           !checkpoint_due(next, now).empty() || progress_due(now) ||
                           (thermo && (end_step() < 0 || steady_));
    sim_.advance(thermo || dump, dump ? &virial : nullptr, !looked_at);
    drain_contacts();
    if (thermo) write_observables();  // (after a fused step too: it measured this one)
    if (sim_.ahead()) continue;  // nothing below may look at this state
    if (dump) write_frame(virial);
    if (end_step() < 0 && thermo && settle_finished(sim_, scene_, kinetic_energy(sim_.grains).total())) {
      sim_.settings.tilt_step = sim_.step;
      std::ostringstream msg;
      msg << "pile settled at step " << sim_.step << " (t = " << sim_.time() << " tau); gravity tilted to "
          << scene_.angle_deg << " degrees; " << scene_.steps << " flow steps follow";
      say(msg.str());
    }
    if (const std::string why = checkpoint_due(sim_.step, wall_seconds()); !why.empty()) checkpoint(why);
    if (signals::take_checkpoint_request()) {
      checkpoint("SIGUSR1");
      say("checkpoint written on SIGUSR1 at step " + std::to_string(sim_.step) + "; the run goes on");
    }
    if (thermo) stop = steady_enough();
    progress(false);
  }
  loop_seconds_ = wall_seconds() - loop_start;
  checkpoint("end of run");
  flush_outputs();
  progress(true);
  write_run_state(out_dir_, "finished");
  return RunOutcome::finished;
}

}  // namespace plugflow

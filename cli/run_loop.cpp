#include "cli/run_loop.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "engine/integrator.hpp"
#include "engine/scene_setup.hpp"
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

RunLoop::RunLoop(Simulation& sim, const Scene& scene, const std::string& out_dir, std::ostream& log)
    : sim_(sim), scene_(scene), out_dir_(out_dir), log_(log) {
  dump_ = std::make_unique<H5mdWriter>(out_dir_ + "/dump.h5", sim_.box, sim_.grains.size());
}

RunLoop::~RunLoop() = default;

std::int64_t RunLoop::end_step() const {
  // While the pile settles the end is not known yet: steps count from the tilt.
  if (sim_.settings.tilt_step == std::numeric_limits<std::int64_t>::max()) return -1;
  return sim_.settings.tilt_step + scene_.steps;
}

void RunLoop::write_frame(const std::vector<double>& virial) {
  dump_->write_frame(sim_.step, sim_.time(), sim_.grains, virial);
  frame_times_.push_back(sim_.time());
  dump_->flush();
  write_xdmf(out_dir_ + "/dump.xmf", "dump.h5", sim_.grains.size(), frame_times_);
}

void RunLoop::write_thermo() { dump_->write_observables(sim_.observe()); }

void RunLoop::progress(bool final) {
  const double now = wall_seconds();
  if (!final && now - wall_last_progress_ < (isatty(STDERR_FILENO) ? 1.0 : 10.0)) return;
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
  const bool tty = isatty(STDERR_FILENO);
  std::cerr << (tty ? "\r" : "") << line.str() << (tty && !final ? "   " : "\n") << std::flush;
  log_ << line.str() << "\n" << std::flush;
}

void RunLoop::run() {
  wall_start_ = wall_last_progress_ = wall_seconds();
  step_start_ = sim_.step;
  std::vector<double> virial;
  if (sim_.step == 0) {
    write_frame(sim_.initial_virial);
    write_thermo();
  }
  while (end_step() < 0 || sim_.step < end_step()) {
    const std::int64_t next = sim_.step + 1;
    const bool dump = scene_.dump_every > 0 && next % scene_.dump_every == 0;
    const bool last = end_step() >= 0 && next == end_step();
    const bool thermo = next % scene_.thermo_every == 0 || last;
    sim_.advance(thermo || dump, dump ? &virial : nullptr);
    if (thermo) write_thermo();
    if (dump) write_frame(virial);
    if (end_step() < 0 && thermo) {
      if (settle_finished(sim_, scene_, kinetic_energy(sim_.grains).total())) {
        sim_.settings.tilt_step = sim_.step;
        std::ostringstream msg;
        msg << "pile settled at step " << sim_.step << " (t = " << sim_.time() << " tau); gravity tilted to "
            << scene_.angle_deg << " degrees; " << scene_.steps << " flow steps follow";
        std::cerr << (isatty(STDERR_FILENO) ? "\n" : "") << msg.str() << "\n";
        log_ << msg.str() << "\n";
      }
    }
    progress(false);
  }
  dump_->flush();
  progress(true);
}

}  // namespace plugflow

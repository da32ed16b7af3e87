#pragma once
// Drives a Simulation to the end of its scene: settling, tilt, flow, with
// the dump, observables, checkpoints, log and progress line at their
// cadences, and stops cleanly (with a checkpoint) on SIGTERM / SIGINT.
#include <cstdint>
#include <memory>
#include <ostream>
#include <string>

#include "engine/scene.hpp"
#include "engine/simulation.hpp"

namespace plugflow {

class H5mdWriter;
class ContactLogWriter;
class SteadyWatch;

enum class RunOutcome { finished, interrupted };

class RunLoop {
 public:
  // scene_toml: the resolved scene as written to DIR/scene.toml (it goes
  // into every checkpoint, so a resume can tell it is the same scene).
  // contacts: the contact log, or null when the scene does not log contacts.
  // steady: the run.until_steady watch (holding the rows so far on a
  // resume), or null when the scene runs its full steps.
  RunLoop(Simulation& sim, const Scene& scene, std::string scene_toml, std::string out_dir, std::ostream& log,
          std::unique_ptr<H5mdWriter> dump, std::unique_ptr<ContactLogWriter> contacts,
          std::unique_ptr<SteadyWatch> steady);
  ~RunLoop();
  // Runs until the scene's end or a stop signal; throws NumericalFailure,
  // and CheckpointWriteError when a checkpoint cannot be written.
  RunOutcome run();
  // Wall seconds of the stepping loop of the last run(): the steps with
  // their thermo rows, frames and periodic checkpoints, but neither the
  // step-0 output before it nor the end-of-run checkpoint after it (as
  // LAMMPS's "Loop time" leaves out its setup).
  double loop_seconds() const { return loop_seconds_; }

 private:
  void write_frame(const std::vector<double>& virial);
  void write_observables();
  bool steady_enough();
  void drain_contacts();
  void flush_outputs();
  void checkpoint(const std::string& why);
  void progress(bool final);
  bool progress_due(double now) const;  // a progress line is due at wall time now
  // Why a checkpoint is due after `step` at wall time now ("every N steps",
  // "wall-time cadence"), or "" if none is.
  std::string checkpoint_due(std::int64_t step, double now) const;
  void say(const std::string& line);
  std::int64_t end_step() const;

  Simulation& sim_;
  const Scene& scene_;
  std::string scene_toml_, out_dir_;
  std::ostream& log_;
  std::unique_ptr<H5mdWriter> dump_;
  std::unique_ptr<ContactLogWriter> contacts_;
  std::vector<ContactEnd> in_band_;  // drain_contacts(): kept between steps, so that a drain allocates nothing
  std::unique_ptr<SteadyWatch> steady_;
  double wall_start_ = 0, wall_last_progress_ = 0, wall_last_checkpoint_ = 0;
  double loop_seconds_ = 0;
  // Whether stderr is a terminal, asked once: the loop asks whether a
  // progress line is due every step, and isatty is a system call (1.2 to
  // 1.3 us on the benchmark VM, bench/README.md session 19).
  const bool stderr_tty_;
  std::int64_t step_start_ = 0, last_checkpoint_step_ = -1;
};

double wall_seconds();
// DIR/run_state: running, interrupted, finished or failed.
void write_run_state(const std::string& out_dir, const std::string& state);

}  // namespace plugflow

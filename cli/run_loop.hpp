#pragma once
// Drives a Simulation to the end of its scene: settling, tilt, flow, with
// the dump, observables, log and progress line at their cadences.
#include <cstdint>
#include <fstream>
#include <memory>
#include <string>

#include "engine/scene.hpp"
#include "engine/simulation.hpp"

namespace plugflow {

class H5mdWriter;

class RunLoop {
 public:
  RunLoop(Simulation& sim, const Scene& scene, const std::string& out_dir, std::ostream& log);
  ~RunLoop();
  // Runs until the scene's end; throws NumericalFailure.
  void run();

 private:
  void write_frame(const std::vector<double>& virial);
  void write_thermo();
  void progress(bool final);
  std::int64_t end_step() const;

  Simulation& sim_;
  const Scene& scene_;
  std::string out_dir_;
  std::ostream& log_;
  std::unique_ptr<H5mdWriter> dump_;
  std::vector<double> frame_times_;
  double wall_start_ = 0, wall_last_progress_ = 0;
  std::int64_t step_start_ = 0;
};

double wall_seconds();

}  // namespace plugflow

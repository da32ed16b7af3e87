#pragma once
// run.until_steady (SPEC 4, 5): the run loop feeds every observables row to
// a SteadyWatch, which applies the steady-state test of `plugflow-analyze
// steady` (analysis::classify_steady, the scene's [steady] thresholds) to
// the kinetic energy per mobile grain of the rows since the tilt, every
// check_every steps. The run is done when the flow has been steady for
// run.sample_time (the steady window reaches that long) or has come to rest
// (no_flow). The watch holds exactly the numbers the dump's observables
// hold, so a resume rebuilds it from dump.h5 and decides bit for bit as the
// uninterrupted run would have.
#include <cstdint>
#include <string>
#include <vector>

#include "analysis/steady_state.hpp"
#include "engine/scene.hpp"

namespace plugflow {

class SteadyWatch {
 public:
  explicit SteadyWatch(const Scene& scene);

  // One observables row: its step, time and total kinetic energy
  // (translational + rotational) over `mobile` grains.
  void add(std::int64_t step, double time, double kinetic, std::size_t mobile);
  // Rows up to and including `last_step` from a dump (resume), before the
  // writer cuts it back. InputError if the dump cannot be read.
  void load(const std::string& dump_path, std::int64_t last_step, std::size_t mobile);

  // True at the steps where the run loop asks (a multiple of thermo_every).
  bool due(std::int64_t step) const { return step % check_every_ == 0; }
  // Classifies the rows from tilt_step on; done() tells whether to stop.
  const analysis::SteadyResult& check(std::int64_t tilt_step);
  bool done() const;
  // Why the run stops, for the log (after done()).
  std::string verdict() const;

  std::int64_t check_every() const { return check_every_; }
  const analysis::SteadyTest& test() const { return test_; }

 private:
  analysis::SteadyTest test_;
  double sample_time_;
  std::int64_t check_every_;
  std::vector<std::int64_t> step_;
  std::vector<double> time_, ke_;
  analysis::SteadyResult last_;
  bool checked_ = false;
};


}  // namespace plugflow

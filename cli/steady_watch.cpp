#include "cli/steady_watch.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "analysis/observables_reader.hpp"

namespace plugflow {

SteadyWatch::SteadyWatch(const Scene& scene) : test_(analysis::steady_test_of(scene)), sample_time_(scene.sample_time) {
  test_.validate();
  // About ten checks per window, on observables rows: the classification
  // is linear in the rows, so this keeps it a negligible cost.
  const double rows_per_check = test_.window / 10.0 / (scene.dt * static_cast<double>(scene.thermo_every));
  check_every_ = scene.thermo_every * std::max<std::int64_t>(1, std::llround(std::floor(rows_per_check)));
}

void SteadyWatch::add(std::int64_t step, double time, double kinetic, std::size_t mobile) {
  if (!time_.empty() && !(time > time_.back())) return;  // as analysis::read_run_series
  step_.push_back(step);
  time_.push_back(time);
  ke_.push_back(kinetic / static_cast<double>(mobile));
}

void SteadyWatch::load(const std::string& dump_path, std::int64_t last_step, std::size_t mobile) {
  const analysis::ObservableTable obs =
      analysis::read_observables(dump_path, {"kinetic_translational", "kinetic_rotational"});
  const std::vector<double>& kt = obs["kinetic_translational"];
  const std::vector<double>& kr = obs["kinetic_rotational"];
  for (std::size_t i = 0; i < obs.rows(); ++i)
    if (obs.step[i] <= last_step) add(obs.step[i], obs.time[i], kt[i] + kr[i], mobile);
}

const analysis::SteadyResult& SteadyWatch::check(std::int64_t tilt_step) {
  const auto first = std::lower_bound(step_.begin(), step_.end(), tilt_step) - step_.begin();
  const std::vector<double> time(time_.begin() + first, time_.end()), ke(ke_.begin() + first, ke_.end());
  last_ = analysis::classify_steady(time, ke, test_);
  checked_ = true;
  return last_;
}

bool SteadyWatch::done() const {
  if (!checked_) return false;
  if (last_.cls == analysis::SteadyClass::no_flow) return true;
  // The steady window is built from whole windows; allow round-off of the sample times.
  return last_.cls == analysis::SteadyClass::steady && last_.t1 - last_.t0 >= sample_time_ * (1.0 - 1e-9);
}

std::string SteadyWatch::verdict() const {
  std::ostringstream s;
  if (last_.cls == analysis::SteadyClass::no_flow)
    s << "the grains came to rest (no_flow): kinetic energy per grain below " << test_.rest_energy << " m g d since t = "
      << last_.t0 << " tau";
  else
    s << "steady for " << last_.t1 - last_.t0 << " tau (window [" << last_.t0 << ", " << last_.t1
      << "] tau >= run.sample_time = " << sample_time_ << "; KE per grain " << last_.mean << " +- " << last_.mean_err
      << ")";
  return s.str();
}

}  // namespace plugflow

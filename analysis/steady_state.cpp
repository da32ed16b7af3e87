#include "analysis/steady_state.hpp"

#include "engine/scene.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "analysis/observables_reader.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analysis {
namespace {

struct Fit {
  double mean = 0, mean_err = 0, slope = 0, slope_err = 0;
  double t0 = 0, t1 = 0;
  std::size_t samples = 0;
  double relative_change() const {
    const double change = std::abs(slope) * (t1 - t0);
    if (change == 0) return 0;
    return mean > 0 ? change / mean : std::numeric_limits<double>::infinity();
  }
  double significance() const {
    if (slope_err > 0) return std::abs(slope) / slope_err;
    return slope == 0 ? 0 : std::numeric_limits<double>::infinity();
  }
};

// Samples [i0, i1) cut into `blocks` blocks of equal count (+-1); the block
// means (time, KE) fitted by a straight line; errors from the residuals.
Fit block_fit(const std::vector<double>& t, const std::vector<double>& e, std::size_t i0, std::size_t i1, int blocks) {
  Fit f;
  const std::size_t n = i1 - i0;
  f.samples = n;
  if (n == 0) return f;
  f.t0 = t[i0];
  f.t1 = t[i1 - 1];
  const std::size_t nb = std::min<std::size_t>(static_cast<std::size_t>(blocks), n);
  std::vector<double> tb(nb, 0.0), eb(nb, 0.0);
  for (std::size_t b = 0; b < nb; ++b) {
    const std::size_t lo = i0 + b * n / nb, hi = i0 + (b + 1) * n / nb;
    for (std::size_t i = lo; i < hi; ++i) tb[b] += t[i], eb[b] += e[i];
    tb[b] /= static_cast<double>(hi - lo);
    eb[b] /= static_cast<double>(hi - lo);
  }
  double mt = 0, me = 0;
  for (std::size_t b = 0; b < nb; ++b) mt += tb[b], me += eb[b];
  mt /= static_cast<double>(nb);
  me /= static_cast<double>(nb);
  f.mean = me;
  double sxx = 0, sxy = 0, see = 0;
  for (std::size_t b = 0; b < nb; ++b) {
    sxx += (tb[b] - mt) * (tb[b] - mt);
    sxy += (tb[b] - mt) * (eb[b] - me);
    see += (eb[b] - me) * (eb[b] - me);
  }
  if (nb >= 2) f.mean_err = std::sqrt(see / static_cast<double>(nb - 1) / static_cast<double>(nb));
  if (sxx > 0) {
    f.slope = sxy / sxx;
    if (nb >= 3) {
      double rss = 0;
      for (std::size_t b = 0; b < nb; ++b) {
        const double r = eb[b] - (me + f.slope * (tb[b] - mt));
        rss += r * r;
      }
      f.slope_err = std::sqrt(rss / static_cast<double>(nb - 2) / sxx);
    }
  }
  return f;
}

// Integrated autocorrelation time (tau) of the samples [i0, i1) about the
// straight line through them: dt (1/2 + sum_k rho(k)), summed while rho > 0.
double correlation_time(const std::vector<double>& t, const std::vector<double>& e, std::size_t i0, std::size_t i1) {
  const std::size_t n = i1 - i0;
  if (n < 4) return 0;
  double mt = 0, me = 0;
  for (std::size_t i = i0; i < i1; ++i) mt += t[i], me += e[i];
  mt /= static_cast<double>(n);
  me /= static_cast<double>(n);
  double sxx = 0, sxy = 0;
  for (std::size_t i = i0; i < i1; ++i) sxx += (t[i] - mt) * (t[i] - mt), sxy += (t[i] - mt) * (e[i] - me);
  const double b = sxx > 0 ? sxy / sxx : 0;
  std::vector<double> r(n);
  for (std::size_t i = 0; i < n; ++i) r[i] = e[i0 + i] - me - b * (t[i0 + i] - mt);
  double c0 = 0;
  for (double v : r) c0 += v * v;
  if (!(c0 > 0)) return 0;
  double sum = 0.5;
  for (std::size_t k = 1; k < n / 2; ++k) {
    double ck = 0;
    for (std::size_t i = 0; i + k < n; ++i) ck += r[i] * r[i + k];
    const double rho = ck / c0;
    if (rho <= 0) break;
    sum += rho;
  }
  return sum * (t[i1 - 1] - t[i0]) / static_cast<double>(n - 1);
}

// |change| < tolerance, or no significant trend and |change| < 2 tolerance:
// an insignificant trend alone does not pass a large change (a noisy window
// would otherwise pass whatever it does).
bool passes(const Fit& f, const SteadyTest& test) {
  const double change = f.relative_change();
  return change < test.tolerance || (f.significance() < test.sigmas && change < 2 * test.tolerance);
}

std::string fmt(double v) {
  std::ostringstream s;
  s << std::setprecision(4) << v;
  return s.str();
}

void fill(SteadyResult& r, const Fit& f, const SteadyTest& test) {
  r.t0 = f.t0;
  r.t1 = f.t1;
  r.samples = f.samples;
  r.windows = (f.t1 - f.t0) / test.window;
  r.mean = f.mean;
  r.mean_err = f.mean_err;
  r.slope = f.slope;
  r.slope_err = f.slope_err;
  r.relative_change = f.relative_change();
  r.significance = f.significance();
}

std::string trend_words(const Fit& f) {
  return "slope " + fmt(f.slope) + " +- " + fmt(f.slope_err) + " per tau (" + fmt(f.significance()) +
         " sigma), change " + fmt(100 * f.relative_change()) + "% across [" + fmt(f.t0) + ", " + fmt(f.t1) +
         "] tau, mean KE per grain " + fmt(f.mean) + " +- " + fmt(f.mean_err);
}

}  // namespace

const char* to_string(SteadyClass c) {
  switch (c) {
    case SteadyClass::no_flow: return "no_flow";
    case SteadyClass::steady: return "steady";
    case SteadyClass::unstable: return "unstable";
    case SteadyClass::undetermined: break;
  }
  return "undetermined";
}

void SteadyTest::validate() const {
  const auto bad = [](const std::string& what) { throw InputError("steady-state test: " + what); };
  if (!(window > 0) || !std::isfinite(window)) bad("window must be > 0 tau, got " + fmt(window));
  if (!(sigmas > 0)) bad("sigmas must be > 0, got " + fmt(sigmas));
  if (!(tolerance >= 0)) bad("tolerance must be >= 0, got " + fmt(tolerance));
  if (!(rest_energy >= 0)) bad("rest energy must be >= 0, got " + fmt(rest_energy));
  if (blocks < 3) bad("blocks must be >= 3, got " + std::to_string(blocks));
  if (!(min_windows >= 1)) bad("min_windows must be >= 1, got " + fmt(min_windows));
  if (!(accel_ratio >= 0)) bad("accel_ratio must be >= 0, got " + fmt(accel_ratio));
}

std::string SteadyTest::describe() const {
  std::ostringstream s;
  s << "kinetic energy per mobile grain (translational + rotational) after the tilt; window " << fmt(window)
    << " tau; needs >= " << fmt(min_windows) << " windows of flow and >= " << 2 * blocks
    << " samples per window, else undetermined. no_flow: every sample of the last window below " << fmt(rest_energy)
    << " m g d. steady: straight-line fit to the means of " << blocks
    << " equal blocks (slope error from the block residuals, which absorbs autocorrelation shorter than a block) "
       "over the last window: change across the window < "
    << fmt(100 * tolerance) << "% of the mean, or trend not significant (|slope| < " << fmt(sigmas)
    << " sigma) and change < " << fmt(200 * tolerance) << "%; the steady window is the longest trailing run of whole windows each passing that test, "
       "with means agreeing (within "
    << fmt(sigmas) << " sigma or " << fmt(100 * tolerance)
    << "%), and passing it as one stretch. unstable: the last window grows significantly (" << fmt(sigmas)
    << " sigma) and fails the steady test, the window before also grows significantly, and the last slope is not "
       "significantly below "
    << fmt(accel_ratio) << " x the slope of the window before. Otherwise undetermined.";
  return s.str();
}

namespace {
SteadyResult classify(const std::vector<double>& time, const std::vector<double>& ke, const SteadyTest& test) {
  if (time.size() != ke.size())
    throw std::invalid_argument("classify_steady: " + std::to_string(time.size()) + " times but " +
                                std::to_string(ke.size()) + " energies");
  for (std::size_t i = 1; i < time.size(); ++i)
    if (!(time[i] > time[i - 1])) throw std::invalid_argument("classify_steady: time does not increase at row " + std::to_string(i));
  SteadyResult r;
  r.test = test.describe();
  const std::size_t n = time.size();
  if (n == 0) {
    r.message = "undetermined: no kinetic-energy samples after the tilt";
    return r;
  }
  r.t_start = time.front();
  r.t_end = time.back();
  const double span = r.t_end - r.t_start;
  // First sample of the trailing stretch of k windows.
  const auto start_of = [&](double k) {
    const double lo = r.t_end - k * test.window;
    return static_cast<std::size_t>(std::lower_bound(time.begin(), time.end(), lo - 1e-9 * test.window) - time.begin());
  };
  const std::size_t last0 = start_of(1.0);
  const Fit last = block_fit(time, ke, last0, n, test.blocks);
  fill(r, last, test);
  const std::size_t need = 2 * static_cast<std::size_t>(test.blocks);
  if (n - last0 >= need) r.correlation_time = correlation_time(time, ke, last0, n);
  if (span < test.min_windows * test.window * (1 - 1e-9)) {
    r.message = "undetermined: run too short: " + fmt(span) + " tau of flow after the tilt, the test needs " +
                fmt(test.min_windows) + " windows of " + fmt(test.window) + " tau = " +
                fmt(test.min_windows * test.window) + " tau (run longer or pass a shorter --window)";
    return r;
  }
  if (n - last0 < need) {
    r.message = "undetermined: only " + std::to_string(n - last0) + " samples in the last window of " +
                fmt(test.window) + " tau, the test needs " + std::to_string(need) +
                " (write observables more often or pass a longer --window)";
    return r;
  }

  // no_flow: the whole last window below the rest energy.
  if (std::all_of(ke.begin() + static_cast<std::ptrdiff_t>(last0), ke.end(), [&](double e) { return e < test.rest_energy; })) {
    std::size_t j = last0;
    while (j > 0 && ke[j - 1] < test.rest_energy) --j;
    const Fit rest = block_fit(time, ke, j, n, test.blocks);
    fill(r, rest, test);
    r.cls = SteadyClass::no_flow;
    r.message = "no_flow: kinetic energy per grain below " + fmt(test.rest_energy) + " m g d since t = " + fmt(rest.t0) +
                " tau (" + fmt(r.windows) + " windows, to the end); " + trend_words(rest);
    return r;
  }

  if (passes(last, test)) {
    // Step back one window at a time while the added window passes the
    // trend test on its own, its mean agrees with the stretch's, and the
    // whole stretch passes the trend test.
    Fit best = last;
    for (int k = 2;; ++k) {
      if (r.t_end - k * test.window < r.t_start - 1e-9 * test.window) break;
      const std::size_t i0 = start_of(k), i1 = start_of(k - 1);
      const Fit added = block_fit(time, ke, i0, i1, test.blocks);
      const double diff = std::abs(added.mean - best.mean);
      const bool agrees = diff < test.sigmas * std::hypot(added.mean_err, best.mean_err) ||
                          diff < test.tolerance * std::abs(best.mean);
      if (!agrees || !passes(added, test)) break;
      const Fit f = block_fit(time, ke, i0, n, test.blocks);
      if (!passes(f, test)) break;
      best = f;
    }
    fill(r, best, test);
    r.cls = SteadyClass::steady;
    r.message = "steady over [" + fmt(best.t0) + ", " + fmt(best.t1) + "] tau (" + fmt(r.windows) + " windows): " +
                (best.relative_change() < test.tolerance ? "change below the tolerance"
                                                           : "no significant trend and change below twice the tolerance") + "; " +
                trend_words(best);
    return r;
  }

  if (last.slope > 0 && last.significance() >= test.sigmas) {
    // Sustained growth vs growth that dies out (approach to a plateau) or
    // that is not sustained at all (a fluctuation after a dip): the window
    // before must itself grow significantly, and the last window's slope must
    // not be significantly below accel_ratio times its slope.
    const Fit prev = block_fit(time, ke, start_of(2.0), last0, test.blocks);
    const bool prev_growing = prev.slope > 0 && prev.significance() >= test.sigmas;
    const bool slowing = test.accel_ratio * prev.slope - last.slope >=
                         test.sigmas * std::hypot(test.accel_ratio * prev.slope_err, last.slope_err);
    const std::string before = "slope " + fmt(prev.slope) + " +- " + fmt(prev.slope_err) + " per tau (" +
                               fmt(prev.significance()) + " sigma) over the window before";
    if (!prev_growing) {
      r.message = "undetermined: kinetic energy grows over the last window but not over the window before (" + before +
                  ", not significantly positive at " + fmt(test.sigmas) +
                  " sigma), so the growth is not sustained: run longer; " + trend_words(last);
      return r;
    }
    if (!slowing) {
      r.cls = SteadyClass::unstable;
      r.message = "unstable: kinetic energy keeps growing to the end; " + trend_words(last) + "; " + before;
      return r;
    }
    r.message = "undetermined: kinetic energy still growing but slowing down (slope " + fmt(prev.slope) + " then " +
                fmt(last.slope) + " per tau over the last two windows): run longer; " + trend_words(last);
    return r;
  }
  if (last.significance() < test.sigmas) {
    r.message = "undetermined: no significant trend over the last window, but its change of " +
                fmt(100 * last.relative_change()) + "% is above twice the tolerance (" + fmt(200 * test.tolerance) +
                "%): the kinetic energy fluctuates too much for a steady verdict; run longer or pass a longer "
                "--window; " +
                trend_words(last);
    return r;
  }
  const auto above = std::count_if(ke.begin() + static_cast<std::ptrdiff_t>(last0), ke.end(),
                                   [&](double e) { return !(e < test.rest_energy); });
  r.message = "undetermined: kinetic energy still decreasing, " + std::to_string(above) + " of " +
              std::to_string(n - last0) + " samples of the last window at or above the rest energy " +
              fmt(test.rest_energy) + " m g d (mean " + fmt(last.mean) + "): run longer; " + trend_words(last);
  return r;
}

}  // namespace

SteadyTest steady_test_of(const Scene& scene) {
  SteadyTest t;
  t.window = scene.steady_window;
  t.sigmas = scene.steady_sigmas;
  t.tolerance = scene.steady_tolerance;
  t.rest_energy = scene.steady_rest_energy;
  t.blocks = scene.steady_blocks;
  t.min_windows = scene.steady_min_windows;
  t.accel_ratio = scene.steady_accel_ratio;
  return t;
}

SteadyResult classify_steady(const std::vector<double>& time, const std::vector<double>& ke, const SteadyTest& test) {
  test.validate();
  SteadyResult r = classify(time, ke, test);
  // The block errors matter for a steady verdict and for a marginal trend;
  // say when blocks are too short for them to be trusted.
  const double block = test.window / test.blocks;
  const bool relies_on_errors = r.cls == SteadyClass::steady || r.significance < 2 * test.sigmas;
  if (r.correlation_time > 0 && block < 5 * r.correlation_time && relies_on_errors && r.cls != SteadyClass::no_flow)
    r.warning = "blocks of " + fmt(block) + " tau are shorter than 5 correlation times of the kinetic energy (" +
                fmt(r.correlation_time) + " tau): the errors are underestimated, pass a longer --window or fewer --blocks";
  return r;
}

void require_steady(const SteadyResult& r, const std::string& dir, const std::string& hint) {
  if (r.cls == SteadyClass::steady) return;
  throw InputError(dir + ": the run never reached steady state (" + to_string(r.cls) + ": " + r.message + ")" +
                   (hint.empty() ? "" : "; " + hint));
}

RunSeries read_run_series(const std::string& dir) {
  const std::string dump = (std::filesystem::path(dir) / "dump.h5").string();
  const ObservableTable obs = read_observables(dump, {"angle_deg", "kinetic_translational", "kinetic_rotational"});
  RunSeries out;
  if (obs.rows() == 0) throw InputError(dump + ": has no complete observables row");
  std::size_t mobile = 0;
  if (read_frame_index(dump).frames() > 0) {
    mobile = mobile_grain_count(dump);
  } else {
    const std::string scene = (std::filesystem::path(dir) / "scene.toml").string();
    if (!std::filesystem::exists(scene))
      throw InputError(dump + ": has no frame to count the mobile grains, and " + scene + " is missing");
    mobile = static_cast<std::size_t>(std::max<std::int64_t>(0, read_scene(scene).scene.pile_count));
  }
  if (mobile == 0) throw InputError(dump + ": no mobile grains, so no kinetic energy per grain");
  out.mobile = mobile;
  const std::vector<double>& angle = obs["angle_deg"];
  const std::vector<double>& kt = obs["kinetic_translational"];
  const std::vector<double>& kr = obs["kinetic_rotational"];
  out.angle_deg = angle.back();
  std::size_t first = obs.rows() - 1;
  while (first > 0 && angle[first - 1] == out.angle_deg) --first;
  if (first > 0) --first;  // the row at which gravity tilted (observed before the tilt)
  out.t_tilt = obs.time[first];
  for (std::size_t i = first; i < obs.rows(); ++i) {
    if (!out.time.empty() && !(obs.time[i] > out.time.back())) continue;
    out.time.push_back(obs.time[i]);
    out.kinetic_per_grain.push_back((kt[i] + kr[i]) / static_cast<double>(mobile));
  }
  return out;
}

SteadyResult classify_run(const std::string& dir, const SteadyTest& test) {
  const RunSeries s = read_run_series(dir);
  return classify_steady(s.time, s.kinetic_per_grain, test);
}

}  // namespace plugflow::analysis

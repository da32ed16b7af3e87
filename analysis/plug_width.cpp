#include "analysis/plug_width.hpp"

#include <Eigen/Dense>
#include <unsupported/Eigen/NonLinearOptimization>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>

#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analysis {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;

double median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  const std::size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + mid));
  return m;
}

// Residual functor for Eigen's (unsupported) LevenbergMarquardt: residual
// sqrt(w) (model - y), in the solver's coordinates q (q = log p for the
// positive parameters).
struct LmFunctor {
  const CurveModel& model;
  const std::vector<double>& x;
  const std::vector<double>& y;
  const std::vector<double>& sw;  // sqrt(weight)
  const std::vector<bool>& positive;
  int n;

  int inputs() const { return n; }
  int values() const { return static_cast<int>(x.size()); }

  std::vector<double> to_params(const Eigen::VectorXd& q) const {
    std::vector<double> p(n);
    for (int j = 0; j < n; ++j) p[j] = positive[j] ? std::exp(q[j]) : q[j];
    return p;
  }
  int operator()(const Eigen::VectorXd& q, Eigen::VectorXd& f) const {
    const auto p = to_params(q);
    std::vector<double> grad(n);
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double v = model(p, x[i], grad);
      f[static_cast<Eigen::Index>(i)] = std::isfinite(v) ? sw[i] * (v - y[i]) : 1e150;
    }
    return 0;
  }
  int df(const Eigen::VectorXd& q, Eigen::MatrixXd& jac) const {
    const auto p = to_params(q);
    std::vector<double> grad(n);
    for (std::size_t i = 0; i < x.size(); ++i) {
      model(p, x[i], grad);
      for (int j = 0; j < n; ++j) {
        const double g = positive[j] ? grad[j] * p[j] : grad[j];
        jac(static_cast<Eigen::Index>(i), j) = std::isfinite(g) ? sw[i] * g : 0.0;
      }
    }
    return 0;
  }
};

}  // namespace

CurveFit fit_curve(const CurveModel& model, const std::vector<double>& x, const std::vector<double>& y,
                   const std::vector<double>& err, std::vector<double> p0, const std::vector<bool>& positive_in) {
  const int n = static_cast<int>(p0.size());
  const std::size_t m = x.size();
  CurveFit fit;
  fit.params = p0;
  fit.errors.assign(n, kNaN);
  fit.covariance.assign(n, std::vector<double>(n, kNaN));
  if (m < static_cast<std::size_t>(n) || n == 0) return fit;

  std::vector<bool> positive = positive_in;
  positive.resize(n, false);
  // Weights.
  std::vector<double> w(m, 1.0), positive_w;
  for (std::size_t i = 0; i < m; ++i)
    if (i < err.size() && err[i] > 0 && std::isfinite(err[i])) positive_w.push_back(1.0 / (err[i] * err[i]));
  fit.weighted = !positive_w.empty();
  if (fit.weighted) {
    const double fill = median(positive_w);
    for (std::size_t i = 0; i < m; ++i)
      w[i] = (i < err.size() && err[i] > 0 && std::isfinite(err[i])) ? 1.0 / (err[i] * err[i]) : fill;
  }
  std::vector<double> sw(m);
  for (std::size_t i = 0; i < m; ++i) sw[i] = std::sqrt(w[i]);

  LmFunctor functor{model, x, y, sw, positive, n};
  Eigen::VectorXd q(n);
  for (int j = 0; j < n; ++j) q[j] = positive[j] ? std::log(std::max(p0[j], 1e-300)) : p0[j];
  Eigen::LevenbergMarquardt<LmFunctor> lm(functor);
  lm.parameters.ftol = 1e-14;
  lm.parameters.xtol = 1e-14;
  lm.parameters.maxfev = 400 * (n + 1);
  const auto status = lm.minimize(q);
  fit.status = static_cast<int>(status);
  using namespace Eigen::LevenbergMarquardtSpace;
  fit.converged = status == RelativeReductionTooSmall || status == RelativeErrorTooSmall ||
                  status == RelativeErrorAndReductionTooSmall || status == CosinusTooSmall ||
                  status == FtolTooSmall || status == XtolTooSmall || status == GtolTooSmall;
  fit.params = functor.to_params(q);

  // Residuals, chi^2 and the covariance in the parameters themselves.
  Eigen::MatrixXd jac(static_cast<Eigen::Index>(m), n);
  std::vector<double> grad(n);
  fit.residuals.resize(m);
  fit.chi2 = 0.0;
  for (std::size_t i = 0; i < m; ++i) {
    const double v = model(fit.params, x[i], grad);
    fit.residuals[i] = y[i] - v;
    fit.chi2 += w[i] * fit.residuals[i] * fit.residuals[i];
    for (int j = 0; j < n; ++j) jac(static_cast<Eigen::Index>(i), j) = sw[i] * grad[j];
  }
  if (!std::isfinite(fit.chi2)) fit.converged = false;
  fit.dof = static_cast<int>(m) - n;
  if (fit.dof <= 0) return fit;
  fit.reduced_chi2 = fit.chi2 / fit.dof;
  const Eigen::MatrixXd jtj = jac.transpose() * jac;
  Eigen::FullPivLU<Eigen::MatrixXd> lu(jtj);
  if (!jac.allFinite() || !lu.isInvertible()) return fit;
  const Eigen::MatrixXd cov = lu.inverse() * fit.reduced_chi2;
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b < n; ++b) fit.covariance[a][b] = cov(a, b);
    fit.errors[a] = cov(a, a) >= 0 ? std::sqrt(cov(a, a)) : kNaN;
  }
  return fit;
}

double predicted_plug_width(double A, double ell, double angle_deg) {
  return A * (1.0 - std::exp(-1.0)) / (ell * std::sin(angle_deg * kPi / 180.0));
}

PlugWidth measure_plug(const ProfileTable& table, const PlugOptions& options) {
  table.require({"z", "phi", "gdot"});
  const auto& zc = table.column("z");
  const auto& phic = table.column("phi");
  const auto& gdc = table.column("gdot");
  const auto phi_errc = table.column_or_zero("phi_err");
  const auto gdot_errc = table.column_or_zero("gdot_err");

  // Slabs in increasing z, with finite z and phi.
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < table.rows(); ++i)
    if (std::isfinite(zc[i]) && std::isfinite(phic[i])) order.push_back(i);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return zc[a] < zc[b]; });
  std::vector<double> z, phi, phi_err, gdot, gdot_err;
  for (std::size_t i : order) {
    z.push_back(zc[i]);
    phi.push_back(phic[i]);
    phi_err.push_back(phi_errc[i]);
    gdot.push_back(gdc[i]);
    gdot_err.push_back(gdot_errc[i]);
  }
  if (z.size() < 6) throw InputError(table.source + ": too few slabs (" + std::to_string(z.size()) + ") for a plug width");

  PlugWidth out;
  out.shear_fraction = options.shear_fraction;
  // Free surface.
  const double phi_max = *std::max_element(phi.begin(), phi.end());
  if (!(phi_max > 0)) throw InputError(table.source + ": column `phi` has no positive volume fraction");
  std::vector<double> dense;
  for (double p : phi)
    if (p >= 0.5 * phi_max) dense.push_back(p);
  out.phi_bulk = median(dense);
  const double half = 0.5 * out.phi_bulk;
  std::size_t top = z.size();
  for (std::size_t i = z.size(); i-- > 0;)
    if (phi[i] >= half) {
      top = i;
      break;
    }
  if (top + 1 < z.size())
    out.surface = z[top] + (phi[top] - half) / (phi[top] - phi[top + 1]) * (z[top + 1] - z[top]);
  else
    out.surface = z[top];

  // tanh step below the surface.
  std::vector<double> fz, fphi, ferr;
  for (std::size_t i = 0; i < z.size(); ++i)
    if (z[i] >= options.base_margin && z[i] <= out.surface - options.surface_margin) {
      fz.push_back(z[i]);
      fphi.push_back(phi[i]);
      ferr.push_back(phi_err[i]);
    }
  if (fz.size() < 6)
    throw InputError(table.source + ": only " + std::to_string(fz.size()) + " slabs between z = " +
                     std::to_string(options.base_margin) + " and " + std::to_string(out.surface - options.surface_margin) +
                     " below the free surface; need at least 6 for the volume-fraction step fit");
  const CurveModel step = [](const std::vector<double>& p, double x, std::vector<double>& g) {
    const double u = (x - p[2]) / p[3];
    const double t = std::tanh(u);
    const double sech2 = 1.0 - t * t;
    g[0] = 1.0;
    g[1] = t;
    g[2] = -p[1] * sech2 / p[3];
    g[3] = -p[1] * sech2 * u / p[3];
    return p[0] + p[1] * t;
  };
  // Start: best (z0, s) on a grid, a and b by linear least squares.
  std::vector<double> best{median(fphi), 0.0, 0.5 * (fz.front() + fz.back()), 2.0};
  double best_sse = std::numeric_limits<double>::infinity();
  for (std::size_t k = 1; k + 1 < fz.size(); ++k)
    for (double s : {0.5, 1.0, 2.0, 4.0, 8.0}) {
      double s1 = 0, st = 0, stt = 0, sy = 0, sty = 0;
      for (std::size_t i = 0; i < fz.size(); ++i) {
        const double t = std::tanh((fz[i] - fz[k]) / s);
        s1 += 1;
        st += t;
        stt += t * t;
        sy += fphi[i];
        sty += t * fphi[i];
      }
      const double det = s1 * stt - st * st;
      if (std::abs(det) < 1e-12) continue;
      const double a = (stt * sy - st * sty) / det, b = (s1 * sty - st * sy) / det;
      double sse = 0;
      for (std::size_t i = 0; i < fz.size(); ++i) {
        const double r = fphi[i] - a - b * std::tanh((fz[i] - fz[k]) / s);
        sse += r * r;
      }
      if (sse < best_sse) {
        best_sse = sse;
        best = {a, b, fz[k], s};
      }
    }
  const CurveFit fit = fit_curve(step, fz, fphi, ferr, best, {false, false, false, true});
  out.z0 = fit.params[2];
  out.z0_err = fit.errors[2];
  out.step_width = fit.params[3];
  out.step_low = fit.params[0] - fit.params[1];
  out.step_high = fit.params[0] + fit.params[1];
  out.step_chi2 = fit.chi2;
  out.step_dof = fit.dof;
  const double range = fz.back() - fz.front();
  out.step_found = fit.converged && out.z0 >= fz.front() && out.z0 <= fz.back() && out.step_width < 0.5 * range &&
                   std::isfinite(fit.errors[1]) && std::abs(fit.params[1]) > 2.0 * fit.errors[1];
  if (out.step_found) {
    out.w_phi = out.surface - out.z0;
    const double e0 = std::isfinite(out.z0_err) ? out.z0_err : 0.0;
    out.w_phi_err = std::sqrt(out.step_width * out.step_width + e0 * e0);
  } else {
    out.w_phi = 0.0;
    out.w_phi_err = kNaN;
  }
  // Shear rate, signed: shear in the downhill flow is positive, so the
  // negative values of the 5-slab slope that reaches into the empty slabs
  // above the surface are not shear. Only slabs below the surface count.
  std::size_t below = 0;  // slabs with z < surface
  while (below < z.size() && z[below] < out.surface) ++below;
  const auto gd = [&](std::size_t i) { return std::isfinite(gdot[i]) ? gdot[i] : 0.0; };
  double gmax = 0.0;
  std::size_t imax = below;
  for (std::size_t i = 0; i < below; ++i)
    if (gd(i) > gmax) gmax = gd(i), imax = i;
  out.gdot_max = gmax;
  out.z_gdot_max = imax < below ? z[imax] : kNaN;
  const double thr = options.shear_fraction * gmax;
  // Shear counts only where it is resolved: a largest gdot within
  // kShearSigmas of its error is the noise of a packing at rest.
  const double gmax_err = imax < below && std::isfinite(gdot_err[imax]) ? gdot_err[imax] : 0.0;
  out.gdot_max_err = gmax_err;
  out.shear_found = gmax > 0 && imax < below && gmax > kShearSigmas * gmax_err;
  if (out.shear_found) {
    // Top of the shearing region: from the maximum up, the slabs with
    // gdot >= thr; z_shear interpolated to where gdot crosses thr above the
    // last of them (the first slab, walking down from the surface, from
    // which gdot stays >= thr down to its maximum).
    std::size_t top_slab = imax;
    while (top_slab + 1 < below && gd(top_slab + 1) >= thr) ++top_slab;
    out.z_shear = z[top_slab];
    if (top_slab + 1 < below) {
      const double gi = gd(top_slab), gj = gd(top_slab + 1);
      if (gi > gj) out.z_shear = z[top_slab] + (gi - thr) / (gi - gj) * (z[top_slab + 1] - z[top_slab]);
    }
  } else {
    out.z_shear = out.surface;  // no positive shear below the surface: nothing to measure
  }
  out.w_shear = out.shear_found ? out.surface - out.z_shear : kNaN;

  // Flowing layer: below the volume-fraction step if there is one, else
  // below the top of the shearing region, else the whole slab.
  if (out.step_found) {
    out.h = out.surface - out.w_phi;
    out.h_source = "phi";
  } else if (out.shear_found) {
    out.h = out.surface - out.w_shear;
    out.h_source = "shear";
  } else {
    out.h = out.surface;
    out.h_source = "surface";
  }
  return out;
}

PlugWidth measure_plug(const std::string& run_dir, const PlugOptions& options) {
  const ProfileTable table = read_profiles(run_dir);
  const std::string scene_path = (std::filesystem::path(run_dir) / "scene.toml").string();
  if (!std::filesystem::exists(scene_path))
    throw InputError(scene_path + ": no such file; the plug prediction needs the run's scene");
  const Scene scene = read_scene(scene_path).scene;
  PlugWidth out = measure_plug(table, options);
  out.w_predicted = predicted_plug_width(scene.contact.cohesion_A, scene.contact.cohesion_ell, scene.angle_deg);
  return out;
}

}  // namespace plugflow::analysis

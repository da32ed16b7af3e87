#include "analysis/rheology.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analysis {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;

double pow15(double u) { return u > 0 ? u * std::sqrt(u) : 0.0; }

// Modified profile, written so that it stays accurate when G is large
// (kappa -> 0 at fixed beta, the viscous limit): with m = sqrt(kappa) G,
// a = sqrt(m^2 + c h), b = sqrt(m^2 + c (h - z)), alpha = a - m, delta = b - m
// (computed as c h/(a + m) and c (h - z)/(b + m)),
//   v = (z/sqrt(kappa)) [m (alpha + delta) + (2/3)(alpha^2 + alpha delta + delta^2)] / (a + b),
// which is the closed form of the header with the cancellation of its two
// terms done by hand. For m < 0 there is no cancellation and the closed form
// is used as printed.
double modified_value(double z, double h, double c, double K, double B) {
  const double sK = std::sqrt(K);
  const double m = B / (2.0 * sK);
  const double hz = std::max(h - z, 0.0);
  const double a = std::sqrt(m * m + c * h), b = std::sqrt(m * m + c * hz);
  if (m < 0) return 2.0 / (3.0 * c * sK) * (a * a * a - b * b * b) - B / (2.0 * K) * z;
  const double alpha = c * h / (a + m), delta = c * hz / (b + m);
  return z / sK * (m * (alpha + delta) + 2.0 / 3.0 * (alpha * alpha + alpha * delta + delta * delta)) / (a + b);
}

// The profile and its gradient in (kappa, beta), by central differences of
// the accurate form above (relative steps 1e-6: gradients good to ~1e-10).
// The kappa step has a floor, 1e-9 beta^2/(c h), so that the gradient stays
// meaningful when kappa reaches its bound 0; there it is one-sided.
double modified_with_grad(double z, double h, double c, double K, double B, double* dK, double* dB) {
  const double v = modified_value(z, h, c, K, B);
  if (dK) {
    const double e = std::max(1e-6 * K, 1e-9 * B * B / (c * std::max(h, 1e-300)));
    if (K - e > 0)
      *dK = (modified_value(z, h, c, K + e, B) - modified_value(z, h, c, K - e, B)) / (2.0 * e);
    else
      *dK = (modified_value(z, h, c, K + e, B) - v) / e;
  }
  if (dB) {
    const double e = 1e-6 * std::max(std::abs(B), std::sqrt(K * c * std::max(h, 1e-300)));
    *dB = (modified_value(z, h, c, K, B + e) - modified_value(z, h, c, K, B - e)) / (2.0 * e);
  }
  return v;
}

double omega_at(double z, double h, double c, double K, double B) {
  return B / (K * modified_bagnold_shear_rate(z, h, c, K, B));
}

// Weighted linear least squares of s = kappa gd^2 + beta gd (+ sigma_c) with
// kappa, beta >= 0: the unconstrained fit if it is feasible, else the best of
// the fits with kappa and/or beta held at 0 (for two bounded parameters the
// four active sets are all there is, so this is the constrained optimum).
LocalLawFit fit_local_law(const std::vector<double>& gd, const std::vector<double>& s, const std::vector<double>& err,
                          bool with_sigma_c) {
  LocalLawFit out;
  out.with_sigma_c = with_sigma_c;
  const int n = with_sigma_c ? 3 : 2;
  const int m = static_cast<int>(gd.size());
  out.points = m;
  out.dof = m - n;
  out.kappa_err = out.beta_err = out.sigma_c_err = kNaN;
  out.valid = false;
  if (m < n) {
    out.kappa = out.beta = out.sigma_c = kNaN;
    out.invalid = "fewer points (" + std::to_string(m) + ") than parameters";
    return out;
  }
  bool weighted = false;
  for (double e : err) weighted = weighted || (e > 0 && std::isfinite(e));
  std::vector<double> pos_w;
  for (int i = 0; i < m; ++i)
    if (err[i] > 0 && std::isfinite(err[i])) pos_w.push_back(1.0 / (err[i] * err[i]));
  std::sort(pos_w.begin(), pos_w.end());
  const double fill = pos_w.empty() ? 1.0 : pos_w[pos_w.size() / 2];
  Eigen::VectorXd y(m), w(m);
  for (int i = 0; i < m; ++i) {
    y[i] = s[i];
    w[i] = weighted ? ((err[i] > 0 && std::isfinite(err[i])) ? 1.0 / (err[i] * err[i]) : fill) : 1.0;
  }
  // Candidate active sets: {kappa free, beta free}.
  struct Candidate {
    bool ok = false;
    double chi2 = std::numeric_limits<double>::infinity();
    std::array<double, 3> p{0, 0, 0}, e{kNaN, kNaN, kNaN};
    bool kappa_free = true, beta_free = true;
    int dof = 0;
  };
  Candidate best;
  for (int set = 0; set < 4; ++set) {
    Candidate c;
    c.kappa_free = (set & 1) == 0;
    c.beta_free = (set & 2) == 0;
    std::vector<int> cols;  // 0 kappa, 1 beta, 2 sigma_c
    if (c.kappa_free) cols.push_back(0);
    if (c.beta_free) cols.push_back(1);
    if (with_sigma_c) cols.push_back(2);
    const int k = static_cast<int>(cols.size());
    c.dof = m - k;
    Eigen::VectorXd r = y;
    Eigen::MatrixXd cov;
    if (k > 0) {
      Eigen::MatrixXd X(m, k);
      for (int i = 0; i < m; ++i)
        for (int j = 0; j < k; ++j) X(i, j) = cols[j] == 0 ? gd[i] * gd[i] : cols[j] == 1 ? gd[i] : 1.0;
      const Eigen::MatrixXd XtW = X.transpose() * w.asDiagonal();
      Eigen::FullPivLU<Eigen::MatrixXd> lu(XtW * X);
      if (!lu.isInvertible()) continue;
      const Eigen::VectorXd p = lu.solve(XtW * y);
      r = y - X * p;
      for (int j = 0; j < k; ++j) c.p[cols[j]] = p[j];
      cov = lu.inverse();
      const double chi2 = (r.array() * r.array() * w.array()).sum();
      if (c.dof > 0)
        for (int j = 0; j < k; ++j) c.e[cols[j]] = std::sqrt(std::max(cov(j, j) * chi2 / c.dof, 0.0));
    }
    if (c.p[0] < 0 || c.p[1] < 0) continue;  // infeasible
    c.chi2 = (r.array() * r.array() * w.array()).sum();
    c.ok = true;
    if (!best.ok || c.chi2 < best.chi2) best = c;
  }
  if (!best.ok) {
    out.kappa = out.beta = out.sigma_c = kNaN;
    out.invalid = "singular normal equations (all shear rates alike?)";
    return out;
  }
  out.kappa = best.p[0];
  out.beta = best.p[1];
  out.sigma_c = with_sigma_c ? best.p[2] : 0.0;
  out.kappa_err = best.e[0];
  out.beta_err = best.e[1];
  out.sigma_c_err = with_sigma_c ? best.e[2] : 0.0;
  out.kappa_at_bound = !best.kappa_free;
  out.beta_at_bound = !best.beta_free;
  out.chi2 = best.chi2;
  out.dof = best.dof;
  if (out.dof > 0) out.reduced_chi2 = out.chi2 / out.dof;
  std::string why;
  const auto add = [&](const std::string& w2) { why += (why.empty() ? "" : "; ") + w2; };
  if (out.kappa_at_bound) add("kappa at its bound 0");
  if (out.beta_at_bound) add("beta at its bound 0");
  if (best.kappa_free && !(out.kappa_err <= std::abs(out.kappa))) add("relative error of kappa above 1");
  if (best.beta_free && !(out.beta_err <= std::abs(out.beta))) add("relative error of beta above 1");
  out.valid = why.empty();
  out.invalid = why;
  return out;
}

// A fit of `names` is valid when it converged, has finite errors, no
// parameter flagged positive sits at its bound 0 (p < 1e-6 err: the log
// parameter ran off to -inf) and no relative error exceeds 1. Returns why not
// ("" when valid).
std::string fit_problems(const CurveFit& f, const std::vector<std::string>& names, const std::vector<bool>& positive,
                         std::vector<bool>* at_bound = nullptr) {
  std::string why;
  const auto add = [&](const std::string& w) { why += (why.empty() ? "" : "; ") + w; };
  if (!f.converged) add("did not converge (Eigen status " + std::to_string(f.status) + ")");
  if (at_bound) at_bound->assign(names.size(), false);
  for (std::size_t j = 0; j < names.size(); ++j) {
    const double p = f.params[j], e = f.errors[j];
    if (j < positive.size() && positive[j] && !(p > 1e-6 * e) && std::isfinite(e)) {
      add(names[j] + " at its bound 0");
      if (at_bound) (*at_bound)[j] = true;
    } else if (j < positive.size() && positive[j] && !(p > 1e-300)) {
      add(names[j] + " at its bound 0");
      if (at_bound) (*at_bound)[j] = true;
    } else if (!std::isfinite(e)) {
      add("no finite error for " + names[j]);
    } else if (e > std::abs(p)) {
      add("relative error of " + names[j] + " above 1");
    }
  }
  return why;
}

}  // namespace

double bagnold_velocity(double z, double h, double c, double kappa) {
  return 2.0 / 3.0 * std::sqrt(c / kappa) * (pow15(h) - pow15(h - z));
}

double modified_bagnold_velocity(double z, double h, double c, double kappa, double beta) {
  return modified_with_grad(z, h, c, kappa, beta, nullptr, nullptr);
}

double modified_bagnold_shear_rate(double z, double h, double c, double kappa, double beta) {
  const double G = beta / (2.0 * kappa);
  const double q = c * std::max(h - z, 0.0) / kappa;
  const double root = std::sqrt(G * G + q);
  return G > 0 ? q / (G + root) : root - G;  // the same, without cancellation for G > 0
}

RheologyFit fit_rheology(const ProfileTable& table, double h, double angle_deg, double g,
                         const RheologyOptions& options) {
  table.require({"z", "phi", "vx", "gdot", "sxz"});
  const auto& zc = table.column("z");
  const auto& phic = table.column("phi");
  const auto& vxc = table.column("vx");
  const auto& gdc = table.column("gdot");
  const auto& sxzc = table.column("sxz");
  const auto vx_errc = table.column_or_zero("vx_err");
  const auto sxz_errc = table.column_or_zero("sxz_err");

  RheologyFit out;
  out.h = h;
  out.angle_deg = angle_deg;
  out.g = g;
  std::vector<std::size_t> layer;
  for (std::size_t i = 0; i < table.rows(); ++i)
    if (zc[i] > 0 && zc[i] < h && std::isfinite(vxc[i]) && std::isfinite(phic[i])) layer.push_back(i);
  std::sort(layer.begin(), layer.end(), [&](std::size_t a, std::size_t b) { return zc[a] < zc[b]; });
  if (layer.size() < 4)
    throw InputError(table.source + ": only " + std::to_string(layer.size()) + " slabs in the flowing layer 0 < z < h = " +
                     std::to_string(h) + "; need at least 4 for the Bagnold fits");
  double phi_sum = 0;
  for (std::size_t i : layer) {
    out.z.push_back(zc[i]);
    out.vx.push_back(vxc[i]);
    out.vx_err.push_back(vx_errc[i]);
    phi_sum += phic[i];
  }
  out.phi_mean = phi_sum / static_cast<double>(layer.size());
  out.rho = 6.0 / kPi * out.phi_mean;
  out.c = out.rho * g * std::sin(angle_deg * kPi / 180.0);
  const double c = out.c;
  if (!(c > 0)) throw InputError(table.source + ": c = rho g sin(theta) is not positive; the Bagnold fits need a tilt and gravity");
  // A run at rest has shear rates of noise only: no layer to fit.
  double gdot_max = 0;
  for (std::size_t i : layer)
    if (std::isfinite(gdc[i])) gdot_max = std::max(gdot_max, gdc[i]);
  out.gdot_max = gdot_max;
  if (!(gdot_max >= options.min_shear_rate))
    throw InputError(table.source + ": no flowing layer to fit: the largest shear rate in 0 < z < h = " +
                     std::to_string(h) + " is " + std::to_string(gdot_max) + " per tau, below the flow threshold " +
                     std::to_string(options.min_shear_rate) +
                     " (--min-shear-rate); the grains are at rest (see `plugflow-analyze steady`: no_flow)");

  // Bagnold: start from the exact linear solution in sqrt(c/kappa).
  double num = 0, den = 0;
  for (std::size_t i = 0; i < out.z.size(); ++i) {
    const double e = out.vx_err[i];
    const double w = e > 0 ? 1.0 / (e * e) : 1.0;
    const double f = 2.0 / 3.0 * (pow15(h) - pow15(h - out.z[i]));
    num += w * f * out.vx[i];
    den += w * f * f;
  }
  const double q = den > 0 ? num / den : 0.0;
  const double kappa0 = q > 0 ? c / (q * q) : 1.0;
  const CurveModel bagnold = [h, c](const std::vector<double>& p, double z, std::vector<double>& grad) {
    const double v = bagnold_velocity(z, h, c, p[0]);
    grad[0] = -v / (2.0 * p[0]);
    return v;
  };
  out.bagnold = fit_curve(bagnold, out.z, out.vx, out.vx_err, {kappa0}, {true});
  out.bagnold_kappa = out.bagnold.params[0];
  out.bagnold_kappa_err = out.bagnold.errors[0];
  out.bagnold_invalid = fit_problems(out.bagnold, {"kappa"}, {true});
  out.bagnold_valid = out.bagnold_invalid.empty();

  // Modified: a few starts in beta, keep the best converged one.
  const CurveModel modified = [h, c](const std::vector<double>& p, double z, std::vector<double>& grad) {
    return modified_with_grad(z, h, c, p[0], p[1], &grad[0], &grad[1]);
  };
  double vmax = 0;
  for (double v : out.vx) vmax = std::max(vmax, std::abs(v));
  const double gdot_scale = vmax > 0 ? vmax / h : 1.0;
  bool have = false;
  // kappa and beta both > 0 (log parameters): beta is the viscosity-like
  // linear term; letting it go negative lets the fit slide into a degenerate
  // profile (kappa -> inf, beta -> -inf, Omega -> -1). beta starts small, not
  // 0, since the log parameter cannot start at 0.
  for (double f : {0.01, 0.3, 1.0, 3.0}) {
    CurveFit fit = fit_curve(modified, out.z, out.vx, out.vx_err, {kappa0, f * kappa0 * gdot_scale}, {true, true});
    const bool better = !have || (fit.converged && !out.modified.converged) ||
                        (fit.converged == out.modified.converged && fit.chi2 < out.modified.chi2);
    if (better) {
      out.modified = fit;
      have = true;
    }
  }
  out.kappa = out.modified.params[0];
  out.beta = out.modified.params[1];
  out.kappa_err = out.modified.errors[0];
  out.beta_err = out.modified.errors[1];
  std::vector<bool> at_bound;
  out.modified_invalid = fit_problems(out.modified, {"kappa", "beta"}, {true, true}, &at_bound);
  out.modified_valid = out.modified_invalid.empty();
  out.kappa_at_bound = at_bound[0];
  out.beta_at_bound = at_bound[1];
  for (double z : out.z) {
    out.bagnold_v.push_back(bagnold_velocity(z, h, c, out.bagnold_kappa));
    out.modified_v.push_back(modified_bagnold_velocity(z, h, c, out.kappa, out.beta));
  }

  // Omega at h/4, h/2, 3h/4, with linear error propagation; NaN when the
  // modified fit is not valid (its kappa and beta say nothing then).
  const auto& C = out.modified.covariance;
  for (int k = 0; k < 3; ++k) {
    const double z = h * (k + 1) / 4.0;
    out.omega_z[k] = z;
    if (!out.modified_valid) {
      out.omega_gdot[k] = out.omega[k] = out.omega_err[k] = kNaN;
      continue;
    }
    out.omega_gdot[k] = modified_bagnold_shear_rate(z, h, c, out.kappa, out.beta);
    out.omega[k] = omega_at(z, h, c, out.kappa, out.beta);
    const double dk = 1e-6 * out.kappa, db = 1e-6 * std::max(std::abs(out.beta), 1e-6 * out.kappa);
    const double gk = (omega_at(z, h, c, out.kappa + dk, out.beta) - omega_at(z, h, c, out.kappa - dk, out.beta)) / (2 * dk);
    const double gb = (omega_at(z, h, c, out.kappa, out.beta + db) - omega_at(z, h, c, out.kappa, out.beta - db)) / (2 * db);
    const double var = gk * gk * C[0][0] + 2 * gk * gb * C[0][1] + gb * gb * C[1][1];
    out.omega_err[k] = var >= 0 ? std::sqrt(var) : kNaN;
  }

  // Local law from the measured stress and shear rate.
  std::vector<double> gd, s, se;
  for (std::size_t i : layer)
    if (std::isfinite(gdc[i]) && std::isfinite(sxzc[i])) {
      gd.push_back(gdc[i]);
      s.push_back(sxzc[i]);
      se.push_back(sxz_errc[i]);
    }
  out.local = fit_local_law(gd, s, se, options.fit_sigma_c);
  return out;
}

RheologyFit fit_rheology(const std::string& run_dir, const RheologyOptions& options) {
  const ProfileTable table = read_profiles(run_dir);
  const std::string scene_path = (std::filesystem::path(run_dir) / "scene.toml").string();
  if (!std::filesystem::exists(scene_path))
    throw InputError(scene_path + ": no such file; the Bagnold fits need the run's tilt and gravity");
  const Scene scene = read_scene(scene_path).scene;
  PlugWidth plug = measure_plug(table, options.plug);
  plug.w_predicted = predicted_plug_width(scene.contact.cohesion_A, scene.contact.cohesion_ell, scene.angle_deg);
  RheologyFit out = fit_rheology(table, plug.h, scene.angle_deg, scene.g, options);
  out.plug = plug;
  return out;
}

}  // namespace plugflow::analysis

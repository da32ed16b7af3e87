#pragma once
// Bagnold and modified-Bagnold fits of the flowing layer (SPEC 4, paper
// section "Testing Bagnold-scaling" and appendix), from
// DIR/analysis/profiles.csv and DIR/scene.toml.
//
// Flowing layer: the slabs with 0 < z < h, h from the plug width
// (analysis/plug_width.hpp: surface - w_phi, or surface - w_shear when there
// is no volume-fraction step; PlugWidth::h_source says which). c = rho g sin(theta), rho = (6/pi) times
// the mean phi of those slabs (grain mass 1, diameter 1).
//
// - Bagnold, sigma_xz = kappa gdot^2 with sigma_xz = c (h - z):
//     v(z) = (2/3) sqrt(c/kappa) [h^(3/2) - (h - z)^(3/2)]        (kappa)
// - Modified Bagnold, sigma_xz - sigma_c = kappa gdot^2 + beta gdot, the plug
//   carrying sigma_c, G = beta/(2 kappa):
//     gdot(z) = -G + sqrt(G^2 + c (h - z)/kappa)
//     v(z) = (2/(3 c sqrt(kappa))) [(kappa G^2 + c h)^(3/2)
//                                   - (kappa G^2 + c (h - z))^(3/2)] - G z   (kappa, beta)
//   NOTE: the paper's appendix prints G^2 + cH inside the brackets, which is
//   not dimensionally consistent (G^2 is a rate squared, cH a stress); the
//   form above is the integral of gdot(z) and is the one used here (SPEC 4).
//   It reduces to the Bagnold profile for beta = 0.
// Both are fitted to vx(z) by Levenberg-Marquardt (Eigen), weighted by
// 1/vx_err^2 (see fit_curve), kappa and beta kept > 0 (log parameters: beta
// is a viscosity-like term; a free beta lets the modified fit slide into a
// degenerate profile, kappa -> inf, beta -> -inf, Omega = -1), the modified
// fit started from the Bagnold kappa and beta = {0.01, 0.3, 1, 3} kappa vmax/h,
// the best converged start kept; parameter errors are
// sqrt(diag((J^T W J)^-1)) times sqrt(reduced chi^2).
// - Local law: sigma_xz = kappa gdot^2 + beta gdot (+ sigma_c) fitted directly
//   to the measured sxz and gdot of the layer by weighted linear least squares
//   (weights 1/sxz_err^2 where > 0) with kappa, beta >= 0 (sigma_c free; a
//   parameter the constraint holds at 0 is "at its bound"), errors scaled the
//   same way.
// - Valid: each fit has a `valid` flag, false when it did not converge, a
//   parameter sits at its bound 0, an error is not finite or a relative error
//   exceeds 1; the reason is in *_invalid. Such a fit's numbers are a
//   degenerate corner of the model, not a measurement.
// - Omega = beta/(kappa gdot) at z = h/4, h/2, 3h/4, gdot from the modified
//   fit's closed form; omega_err by linear propagation of the fit covariance.
//   NaN (null in JSON) when the modified fit is not valid.
// - At rest: when the largest gdot in the layer is below min_shear_rate there
//   is no flowing layer, and fit_rheology throws InputError saying so.
#include <array>
#include <limits>
#include <string>
#include <vector>

#include "analysis/plug_width.hpp"
#include "analysis/profile_table.hpp"

namespace plugflow::analysis {

// The closed forms above.
double bagnold_velocity(double z, double h, double c, double kappa);
double modified_bagnold_velocity(double z, double h, double c, double kappa, double beta);
double modified_bagnold_shear_rate(double z, double h, double c, double kappa, double beta);

struct RheologyOptions {
  bool fit_sigma_c = true;  // local law with a constant sigma_c term
  double min_shear_rate = 1e-3;  // 1/tau: a layer whose largest gdot is below it is at rest (no fit)
  PlugOptions plug;         // how h is found
};

struct LocalLawFit {
  double kappa = 0, beta = 0, sigma_c = 0;
  double kappa_err = 0, beta_err = 0, sigma_c_err = 0;
  double chi2 = 0, reduced_chi2 = std::numeric_limits<double>::quiet_NaN();
  int points = 0, dof = 0;
  bool with_sigma_c = true;
  bool kappa_at_bound = false, beta_at_bound = false;  // held at 0 by the constraint
  bool valid = false;    // see the header comment
  std::string invalid;   // why not valid ("" when valid)
};

struct RheologyFit {
  PlugWidth plug;  // filled by the run-directory overload (h from it)
  double h = 0, phi_mean = 0, rho = 0, c = 0, angle_deg = 0, g = 0;
  CurveFit bagnold;   // params {kappa}
  CurveFit modified;  // params {kappa, beta}
  LocalLawFit local;
  double kappa = 0, kappa_err = 0, beta = 0, beta_err = 0;  // modified fit
  // The modified fit ended at kappa -> 0 (kappa < 1e-6 kappa_err): the data
  // prefer kappa <= 0, a purely viscous law; kappa_err is then the curvature
  // error at the bound, not a confidence interval. Likewise beta -> 0: the
  // data prefer beta <= 0.
  bool kappa_at_bound = false, beta_at_bound = false;
  bool modified_valid = false;   // see the header comment; Omega is NaN when false
  std::string modified_invalid;  // why not valid
  double bagnold_kappa = 0, bagnold_kappa_err = 0;
  bool bagnold_valid = false;
  std::string bagnold_invalid;
  double gdot_max = 0;  // largest gdot in the layer (the at-rest test)
  std::array<double, 3> omega_z{}, omega{}, omega_err{}, omega_gdot{};
  // The layer's slabs, for plotting.
  std::vector<double> z, vx, vx_err, bagnold_v, modified_v;
};

// Fits the layer 0 < z < h of `table` (columns z, phi, vx, gdot, sxz
// required; vx_err, sxz_err optional). Throws InputError when fewer than 4
// slabs lie in the layer or the layer is at rest (gdot < min_shear_rate).
RheologyFit fit_rheology(const ProfileTable& table, double h, double angle_deg, double g,
                         const RheologyOptions& options = {});

// Reads RUN_DIR/analysis/profiles.csv and RUN_DIR/scene.toml, finds h with
// measure_plug and fits.
RheologyFit fit_rheology(const std::string& run_dir, const RheologyOptions& options = {});

}  // namespace plugflow::analysis

#pragma once
// Plug width (SPEC 4, paper eq. 10) from DIR/analysis/profiles.csv.
//
// - Free surface: the height where phi(z) falls to half its bulk value,
//   linearly interpolated between slab centres. The bulk value is the median
//   of phi over the slabs with phi >= half the largest phi.
// - From the volume fraction: fit phi(z) = a + b tanh((z - z0)/s) by
//   Levenberg-Marquardt (Eigen) to the slabs with base_margin <= z <=
//   surface - surface_margin (the rough-base layering and the surface
//   fall-off are left out), weighted by 1/phi_err^2 where phi_err > 0.
//   w_phi = surface - z0; w_phi_err = sqrt(s^2 + err(z0)^2): the step width,
//   as the paper states its uncertainties, combined with the fit error of z0.
//   When no step is found (fit not converged, z0 outside the fitted range or
//   s wider than half of it, e.g. A = 0) step_found is false, w_phi = 0 and
//   w_phi_err is NaN, and h falls back to the shear rate (below).
// - From the shear rate (signed: shear in the downhill flow is positive; the
//   5-slab slope of the slabs next to the surface reaches into empty slabs
//   and can come out negative, which is not shear): gdot_max is the largest
//   gdot of the slabs below the surface (slabs above the surface height are
//   left out). z_shear is the top of the shearing region: walking down from
//   the surface, the first slab from which gdot stays >= shear_fraction *
//   gdot_max down to the slab of the maximum, interpolated linearly to where
//   gdot crosses the threshold between it and the slab above;
//   w_shear = surface - z_shear. With no positive gdot below the surface,
//   or a largest gdot not above kShearSigmas times its error (gdot_err, if
//   the table has it: the noise of a packing at rest), shear_found is false
//   and w_shear is NaN.
// - Predicted: w = A (1 - 1/e) / (ell sin theta) from the run's scene.toml.
// - h, the thickness of the flowing layer, and h_source saying which:
//     "phi"     h = surface - w_phi    (a volume-fraction step was found)
//     "shear"   h = surface - w_shear  (no step, e.g. A = 0 or a plug whose
//                                       phi jump is within the noise)
//     "surface" h = surface            (neither: no step and no shear)
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "analysis/profile_table.hpp"

namespace plugflow::analysis {

// ---- weighted nonlinear least squares (shared with rheology) ---------------

// value(p, x) and its gradient d value / d p (grad has p.size() entries).
using CurveModel = std::function<double(const std::vector<double>& p, double x, std::vector<double>& grad)>;

struct CurveFit {
  std::vector<double> params;
  std::vector<double> errors;                   // sqrt(diag(covariance))
  std::vector<std::vector<double>> covariance;  // (J^T W J)^-1 * reduced chi^2
  std::vector<double> residuals;                // y - model, unweighted
  double chi2 = 0.0;                            // sum w (y - model)^2
  int dof = 0;                                  // points - parameters
  double reduced_chi2 = std::numeric_limits<double>::quiet_NaN();
  bool weighted = false;  // false: no err > 0, every weight 1
  bool converged = false;
  int status = 0;         // Eigen LevenbergMarquardtSpace::Status
};

// Levenberg-Marquardt (Eigen NonLinearOptimization) from p0. Weights are
// 1/err^2 where err > 0; points with err <= 0 get the median weight of the
// others; with no err > 0 at all the fit is unweighted. Parameters flagged in
// `positive` are kept > 0 (the solver works in their logarithm); errors and
// covariance are always for the parameters themselves. Needs at least as many
// points as parameters; with dof = 0 the errors are NaN.
CurveFit fit_curve(const CurveModel& model, const std::vector<double>& x, const std::vector<double>& y,
                   const std::vector<double>& err, std::vector<double> p0, const std::vector<bool>& positive = {});

// ---- plug width ------------------------------------------------------------

// A shear rate counts as resolved above this many standard errors.
inline constexpr double kShearSigmas = 3.0;

struct PlugOptions {
  double shear_fraction = 0.1;  // gdot threshold as a fraction of its maximum
  double surface_margin = 3.0;  // d below the surface left out of the step fit
  double base_margin = 3.0;     // d above z = 0 left out of the step fit
};

struct PlugWidth {
  double surface = 0.0;   // free-surface height, d
  double phi_bulk = 0.0;  // bulk volume fraction used for the surface
  // tanh step
  bool step_found = false;
  double z0 = 0.0, z0_err = 0.0, step_width = 0.0;  // centre, its fit error, s
  double step_low = 0.0, step_high = 0.0;           // a - b and a + b
  double step_chi2 = 0.0;
  int step_dof = 0;
  double w_phi = 0.0, w_phi_err = 0.0;
  // shear rate
  bool shear_found = false;  // some gdot > 0 below the surface
  double shear_fraction = 0.1, gdot_max = 0.0, z_gdot_max = 0.0, z_shear = 0.0, w_shear = 0.0;
  double gdot_max_err = 0.0;  // gdot_err at the slab of gdot_max (0 if the table has none)
  // prediction and flowing layer
  double w_predicted = std::numeric_limits<double>::quiet_NaN();
  double h = 0.0;                 // flowing-layer thickness, see h_source
  std::string h_source = "phi";   // "phi" | "shear" | "surface" (header comment)
};

// Columns used: z, phi, gdot (required), phi_err (optional). w_predicted is
// left NaN. Throws InputError when the table has fewer than 6 slabs below the
// surface or no slab reaches half the bulk volume fraction.
PlugWidth measure_plug(const ProfileTable& table, const PlugOptions& options = {});

// Paper eq. 10, in d.
double predicted_plug_width(double A, double ell, double angle_deg);

// Reads RUN_DIR/analysis/profiles.csv and RUN_DIR/scene.toml (cohesion A,
// ell, gravity angle) and fills in w_predicted.
PlugWidth measure_plug(const std::string& run_dir, const PlugOptions& options = {});

}  // namespace plugflow::analysis

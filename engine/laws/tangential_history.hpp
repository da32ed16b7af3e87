#pragma once
// Tangential spring with history and Coulomb truncation (SPEC 3), with an
// optional linear damping that is compiled out when gamma_t = 0.
#include <cmath>

namespace plugflow::laws {

template <bool kDamped>
struct TangentialHistory {
  double kt;
  double gamma_t;
  double mu;

  // n: unit normal; vtr: relative tangential velocity at the contact point.
  // u: spring displacement (in/out). normal_force: the whole normal force.
  // Writes the tangential force on grain a into ft.
  void apply(const double n[3], const double vtr[3], double effective_mass, double normal_force,
             double dt, bool advance_history, double u[3], double ft[3]) const {
    double u_magnitude_sq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    if (advance_history) {
      u[0] += vtr[0] * dt;
      u[1] += vtr[1] * dt;
      u[2] += vtr[2] * dt;
      u_magnitude_sq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
      const double un = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
      u[0] -= un * n[0];
      u[1] -= un * n[1];
      u[2] -= un * n[2];
    }
    const double damp = kDamped ? effective_mass * gamma_t : 0.0;
    ft[0] = -(kt * u[0] + damp * vtr[0]);
    ft[1] = -(kt * u[1] + damp * vtr[1]);
    ft[2] = -(kt * u[2] + damp * vtr[2]);
    const double ft_magnitude = std::sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2]);
    const double bound = mu * std::fabs(normal_force);
    if (ft_magnitude > bound) {
      if (u_magnitude_sq != 0.0) {
        const double scale = bound / ft_magnitude;
        for (int k = 0; k < 3; ++k) {
          const double damp_over_kt = kDamped ? damp * vtr[k] / kt : 0.0;
          u[k] = scale * (u[k] + damp_over_kt) - damp_over_kt;
          ft[k] *= scale;
        }
      } else {
        ft[0] = ft[1] = ft[2] = 0.0;
      }
    }
  }

  // The same arithmetic as apply(), bit for bit, on scalars and with
  // selects instead of branches, so that a loop over pairs vectorises (no
  // arrays: under omp simd they would become per-lane memory). The caller
  // discards the result of pairs that do not touch.
  // kAdvance = advance_history of apply() (a template argument: a runtime
  // flag would be a select the vectoriser refuses).
  template <bool kAdvance>
  void apply_branch_free(double nx, double ny, double nz, double vt0, double vt1, double vt2, double effective_mass,
                         double normal_force, double dt, double& u0, double& u1, double& u2, double& ft0,
                         double& ft1, double& ft2) const {
    double u_magnitude_sq = u0 * u0 + u1 * u1 + u2 * u2;
    if constexpr (kAdvance) {
      u0 += vt0 * dt;
      u1 += vt1 * dt;
      u2 += vt2 * dt;
      u_magnitude_sq = u0 * u0 + u1 * u1 + u2 * u2;
      const double un = u0 * nx + u1 * ny + u2 * nz;
      u0 -= un * nx;
      u1 -= un * ny;
      u2 -= un * nz;
    }
    const double damp = kDamped ? effective_mass * gamma_t : 0.0;
    ft0 = -(kt * u0 + damp * vt0);
    ft1 = -(kt * u1 + damp * vt1);
    ft2 = -(kt * u2 + damp * vt2);
    const double ft_magnitude = std::sqrt(ft0 * ft0 + ft1 * ft1 + ft2 * ft2);
    const double bound = mu * std::fabs(normal_force);
    const bool slide = ft_magnitude > bound;
    const bool stuck_at_zero = u_magnitude_sq == 0.0;
    const double scale = bound / ft_magnitude;
    const double d0 = kDamped ? damp * vt0 / kt : 0.0;
    const double d1 = kDamped ? damp * vt1 / kt : 0.0;
    const double d2 = kDamped ? damp * vt2 / kt : 0.0;
    const double us0 = scale * (u0 + d0) - d0, us1 = scale * (u1 + d1) - d1, us2 = scale * (u2 + d2) - d2;
    const bool rescale_u = slide && !stuck_at_zero;
    u0 = rescale_u ? us0 : u0;
    u1 = rescale_u ? us1 : u1;
    u2 = rescale_u ? us2 : u2;
    ft0 = slide ? (stuck_at_zero ? 0.0 : ft0 * scale) : ft0;
    ft1 = slide ? (stuck_at_zero ? 0.0 : ft1 * scale) : ft1;
    ft2 = slide ? (stuck_at_zero ? 0.0 : ft2 * scale) : ft2;
  }

  double energy(const double u[3]) const { return 0.5 * kt * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]); }
};

}  // namespace plugflow::laws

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

  double energy(const double u[3]) const { return 0.5 * kt * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]); }
};

}  // namespace plugflow::laws

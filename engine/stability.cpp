#include "engine/stability.hpp"

#include <cmath>
#include <numbers>

#include "engine/contact_params.hpp"

namespace plugflow {

// Velocity Verlet is stable for a harmonic mode while omega dt < 2. The
// stiffest mode of a packing is bounded (Gershgorin) by
// omega^2 <= 2 z k / m with z = 12 contacts, the kissing number, and k the
// normal stiffness plus the cohesive well's curvature 2A/ell^2. Tangential
// and rotational modes are softer (3.5 kt/m = kn/m for kt = 2/7 kn) unless
// kt is raised, so the larger of kn and 3.5 kt is used.
CollisionEstimates collision_estimates(const ContactParams& p, double mass, double dt) {
  CollisionEstimates e{};
  const double omega_sq = 2.0 * p.kn / mass - 0.25 * p.gamma_n * p.gamma_n;
  e.contact_time = omega_sq > 0 ? std::numbers::pi / std::sqrt(omega_sq) : INFINITY;
  e.restitution = omega_sq > 0 ? std::exp(-0.5 * p.gamma_n * e.contact_time) : 0.0;
  double stiffness = std::max(p.kn, 3.5 * p.kt);
  if (p.has_cohesion()) stiffness += 2.0 * p.cohesion_A / (p.cohesion_ell * p.cohesion_ell);
  const double omega_max = std::sqrt(2.0 * 12.0 * stiffness / mass);
  e.stability_limit = 2.0 / omega_max;
  e.steps_per_collision = e.contact_time / dt;
  return e;
}

}  // namespace plugflow

#include "engine/stability.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "engine/contact_params.hpp"
#include "engine/simulation.hpp"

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

MeasuredCollision measure_head_on(const ContactParams& params, double dt, double gap) {
  Simulation sim;
  sim.box = Box{10.0, 10.0};
  sim.params = params;
  sim.settings.dt = dt;
  sim.settings.gravity_g = 0.0;
  sim.settings.angle_deg = 0.0;
  sim.grains.vx[sim.grains.add(1, 4.0, 5.0, 5.0, 0.5, 1.0, false)] = 0.5;
  sim.grains.vx[sim.grains.add(2, 5.0 + gap, 5.0, 5.0, 0.5, 1.0, false)] = -0.5;
  sim.setup();
  // Storage order may change at a list rebuild: find the grains by id.
  auto index = [&](std::int64_t id) {
    return static_cast<std::size_t>(std::find(sim.grains.id.begin(), sim.grains.id.end(), id) - sim.grains.id.begin());
  };
  double t_begin = -1, t_end = -1, prev_overlap = -gap;
  // Free flight to contact, the contact, then a margin; nothing changes once they part.
  const double until = gap + 10.0 * collision_estimates(params, 1.0, dt).contact_time;
  while (t_end < 0 && sim.time() < until) {
    sim.advance();
    const std::size_t a = index(1), b = index(2);
    const double overlap = 1.0 - std::fabs(sim.grains.x[b] - sim.grains.x[a]);
    if (prev_overlap <= 0 && overlap > 0) t_begin = sim.time() - dt * overlap / (overlap - prev_overlap);
    if (prev_overlap > 0 && overlap <= 0) t_end = sim.time() - dt * overlap / (overlap - prev_overlap);
    prev_overlap = overlap;
  }
  return {sim.grains.vx[index(2)] - sim.grains.vx[index(1)], t_end - t_begin};
}

}  // namespace plugflow

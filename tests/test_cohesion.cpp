// The Gaussian cohesive well (SPEC 3): binding, escape and energy conservation.
#include <doctest/doctest.h>

#include <cmath>

#include "engine/integrator.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {
Simulation cohesive_pair(double gap, double speed, double gamma_n = 50.0) {
  Simulation sim = empty_simulation();
  sim.params.cohesion_A = 0.8;
  sim.params.cohesion_ell = 0.01;
  sim.params.gamma_n = gamma_n;
  add_grain(sim, 1, 4.5, 5.0, 5.0, -0.5 * speed, 0, 0);
  add_grain(sim, 2, 5.5 + gap, 5.0, 5.0, 0.5 * speed, 0, 0);
  return sim;
}
double separation(const Simulation& sim) {
  return std::fabs(sim.grains.x[index_of(sim.grains, 2)] - sim.grains.x[index_of(sim.grains, 1)]);
}
}  // namespace

TEST_CASE("cohesion: a pair released at rest inside the well ends bound at contact") {
  Simulation sim = cohesive_pair(0.006, 0.0);
  sim.setup();
  for (int k = 0; k < 20000; ++k) sim.advance();  // 2 tau, hundreds of contact times
  // The well's minimum is at contact (delta = 0, where spring and cohesion both
  // vanish). Damping acts only in overlap, so the pair rings down slowly;
  // after 2 tau it sits at contact within 1e-4 d with KE < 1e-8 of the 0.24
  // m g d released.
  const double r = separation(sim);
  CHECK(std::fabs(r - 1.0) < 1e-4);
  CHECK(kinetic_energy(sim.grains).total() < 1e-8);
}

TEST_CASE("cohesion: a pair separating faster than the escape speed leaves, a slower one stays") {
  // Escape from contact over the cut well: 1/2 m_eff v^2 > A (1 - exp(-cutoff^2)),
  // m_eff = 1/2, so v_escape = sqrt(4 A (1 - 1/e)) = 1.422 for A = 0.8, cutoff 1.
  // Undamped well (gamma_n only acts in overlap), start at contact moving apart.
  const double v_escape = std::sqrt(4.0 * 0.8 * (1.0 - std::exp(-1.0)));
  Simulation fast = cohesive_pair(0.0, 1.05 * v_escape);
  fast.setup();
  for (int k = 0; k < 5000; ++k) fast.advance();
  CHECK(separation(fast) > 1.2);

  Simulation slow = cohesive_pair(0.0, 0.95 * v_escape);
  slow.setup();
  for (int k = 0; k < 5000; ++k) slow.advance();
  CHECK(separation(slow) < 1.0 + 0.01);
}

namespace {
struct Conservation {
  double energy_wobble, budget_residual;
};
// Starts inside the well moving apart too slowly to escape, with no damping
// anywhere (gamma_n = 0): the pair oscillates through the well and the
// overlap for 2 tau. Returns the largest change of KE + U_spring + U_cohesion
// and the largest budget residual.
Conservation undamped_oscillation(double dt) {
  Simulation sim = cohesive_pair(-0.002, 0.5, 0.0);
  sim.settings.dt = dt;
  sim.setup();
  Observables o = sim.observe();
  const double e0 = o.kinetic_translational + o.energy_normal_spring + o.energy_cohesion;
  Conservation c{0, 0};
  while (sim.time() < 2.0) {
    sim.advance(true);
    o = sim.observe();
    const double e = o.kinetic_translational + o.energy_normal_spring + o.energy_cohesion;
    c.energy_wobble = std::max(c.energy_wobble, std::fabs(e - e0));
    c.budget_residual = std::max(c.budget_residual, std::fabs(o.budget_residual));
  }
  CHECK(separation(sim) < 1.0 + 0.01);  // still bound
  return c;
}
}  // namespace

TEST_CASE("cohesion: energy is conserved in the undamped window") {
  // Velocity Verlet conserves a shadow energy; the true energy wobbles by
  // O((omega dt)^2) and does not drift. Seen: 1.3e-3 m g d at dt = 1e-4
  // (omega dt = 0.063 in overlap), 1.2e-4 at dt = 5e-5 (the stiffness kink at
  // contact makes the ratio phase-dependent, seen 11). Checks: below 2e-3 A at
  // dt = 1e-4, at least 3 times smaller when dt halves, and the work
  // budget of SPEC 3 closes to round-off (1e-12; seen 1e-14).
  const Conservation coarse = undamped_oscillation(1e-4);
  const Conservation fine = undamped_oscillation(5e-5);
  CHECK(coarse.energy_wobble < 2e-3 * 0.8);
  CHECK(fine.energy_wobble < coarse.energy_wobble / 3.0);
  CHECK(coarse.budget_residual < 1e-12);
  CHECK(fine.budget_residual < 1e-12);
}

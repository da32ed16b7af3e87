// The energy budget of SPEC 3 closes to round-off: KE - KE0 equals the work
// of every force part (trapezoid per step) plus the telescoping term.
#include <doctest/doctest.h>

#include <cmath>

#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

TEST_CASE("energy budget: closes to round-off on a pile that falls, collides, slides and sticks") {
  for (double cohesion : {0.0, 0.8}) {
    Simulation sim = falling_pile(300, cohesion);
    sim.params.gamma_t = 20.0;
    sim.setup();
    double worst = 0.0;
    for (int k = 1; k <= 20000; ++k) {
      sim.advance(k % 500 == 0);
      if (k % 500 == 0) worst = std::max(worst, std::fabs(sim.observe().budget_residual));
    }
    const Observables o = sim.observe();
    // Work of gravity is O(1e3) m g d here; the residual is a sum of 2e4
    // steps of per-grain round-off, seen around 1e-10. A missed or doubled
    // half-step of any part would show at O(dt F v) ~ 1e-2 or more.
    CHECK(o.work_gravity > 100.0);
    CHECK(worst < 1e-9 * o.work_gravity);
    // Dissipation is positive and is where the gravitational input went.
    CHECK(o.dissipation_normal > 0.0);
    CHECK(o.dissipation_friction > 0.0);
    MESSAGE("A = " << cohesion << ": work of gravity " << o.work_gravity << ", normal dissipation "
                   << o.dissipation_normal << ", friction " << o.dissipation_friction << ", worst residual " << worst);
  }
}

// Head-on collision against the closed forms of SPEC 3.
#include <doctest/doctest.h>

#include <cmath>

#include "engine/stability.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {
struct Outcome {
  double restitution, contact_time;
};

// Two grains approach along x at relative speed 1; returns e_n and t_c
// measured from the steps in contact, interpolated at the crossings.
Outcome head_on(double dt) {
  Simulation sim = empty_simulation();
  sim.settings.dt = dt;
  add_grain(sim, 1, 4.0, 5.0, 5.0, 0.5, 0, 0);
  add_grain(sim, 2, 5.01, 5.0, 5.0, -0.5, 0, 0);
  sim.setup();
  double t_begin = -1, t_end = -1, prev_overlap = -0.01;
  while (sim.time() < 0.2) {
    sim.advance();
    const std::size_t a = index_of(sim.grains, 1), b = index_of(sim.grains, 2);
    const double overlap = 1.0 - std::fabs(sim.grains.x[b] - sim.grains.x[a]);
    // Linear interpolation of the overlap's zero crossings.
    if (prev_overlap <= 0 && overlap > 0) t_begin = sim.time() - dt * overlap / (overlap - prev_overlap);
    if (prev_overlap > 0 && overlap <= 0) t_end = sim.time() - dt * overlap / (overlap - prev_overlap);
    prev_overlap = overlap;
  }
  const std::size_t a = index_of(sim.grains, 1), b = index_of(sim.grains, 2);
  return {(sim.grains.vx[b] - sim.grains.vx[a]) / 1.0, t_end - t_begin};
}
}  // namespace

TEST_CASE("head-on collision: restitution and contact time match the closed form") {
  const ContactParams params;
  const CollisionEstimates expected = collision_estimates(params, 1.0, 1e-4);
  CHECK(expected.contact_time == doctest::Approx(4.97e-3).epsilon(2e-3));
  CHECK(expected.restitution == doctest::Approx(0.8832).epsilon(1e-4));

  // Velocity Verlet with velocity-dependent damping evaluated at the half
  // step has an O(dt) error in e_n and O(dt^2) in t_c; at t_c/dt = 50 the
  // measured e_n is 0.35% high and t_c (interpolated crossings) 0.14% short;
  // at dt = 2.5e-5 both are within 0.03%. Tolerances: e_n 0.5%, t_c 0.3%.
  const Outcome coarse = head_on(1e-4);
  CHECK(coarse.restitution == doctest::Approx(expected.restitution).epsilon(5e-3));
  CHECK(coarse.contact_time == doctest::Approx(expected.contact_time).epsilon(3e-3));

  // Convergence: a four times smaller step must be closer to the closed form.
  const Outcome fine = head_on(2.5e-5);
  CHECK(std::fabs(fine.restitution - expected.restitution) < std::fabs(coarse.restitution - expected.restitution));
  CHECK(fine.restitution == doctest::Approx(expected.restitution).epsilon(1.5e-3));
  CHECK(fine.contact_time == doctest::Approx(expected.contact_time).epsilon(1e-3));
}

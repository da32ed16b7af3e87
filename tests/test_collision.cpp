// Head-on collision against the closed forms of SPEC 3.
#include <doctest/doctest.h>

#include <cmath>

#include "engine/contact_params.hpp"
#include "engine/stability.hpp"

using namespace plugflow;

TEST_CASE("head-on collision: restitution and contact time match the closed form") {
  const ContactParams params;
  const CollisionEstimates expected = collision_estimates(params, 1.0, 1e-4);
  CHECK(expected.contact_time == doctest::Approx(4.97e-3).epsilon(2e-3));
  CHECK(expected.restitution == doctest::Approx(0.8832).epsilon(1e-4));

  // Velocity Verlet with velocity-dependent damping evaluated at the half
  // step has an O(dt) error in e_n and in t_c (bench/work_precision.sh); at t_c/dt = 50 the
  // measured e_n is 0.35% high and t_c (interpolated crossings) 0.14% short;
  // at dt = 2.5e-5 both are within 0.03%. Tolerances: e_n 0.5%, t_c 0.3%.
  const MeasuredCollision coarse = measure_head_on(params, 1e-4);
  CHECK(coarse.restitution == doctest::Approx(expected.restitution).epsilon(5e-3));
  CHECK(coarse.contact_time == doctest::Approx(expected.contact_time).epsilon(3e-3));

  // Convergence: a four times smaller step must be closer to the closed form.
  const MeasuredCollision fine = measure_head_on(params, 2.5e-5);
  CHECK(std::fabs(fine.restitution - expected.restitution) < std::fabs(coarse.restitution - expected.restitution));
  CHECK(fine.restitution == doctest::Approx(expected.restitution).epsilon(1.5e-3));
  CHECK(fine.contact_time == doctest::Approx(expected.contact_time).epsilon(1e-3));
}

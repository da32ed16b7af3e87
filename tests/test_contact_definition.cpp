// The two contact definitions of the log (SPEC 4): `overlap` (delta > 0) and
// `cohesive` (inside the well, delta > -ell * cutoff), on a head-on pair
// whose crossing times are known in closed form outside the contact.
#include <doctest/doctest.h>

#include <cmath>

#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {

struct PairRun {
  std::vector<ContactEnd> ended;
  double x_a = 0, vx_a = 0;  // final state of grain 1
};

// Grains 1 and 2 (d = 1) start with gap g0 and close at relative speed
// v_rel; they hit, bounce (fast enough to leave the well) and fly apart.
PairRun run_pair(bool cohesive_definition, double g0, double v_rel, int steps) {
  Simulation sim = empty_simulation(20.0, 20.0);
  sim.params.cohesion_A = 0.5;
  sim.params.cohesion_ell = 0.05;
  sim.params.cohesion_cutoff = 3.0;  // the well reaches 0.15 d beyond touching
  sim.settings.log_contacts = true;
  sim.settings.cohesive_contacts = cohesive_definition;
  add_grain(sim, 1, 5.0, 5.0, 5.0, 0.5 * v_rel);
  add_grain(sim, 2, 5.0 + 1.0 + g0, 5.0, 5.0, -0.5 * v_rel);
  sim.setup();
  for (int s = 0; s < steps; ++s) sim.advance();
  PairRun out;
  out.ended = sim.ended_contacts;
  const std::size_t a = index_of(sim.grains, 1);
  out.x_a = sim.grains.x[a];
  out.vx_a = sim.grains.vx[a];
  return out;
}

}  // namespace

TEST_CASE("contact definition: cohesive contacts begin and end at the edge of the well, overlap ones at touching") {
  const double g0 = 0.5, v_rel = 3.0, dt = 1e-4, reach = 0.05 * 3.0;
  const int steps = 6000;  // 0.6 tau: in, bounce (t_c ~ 5e-3), and out of the well by ~0.3 tau
  const PairRun overlap = run_pair(false, g0, v_rel, steps);
  const PairRun cohesive = run_pair(true, g0, v_rel, steps);

  // The definition changes the log only, never the dynamics: bitwise.
  CHECK(overlap.x_a == cohesive.x_a);
  CHECK(overlap.vx_a == cohesive.vx_a);
  CHECK(cohesive.vx_a < 0.0);  // they did bounce back

  REQUIRE(overlap.ended.size() == 1);
  REQUIRE(cohesive.ended.size() == 1);
  const ContactEnd& o = overlap.ended[0];
  const ContactEnd& c = cohesive.ended[0];
  CHECK(o.id_a == 1);
  CHECK(o.id_b == 2);
  CHECK(c.id_a == 1);
  CHECK(c.id_b == 2);

  // Before the well the grains fly freely (no gravity): the gap closes
  // linearly, so the well is entered at t = (g0 - reach) / v_rel. The force
  // at step k acts on positions of step k; allow 2 steps for the
  // half-step velocity offset of velocity Verlet and the step rounding.
  const double enter_well = (g0 - reach) / v_rel / dt;
  CHECK(std::abs(static_cast<double>(c.begin_step) - enter_well) <= 2.0);
  // Inside the well (before touching) the grains speed up: touching comes
  // sooner than free flight would give, but later than entering the well.
  const double touch_free = g0 / v_rel / dt;
  CHECK(o.begin_step > c.begin_step);
  CHECK(static_cast<double>(o.begin_step) <= touch_free + 1.0);
  CHECK(static_cast<double>(o.begin_step) > enter_well + 0.8 * (touch_free - enter_well));
  // Ends: the overlap contact ends when they stop touching, the cohesive one
  // when they leave the well, later by about reach / v_out with v_out the
  // escape speed (slowed by the well, so at least reach / v_rel_after).
  CHECK(c.end_step > o.end_step);
  const double v_out_max = v_rel;  // e_n < 1: they leave slower than they came
  CHECK(static_cast<double>(c.end_step - o.end_step) >= reach / v_out_max / dt);
  // The contact point of a horizontal pair sits at their common height.
  CHECK(c.begin_height == doctest::Approx(5.0).epsilon(1e-12));
  CHECK(o.end_height == doctest::Approx(5.0).epsilon(1e-12));
}

TEST_CASE("contact definition: without cohesion the cohesive definition is the overlap one") {
  auto run = [](bool cohesive) {
    Simulation sim = empty_simulation(20.0, 20.0);
    sim.settings.log_contacts = true;
    sim.settings.cohesive_contacts = cohesive;
    add_grain(sim, 1, 5.0, 5.0, 5.0, 1.0);
    add_grain(sim, 2, 6.3, 5.0, 5.0, -1.0);
    sim.setup();
    for (int s = 0; s < 3000; ++s) sim.advance();
    return sim.ended_contacts;
  };
  const auto a = run(false), b = run(true);
  REQUIRE(a.size() == 1);
  REQUIRE(b.size() == 1);
  CHECK(a[0].begin_step == b[0].begin_step);
  CHECK(a[0].end_step == b[0].end_step);
}

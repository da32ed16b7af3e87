// The skin that follows the lists' life (SimulationSettings::adapt_skin,
// the scene's neighbour.skin_auto): widened while lists live short, up to
// 4 x the scene's skin and the minimum image, narrowed back while they live
// long, never below the scene's; decided by step counts, so a run is the
// same on 1 and 2 threads and across a restart, and the list still holds
// every pair in reach.
#include <doctest/doctest.h>

#include <omp.h>

#include <algorithm>
#include <vector>

#include "cli_runner.hpp"
#include "engine/force_loop.hpp"
#include "engine/parallel.hpp"
#include "io/checkpoint.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {

// Grains 2.2 d apart on a line along x in a box of 8.8 x ly, all moving at
// speed v along x, without gravity or contacts: with the plain bound a
// list lives until the grains have moved skin / 2, skin / (2 v dt) steps.
Simulation drifting_line(double v, double ly, double skin, double base_skin) {
  Simulation sim = empty_simulation(8.8, ly);
  sim.settings.list_follows_flow = false;
  sim.settings.adapt_skin = true;
  sim.settings.skin = skin;
  sim.settings.base_skin = base_skin;
  for (int k = 0; k < 4; ++k) add_grain(sim, k + 1, 1.1 + 2.2 * k, 0.5 * ly, 1.0, v, 0.0, 0.0);
  return sim;
}

// The skins the lists of a run had, in order (from the builds).
std::vector<double> skins_of(Simulation& sim, int steps) {
  std::vector<double> skins{sim.settings.skin};
  for (int k = 0; k < steps; ++k) {
    const std::int64_t builds = sim.list.builds();
    sim.advance();
    if (sim.list.builds() != builds) skins.push_back(sim.settings.skin);
  }
  return skins;
}

}  // namespace

TEST_CASE("skin: lists that live under 200 steps widen it by 1.25 a build, up to 4 x the scene's") {
  // At v = 10 d/tau and dt = 1e-4 a list of skin s lives 500 s steps: 50
  // at 0.1, then 62, 78, 98, 122, 153, 191, and 200 at the cap 0.4, where
  // it stays.
  Simulation sim = drifting_line(10.0, 4.4, 0.1, 0.1);
  sim.setup();
  const std::vector<double> skins = skins_of(sim, 1500);
  std::vector<double> expect{0.1};
  for (double s = 0.1; expect.size() < 8;) expect.push_back(s = std::min(s * 1.25, 0.4));
  REQUIRE(skins.size() > expect.size());
  CHECK(std::vector<double>(skins.begin(), skins.begin() + expect.size()) == expect);
  for (std::size_t b = expect.size(); b < skins.size(); ++b) CHECK(skins[b] == 0.4);
  // The same run with the skin fixed builds more than twice as often.
  Simulation fixed = drifting_line(10.0, 4.4, 0.1, 0.1);
  fixed.settings.adapt_skin = false;
  fixed.setup();
  const std::vector<double> fixed_skins = skins_of(fixed, 1500);
  CHECK(fixed_skins.size() > 2 * skins.size());
  for (double s : fixed_skins) CHECK(s == 0.1);
}

TEST_CASE("skin: in the memory regime, up to 2 x the scene's only") {
  // The store that writes its records in place (records_in_place_from,
  // 80000 grains; here set to 0 for the line): a wider list is memory.
  const std::size_t in_place_from = records_in_place_from();
  set_records_in_place_from(0);
  Simulation sim = drifting_line(10.0, 4.4, 0.1, 0.1);
  sim.setup();
  const std::vector<double> skins = skins_of(sim, 1500);
  set_records_in_place_from(in_place_from);
  REQUIRE(skins.size() > 5);
  CHECK(skins[1] == 0.1 * 1.25);
  CHECK(skins.back() == 0.2);
  CHECK(*std::max_element(skins.begin(), skins.end()) == 0.2);
}

TEST_CASE("skin: never wider than the periodic box allows") {
  // ly = 2.6: a pair must not meet across the box twice, so the skin stays
  // below ly / 2 - diameter = 0.3.
  Simulation sim = drifting_line(10.0, 2.6, 0.1, 0.1);
  sim.setup();
  const std::vector<double> skins = skins_of(sim, 1500);
  REQUIRE(skins.size() > 8);
  CHECK(skins.back() < 0.3);
  CHECK(skins.back() > 0.3 - 1e-6);
  CHECK(*std::max_element(skins.begin(), skins.end()) == skins.back());
}

TEST_CASE("skin: lists that live over 1000 steps narrow it back, never below the scene's") {
  // A run whose skin was widened to 0.4 (scene's 0.1) slows to 1 d/tau: a
  // list lives 5000 s steps, 2000 at 0.4, then 1600, 1280, 1024, and 819 at
  // 0.16384, inside the band: there it stays.
  Simulation sim = drifting_line(1.0, 4.4, 0.4, 0.1);
  sim.setup();
  const std::vector<double> skins = skins_of(sim, 9000);
  std::vector<double> expect{0.4};
  for (double s = 0.4; expect.size() < 5;) expect.push_back(s /= 1.25);
  REQUIRE(skins.size() > expect.size());
  CHECK(std::vector<double>(skins.begin(), skins.begin() + expect.size()) == expect);
  for (std::size_t b = expect.size(); b < skins.size(); ++b) CHECK(skins[b] == expect.back());
  // At rest at the scene's skin: nothing below it.
  Simulation slow = drifting_line(0.2, 4.4, 0.1, 0.1);
  slow.setup();
  for (double s : skins_of(slow, 3000)) CHECK(s == 0.1);
}

TEST_CASE("skin: a widening run misses no pair, and is bitwise the same on 1 and 2 threads and across a restart") {
  // A dense gas without a mean flow, noisy enough that its lists at skin
  // 0.1 live tens of steps: the skin widens in the first few hundred.
  auto gas = [] {
    Simulation sim = sheared_gas([](double) { return 0.0; }, 4.0, 0.0);
    sim.settings.adapt_skin = true;
    return sim;
  };
  const auto state = kinematic_state;
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;
  constexpr int kSteps = 800;
  auto straight = [&](int threads, std::size_t* missed) {
    omp_set_num_threads(threads);
    Simulation sim = gas();
    sim.setup();
    for (int k = 1; k <= kSteps; ++k) {
      sim.advance(false, nullptr, k % 7 != 0 && k != kSteps);
      if (missed && k % 7 == 0) *missed += missed_pairs(sim);  // (a plain step: the store is current)
    }
    return sim;
  };
  std::size_t missed = 0;
  const Simulation one = straight(1, &missed), two = straight(2, nullptr);
  CHECK(missed == 0);
  CHECK(one.settings.skin > 0.1);
  CHECK(state(one) == state(two));
  CHECK(one.settings.skin == two.settings.skin);
  CHECK(one.list.builds() == two.list.builds());

  omp_set_num_threads(2);
  Simulation sim = gas();
  sim.setup();
  int k = 1;
  for (; k <= kSteps && (sim.settings.skin == 0.1 || k < 200); ++k) sim.advance(false, nullptr, false);
  REQUIRE(k < kSteps);
  REQUIRE(sim.settings.skin > 0.1);
  // Through the file, which holds the adapted skin and the scene's.
  ScratchDir dir;
  write_checkpoint(dir.path_of("mid.pfck"), sim, "[run]\ndt = 1e-4\n", 0);
  Simulation resumed = restore_checkpoint(read_checkpoint(dir.path_of("mid.pfck")), sim.params);
  CHECK(resumed.settings.skin == sim.settings.skin);
  CHECK(resumed.settings.base_skin == 0.1);
  CHECK(resumed.settings.adapt_skin);
  CHECK(resumed.list.neighbour == sim.list.neighbour);
  omp_set_num_threads(1);
  for (; k <= kSteps; ++k) resumed.advance(false, nullptr, k % 7 != 0 && k != kSteps);
  CHECK(state(resumed) == state(one));
  CHECK(resumed.settings.skin == one.settings.skin);
  CHECK(resumed.list.builds() == one.list.builds());
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
}

TEST_CASE("skin: a widening cohesive gas misses no pair in the well") {
  // The cohesive reach (ell = 0.01) lies inside every skin the rule gives;
  // brute force counts the pairs within R_i + R_j + reach.
  Simulation sim = sheared_gas([](double) { return 0.0; }, 4.0, 0.8);
  sim.settings.adapt_skin = true;
  sim.setup();
  std::size_t missed = 0;
  for (int k = 1; k <= 600; ++k) {
    sim.advance(false, nullptr, k % 5 != 0);
    if (k % 5 == 0) missed += missed_pairs(sim);
  }
  CHECK(sim.settings.skin > 0.1);
  CHECK(missed == 0);
}

TEST_CASE("skin: a pair that meets while the skin widens collides as with the skin fixed, to the last bit") {
  // Two grains head-on at 10 d/tau each (their lists live 50 steps at skin
  // 0.1, so every build widens the skin), from gaps that put their meeting
  // in each stage of the widening. Far from the box's edges (no wrap), a
  // run whose lists hold every pair in time is the same arithmetic whatever
  // its skin: a list built narrower than the bound it is checked against
  // would meet the pair late.
  int differ = 0;
  for (int c = 0; c < 24; ++c) {
    const double gap = 0.3 + 0.05 * c;
    auto run = [&](bool adapt) {
      Simulation sim = empty_simulation(20.0, 4.4);
      sim.settings.list_follows_flow = false;
      sim.settings.adapt_skin = adapt;
      add_grain(sim, 1, 9.5 - 0.5 * gap, 2.2, 1.0, 10.0, 0.0, 0.0);
      add_grain(sim, 2, 10.5 + 0.5 * gap, 2.2, 1.0, -10.0, 0.0, 0.0);
      sim.setup();
      for (int k = 0; k < 1000; ++k) sim.advance();
      return sim;
    };
    const Simulation adapted = run(true), fixed = run(false);
    REQUIRE(adapted.grains.vx[index_of(adapted.grains, 1)] < 0.0);  // they met and bounced
    if (kinematic_state(adapted) != kinematic_state(fixed)) ++differ;
    if (c == 23) CHECK(adapted.settings.skin > 0.3);
  }
  CHECK(differ == 0);
}

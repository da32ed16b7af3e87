// Storage order and thread count do not change the physics, bit for bit.
#include <doctest/doctest.h>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>
#include <random>

#include "engine/force_loop.hpp"
#include "engine/parallel.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {
// State of every grain ordered by id, for bitwise comparison.
std::vector<double> state_by_id(const Simulation& sim) {
  const GrainStore& g = sim.grains;
  std::vector<std::size_t> order(g.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return g.id[a] < g.id[b]; });
  std::vector<double> s;
  for (std::size_t i : order)
    for (double v : {g.x[i] + g.image_x[i] * sim.box.lx, g.y[i] + g.image_y[i] * sim.box.ly, g.z[i], g.vx[i], g.vy[i],
                     g.vz[i], g.wx[i], g.wy[i], g.wz[i], g.fx[i], g.fy[i], g.fz[i], g.tx[i], g.ty[i], g.tz[i]})
      s.push_back(v);
  return s;
}

// The state by id, then the observables that sum over the run.
std::vector<double> final_state(const Simulation& sim) {
  std::vector<double> s = state_by_id(sim);
  const Observables o = sim.observe();
  for (double v : {o.kinetic_translational, o.kinetic_rotational, o.work_gravity, o.work_normal_spring,
                   o.work_tangential, o.work_cohesion, o.dissipation_normal, o.dissipation_friction,
                   o.budget_residual})
    s.push_back(v);
  return s;
}

// A pile of 400 grains settled for 6 tau without tilt: dense, about 1.5
// contacts per grain. Built once. polydisperse: mobile radii shrunk by 0 to
// 15% (mass as r^3) before it settles, so the kernel for unequal radii runs
// rather than the one for a single radius.
const GrainStore& settled_pile(bool polydisperse) {
  auto settle = [](bool shrink) {
    Simulation sim = falling_pile(400, 0.0);
    sim.settings.angle_deg = 0.0;
    if (shrink) {
      for (std::size_t i = 0; i < sim.grains.size(); ++i) {
        if (sim.grains.frozen[i]) continue;
        const double f = 1.0 - 0.15 * (0.5 + 0.5 * std::sin(1.7 * static_cast<double>(sim.grains.id[i])));
        sim.grains.radius[i] *= f;
        sim.grains.mass[i] *= f * f * f;
      }
    }
    sim.setup();
    while (sim.time() < 6.0) sim.advance();
    return sim.grains;
  };
  static const GrainStore mono = settle(false);
  static const GrainStore poly = settle(true);
  return polydisperse ? poly : mono;
}

// The settled pile, set up; shuffle: in a random store order (the same
// physics).
Simulation pile(bool shuffle, double cohesion, bool polydisperse = false, double skin = 0.0) {
  Simulation sim = falling_pile(0, cohesion);
  sim.grains = settled_pile(polydisperse);
  sim.params.gamma_t = 10.0;
  if (skin > 0.0) sim.settings.skin = skin;
  if (shuffle) {
    std::vector<std::size_t> order(sim.grains.size());
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), std::mt19937_64(42));
    sim.grains.permute(order);
  }
  sim.setup();
  return sim;
}

// Tilts the settled pile to 24 degrees and runs it for `steps`.
// fused: most steps take the next step's opening kick and drift in the
// force pass (Simulation::advance's drift_next), every 7th and the last not;
// else every step measures (a kernel of its own: the budget's arithmetic
// must not depend on which kernel took a step).
std::vector<double> run_pile(int threads, bool shuffle, std::int64_t steps, double cohesion,
                             bool polydisperse = false, bool fused = false, std::int64_t* builds = nullptr,
                             double skin = 0.0) {
  omp_set_num_threads(threads);
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;  // thread even this small pile
  Simulation sim = pile(shuffle, cohesion, polydisperse, skin);
  for (std::int64_t k = 1; k <= steps; ++k) {
    const bool plain = !fused || k == steps || k % 7 == 0;
    sim.advance(!fused || k == steps, nullptr, !plain);
  }
  if (builds) *builds = sim.list.builds();
  std::vector<double> s = final_state(sim);
  CHECK(2 * sim.observe().contacts > static_cast<std::int64_t>(sim.grains.mobile_count()));  // dense: ~0.9 contacts per grain
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
  return s;
}
}  // namespace

TEST_CASE("determinism: 1 and 2 threads give bitwise the same dense pile after 1000 steps") {
  for (bool polydisperse : {false, true}) {
    for (double cohesion : {0.0, 0.8}) {
      CAPTURE(polydisperse);
      CAPTURE(cohesion);
      const std::vector<double> one = run_pile(1, false, 1000, cohesion, polydisperse);
      const std::vector<double> two = run_pile(2, false, 1000, cohesion, polydisperse);
      REQUIRE(one.size() == two.size());
      CHECK(std::equal(one.begin(), one.end(), two.begin()));
    }
  }
}

// A team of one does the kernel's work on the calling thread, outside any
// parallel region (Kernel::run: a region of one thread joins through a
// futex call). Called from inside another parallel region, it must still
// open one: its worksharing constructs would otherwise bind to the outer
// team, of which only one thread calls them (a deadlock, or the outer
// team's single taken by the wrong thread).
TEST_CASE("determinism: one thread runs the same pile inside another parallel region as outside it") {
  for (bool fused : {false, true}) {
    CAPTURE(fused);
    const std::vector<double> alone = run_pile(1, false, 300, 0.8, false, fused);
    std::vector<double> inside;
#pragma omp parallel num_threads(2)
    {
#pragma omp single
      inside = run_pile(1, false, 300, 0.8, false, fused);
    }
    REQUIRE(alone.size() == inside.size());
    CHECK(std::equal(alone.begin(), alone.end(), inside.begin()));
  }
}

TEST_CASE("determinism: shuffling the grain order does not change the physics") {
  const std::vector<double> plain = run_pile(2, false, 1000, 0.8);
  const std::vector<double> shuffled = run_pile(2, true, 1000, 0.8);
  REQUIRE(plain.size() == shuffled.size());
  CHECK(std::equal(plain.begin(), plain.end(), shuffled.begin()));
}

TEST_CASE("determinism: skipping the slot rows that cannot touch changes nothing, in a violent flow") {
  // The settled pile shaken (random velocities up to 4 d/tau, spins up to
  // 8 / tau): contacts begin within a few steps in rows last seen clear.
  // One run skips rows by their clearance (NeighbourList::clear_until),
  // the other forgets the clearances before every step; both must be
  // bitwise the same, and the first must have skipped many rows.
  for (bool polydisperse : {false, true}) {
    for (double cohesion : {0.0, 0.8}) {
      CAPTURE(polydisperse);
      CAPTURE(cohesion);
      auto run = [&](bool skipping, std::int64_t* skipped, std::int64_t* begun) {
        const std::size_t threshold = parallel_threshold();
        parallel_threshold() = 0;
        Simulation sim = falling_pile(0, cohesion);
        sim.grains = settled_pile(polydisperse);
        sim.settings.log_contacts = true;
        std::mt19937_64 random(5);
        std::uniform_real_distribution<double> u(-1.0, 1.0);
        for (std::size_t i = 0; i < sim.grains.size(); ++i) {
          if (sim.grains.frozen[i]) continue;
          sim.grains.vx[i] = 4.0 * u(random) / std::sqrt(3.0);
          sim.grains.vy[i] = 4.0 * u(random) / std::sqrt(3.0);
          sim.grains.vz[i] = 4.0 * u(random) / std::sqrt(3.0);
          sim.grains.wz[i] = 8.0 * u(random);
        }
        sim.setup();
        *skipped = 0;
        for (int k = 0; k < 600; ++k) {
          if (!skipping) sim.list.forget_clearances();
          sim.advance(false, nullptr, true);
          *skipped += sim.last_tally.rows_skipped;
        }
        *begun = static_cast<std::int64_t>(sim.ended_contacts.size());
        sim.advance();
        parallel_threshold() = threshold;
        return state_by_id(sim);
      };
      std::int64_t skipped = 0, none = 0, ended = 0, ended_too = 0;
      const std::vector<double> with = run(true, &skipped, &ended);
      const std::vector<double> without = run(false, &none, &ended_too);
      CHECK(none == 0);
      CHECK(skipped > 600 * 20);  // of about 400 * 8 / 8 = 400 rows per step
      CHECK(ended > 200);         // contacts did begin and end: the skipping was put to the test
      REQUIRE(with.size() == without.size());
      CHECK(std::equal(with.begin(), with.end(), without.begin()));
    }
  }
}

// The rows' clearances are measured per block of the kernel (256 grains):
// a block's travel adds its own grains' largest drift to that of the blocks
// its grains list (NeighbourList::partner_blocks). Four layers at rest (the
// first block) under four layers coming down at 2 d / tau (the second):
// the resting block's own drift is zero, so only its partner block's tells
// its rows that the gap is closing. A run that skips rows by their
// clearance must be bitwise the run that looks at every row every step.
TEST_CASE("determinism: a block at rest looks again at its rows when its partner block closes in") {
  auto run = [](bool skipping, int threads, std::int64_t* skipped, std::int64_t* touching_steps) {
    const std::size_t threshold = parallel_threshold();
    parallel_threshold() = 0;
    omp_set_num_threads(threads);
    Simulation sim = empty_simulation(8.4, 8.4);
    sim.settings.skin = 0.6;  // one list for the whole run (drifts up to 0.2 d): a build would look at every row again
    sim.settings.list_follows_flow = false;
    std::int64_t id = 1;
    for (int layer = 0; layer < 8; ++layer)  // 64 grains a layer, 1.05 d apart; the gap between the two halves 0.1 d
      for (int a = 0; a < 8; ++a)
        for (int b = 0; b < 8; ++b) {
          const bool falling = layer >= 4;
          add_grain(sim, id++, 0.5 + 1.05 * a, 0.5 + 1.05 * b, 1.0 + 1.05 * layer + (falling ? 0.05 : 0.0), 0.0, 0.0,
                    falling ? -2.0 : 0.0);
        }
    sim.setup();
    const GrainStore& g = sim.grains;
    REQUIRE(g.size() == 512);
    for (std::size_t i = 0; i < g.size(); ++i) REQUIRE((g.vz[i] < 0.0) == (i >= 256));  // the two blocks
    *skipped = 0;
    *touching_steps = 0;
    for (int k = 0; k < 1000; ++k) {
      if (!skipping) sim.list.forget_clearances();
      sim.advance(false, nullptr, k < 999);
      *skipped += sim.last_tally.rows_skipped;
      *touching_steps += sim.last_tally.max_overlap > 0.0;
    }
    CHECK(sim.list.builds() == 1);
    omp_set_num_threads(omp_get_num_procs());
    parallel_threshold() = threshold;
    return final_state(sim);
  };
  std::int64_t none = 0, looked_touching = 0;
  const std::vector<double> every_row = run(false, 1, &none, &looked_touching);
  CHECK(none == 0);
  CHECK(looked_touching > 20);  // the halves met (after about 500 steps: a collision lasts about 50)
  for (int threads : {1, 2}) {
    CAPTURE(threads);
    std::int64_t skipped = 0, touching = 0;
    const std::vector<double> skipping = run(true, threads, &skipped, &touching);
    CHECK(skipped > 1000 * 8);  // the resting layers' rows among themselves, and theirs across until the halves near
    CHECK(touching == looked_touching);
    REQUIRE(skipping.size() == every_row.size());
    CHECK(std::equal(skipping.begin(), skipping.end(), every_row.begin()));
  }
}

TEST_CASE("determinism: the fused next-step kick and drift give bitwise the same run as separate ones") {
  for (bool polydisperse : {false, true}) {
    for (double cohesion : {0.0, 0.8}) {
      CAPTURE(polydisperse);
      CAPTURE(cohesion);
      std::int64_t builds = 0;
      // A thin skin, so that the fused drift decides list rebuilds too.
      const std::vector<double> plain = run_pile(2, false, 1000, cohesion, polydisperse, false, nullptr, 0.002);
      const std::vector<double> fused = run_pile(2, false, 1000, cohesion, polydisperse, true, &builds, 0.002);
      CHECK(builds >= 10);
      REQUIRE(plain.size() == fused.size());
      CHECK(std::equal(plain.begin(), plain.end(), fused.begin()));
    }
  }
}

// The kernel keeps the partners' positions and velocities as records
// beside the store (force_loop.cpp), valid only for the store they were
// written for: two simulations stepped in turn on one thread must each
// run as they do alone (with records of the other's store taken for their
// own, the forces would be wrong from the second step on).
TEST_CASE("determinism: two simulations stepped in turn run as each alone") {
  const std::int64_t steps = 300;
  const std::vector<double> alone = run_pile(1, false, steps, 0.8, false, true);
  const std::vector<double> alone_shuffled = run_pile(1, true, steps, 0.8, false, true);
  omp_set_num_threads(1);
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;
  Simulation a = pile(false, 0.8), b = pile(true, 0.8);
  for (std::int64_t k = 1; k <= steps; ++k) {
    const bool plain = k == steps || k % 7 == 0;  // as run_pile's fused runs
    a.advance(k == steps, nullptr, !plain);
    b.advance(k == steps, nullptr, !plain);
  }
  const std::vector<double> sa = final_state(a), sb = final_state(b);
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
  REQUIRE(sa.size() == alone.size());
  REQUIRE(sb.size() == alone_shuffled.size());
  CHECK(std::equal(sa.begin(), sa.end(), alone.begin()));
  CHECK(std::equal(sb.begin(), sb.end(), alone_shuffled.begin()));
  // The shuffled store is the same physics: the same state by id.
  CHECK(std::equal(sa.begin(), sa.end(), sb.begin()));
}

// Between two fused steps the state lives in the simulation's records, and
// the store's x, v, w are behind (engine/grain_records.hpp): a copy taken
// there must carry the state and run on as the original does.
TEST_CASE("determinism: a simulation copied between two fused steps runs on as the original") {
  const std::int64_t steps = 300, copied_at = 150;
  const std::vector<double> alone = run_pile(1, false, steps, 0.8, false, true);
  omp_set_num_threads(1);
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;
  Simulation a = pile(false, 0.8);
  std::optional<Simulation> copy;
  for (std::int64_t k = 1; k <= steps; ++k) {
    const bool plain = k == steps || k % 7 == 0;  // as run_pile's fused runs
    Simulation& sim = copy ? *copy : a;
    sim.advance(k == steps, nullptr, !plain);
    if (k == copied_at) {
      REQUIRE(a.ahead());
      REQUIRE(a.records.store_behind);
      copy.emplace(a);
      a = pile(true, 0.0);  // the original's store and records are gone
    }
  }
  const std::vector<double> s = final_state(*copy);
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
  REQUIRE(s.size() == alone.size());
  CHECK(std::equal(s.begin(), s.end(), alone.begin()));
}

// The fused step writes its next records over the current ones once no
// block reads them any more (NextRecords, on large stores) or into a
// second copy (small ones): forced either way on a pile of 12 blocks, the
// runs must be bitwise the same on 1 and 2 threads. On 2 threads each
// share has blocks read from the other's, and whichever thread is done
// first takes blocks from the end of the other's.
TEST_CASE("determinism: the fused step's records written in place give bitwise the run of a second copy") {
  for (double cohesion : {0.0, 0.8}) {
    CAPTURE(cohesion);
    auto run = [&](int threads, bool in_place) {
      omp_set_num_threads(threads);
      const std::size_t threshold = parallel_threshold(), in_place_from = records_in_place_from();
      parallel_threshold() = 0;
      set_records_in_place_from(in_place ? 0 : ~std::size_t{0});
      Simulation sim = falling_pile(3000, cohesion, 12.0);
      sim.settings.skin = 0.02;  // rebuilds every few dozen steps: the fused drift decides them
      std::mt19937_64 random(11);  // shaken: the nearly touching grains collide within steps
      std::uniform_real_distribution<double> u(-1.0, 1.0);
      for (std::size_t i = 0; i < sim.grains.size(); ++i) {
        if (sim.grains.frozen[i]) continue;
        sim.grains.vx[i] = 2.0 * u(random);
        sim.grains.vy[i] = 2.0 * u(random);
        sim.grains.vz[i] = 2.0 * u(random);
        sim.grains.wx[i] = 4.0 * u(random);
      }
      sim.setup();
      for (std::int64_t k = 1; k <= 600; ++k) {
        const bool plain = k == 600 || k % 50 == 0;
        sim.advance(k == 600, nullptr, !plain);
        if (!plain) {
          CHECK(sim.records.next_pos3.empty() == in_place);  // the path asked for ran
          CHECK(sim.records.pos3.size() > 3 * sim.grains.size());
        }
      }
      CHECK(sim.list.builds() >= 5);
      CHECK(20 * sim.observe().contacts > static_cast<std::int64_t>(sim.grains.mobile_count()));  // colliding: 296 and 376 at the end
      std::vector<double> s = final_state(sim);
      omp_set_num_threads(omp_get_num_procs());
      parallel_threshold() = threshold;
      set_records_in_place_from(in_place_from);
      return s;
    };
    const std::vector<double> second_copy = run(1, false);
    for (int threads : {1, 2}) {
      CAPTURE(threads);
      const std::vector<double> in_place = run(threads, true);
      REQUIRE(in_place.size() == second_copy.size());
      CHECK(std::equal(in_place.begin(), in_place.end(), second_copy.begin()));
    }
    const std::vector<double> two = run(2, false);
    CHECK(std::equal(two.begin(), two.end(), second_copy.begin()));
  }
}

// A fused step runs a group of 8 frozen grains on a path of its own
// (Kernel::frozen_group): their records copied to the next step's, their
// offset from the list's mean flow measured, nothing else. Two scenes:
//   - rows of grains sliding at 4 d / tau past a row of frozen posts in
//     each layer, none touching: the mean flow at the posts' height is
//     most of 4, and the posts stray from it the furthest, so their offsets
//     decide when the list expires (24 posts: whole groups, none on the
//     whole path; without their offsets the list would live 7 x longer);
//   - the same with the last row of each layer moved to 0.9 d of the
//     posts, 8 grains between them, so that they hit them. The posts'
//     offset over each step (0.85 of 4 dt) is then what bounds how fast a
//     slider's gap to a post may close (NeighbourList::travel, the rows'
//     clearances): the sliders' own (0.15 of 4 dt) would let a slider's
//     row sleep through its collision;
//   - a pile sliding at 4 without gravity through posts frozen among its
//     grains (every 10th), carrying the pile's velocity (which the
//     contacts must see), colliding with them.
// A build puts frozen grains first in the store, so they fill whole
// groups. A fused run (only its last step plain) must be bitwise the run
// of plain steps, which take every grain the whole way, with the same list
// builds.
TEST_CASE("determinism: the fused step's frozen groups give bitwise the run of plain steps") {
  enum class Scene { rows_past_posts, rows_into_posts, pile_through_posts };
  auto rows_and_posts = [](bool into_posts) {
    Simulation sim = empty_simulation(12.0, 12.0);
    std::int64_t id = 1;
    for (int layer = 0; layer < 3; ++layer)
      for (int row = 0; row < 8; ++row) {  // 1.5 d apart: 7 rows of 6 that slide, then a row of 8 posts
        // hits: 8 grains midway between the posts, 0.9 d from their row (8, so
        // that these grains, which alone list partners, fill whole groups:
        // lane balance puts them first, the posts after them)
        const bool posts = row == 7, hits = into_posts && row == 6;
        const double y = 0.75 + 1.5 * row + (hits ? 0.6 : 0.0);
        for (int k = 0; k < (posts || hits ? 8 : 6); ++k)
          add_grain(sim, id++, posts ? 0.75 + 1.5 * k : hits ? 1.5 * k : 0.5 + 2.0 * k, y, 1.0 + 2.0 * layer,
                    posts ? 0.0 : 4.0, 0.0, 0.0, posts);
      }
    return sim;
  };
  auto pile_through_posts = [] {
    Simulation sim = falling_pile(1500, 0.0, 12.0);
    sim.settings.gravity_g = 0.0;  // the pile keeps its speed
    GrainStore& g = sim.grains;
    std::mt19937_64 random(5);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (std::size_t i = 0; i < g.size(); ++i) {
      g.frozen[i] = g.id[i] % 10 == 0 ? 1 : 0;
      g.vx[i] = 4.0 + 0.05 * u(random);
      g.vy[i] = 0.05 * u(random);
      g.vz[i] = 0.05 * u(random);
    }
    return sim;
  };
  auto run = [](Simulation sim, bool posts_only, int threads, bool fused, std::int64_t& builds,
                std::int64_t& post_contacts) {
    omp_set_num_threads(threads);
    const std::size_t threshold = parallel_threshold();
    parallel_threshold() = 0;
    sim.settings.skin = 0.3;  // wide: the list may outlive the plain bound while the flow bound holds
    sim.setup();
    const GrainStore& g = sim.grains;
    std::size_t frozen_groups = 0;  // whole groups of frozen grains: the path runs
    for (std::size_t i0 = 0; i0 + 8 <= g.size(); i0 += 8)
      frozen_groups +=
          std::all_of(g.frozen.begin() + i0, g.frozen.begin() + i0 + 8, [](std::uint8_t f) { return f != 0; });
    if (posts_only) CHECK(frozen_groups == 3);  // every post: no frozen lane takes the whole path
    else CHECK(frozen_groups >= 16);
    post_contacts = 0;  // steps with some contact (in the rows, only a slider and a post can touch)
    for (std::int64_t k = 1; k <= 1500; ++k) {
      sim.advance(k == 1500, nullptr, fused && k < 1500);
      post_contacts += sim.last_tally.max_overlap > 0.0;
    }
    builds = sim.list.builds();
    std::vector<double> s = final_state(sim);
    omp_set_num_threads(omp_get_num_procs());
    parallel_threshold() = threshold;
    return s;
  };
  for (Scene which : {Scene::rows_past_posts, Scene::rows_into_posts, Scene::pile_through_posts}) {
    CAPTURE(static_cast<int>(which));
    const bool posts_only = which != Scene::pile_through_posts;
    const Simulation scene =
        posts_only ? rows_and_posts(which == Scene::rows_into_posts) : pile_through_posts();
    std::int64_t plain_builds = 0, plain_contacts = 0;
    const std::vector<double> plain = run(scene, posts_only, 1, false, plain_builds, plain_contacts);
    CHECK(plain_builds >= 3);  // rows past posts: a build every 429 steps, when the posts' offsets use up the skin
    if (which == Scene::rows_past_posts) CHECK(plain_contacts == 0);
    else CHECK(plain_contacts > 0);
    for (int threads : {1, 2}) {
      CAPTURE(threads);
      std::int64_t builds = 0, contacts = 0;
      const std::vector<double> fused = run(scene, posts_only, threads, true, builds, contacts);
      CHECK(builds == plain_builds);
      CHECK(contacts == plain_contacts);
      REQUIRE(fused.size() == plain.size());
      CHECK(std::equal(fused.begin(), fused.end(), plain.begin()));
    }
  }
}

// A thermo row alone no longer takes a plain step: the fused step measures
// and leaves this step's x, v and w in the store for observe()
// (Simulation::advance, the run loop). Its row must be the row a plain
// step gives, bit for bit, and the run go on as if it were plain.
TEST_CASE("determinism: a row measured in the fused step is bitwise the row of a plain step") {
  const std::size_t threshold = parallel_threshold(), in_place_from = records_in_place_from();
  parallel_threshold() = 0;  // thread even this small pile
  omp_set_num_threads(2);
  for (bool in_place : {false, true}) {
    set_records_in_place_from(in_place ? 0 : ~std::size_t{0});
    for (bool polydisperse : {false, true}) {
    for (double cohesion : {0.0, 0.8}) {
      CAPTURE(in_place);
      CAPTURE(polydisperse);
      CAPTURE(cohesion);
      Simulation fused = pile(false, cohesion, polydisperse, 0.002);  // a thin skin: rebuilds between rows
      Simulation plain = pile(false, cohesion, polydisperse, 0.002);
      const std::int64_t steps = 600;
      int rows = 0;
      for (std::int64_t k = 1; k <= steps; ++k) {
        const bool row = k % 25 == 0 && k != steps;  // (the last step is plain: final_state reads it)
        fused.advance(row, nullptr, k != steps);
        plain.advance(row, nullptr, !row && k != steps && k % 3 != 0);
        if (!row) {
          if (fused.ahead()) CHECK_THROWS_AS(fused.observe(), std::logic_error);  // a step nobody measured
          continue;
        }
        REQUIRE(fused.ahead() == !in_place);  // written in place (a large store), a row is a plain step
        REQUIRE(fused.measured_ahead() == !in_place);
        REQUIRE_FALSE(plain.ahead());
        const Observables a = fused.observe(), b = plain.observe();
        CHECK(a.step == b.step);
        CHECK(a.kinetic_translational == b.kinetic_translational);
        CHECK(a.kinetic_rotational == b.kinetic_rotational);
        CHECK(a.potential_gravity == b.potential_gravity);
        CHECK(a.energy_normal_spring == b.energy_normal_spring);
        CHECK(a.energy_tangential_spring == b.energy_tangential_spring);
        CHECK(a.energy_cohesion == b.energy_cohesion);
        CHECK(a.contacts == b.contacts);
        CHECK(a.max_overlap == b.max_overlap);
        CHECK(a.work_gravity == b.work_gravity);
        CHECK(a.work_normal_spring == b.work_normal_spring);
        CHECK(a.work_tangential == b.work_tangential);
        CHECK(a.work_cohesion == b.work_cohesion);
        CHECK(a.dissipation_normal == b.dissipation_normal);
        CHECK(a.dissipation_friction == b.dissipation_friction);
        CHECK(a.budget_residual == b.budget_residual);
        CHECK(a.kinetic_translational > 0.0);
        CHECK(a.contacts > 0);
        ++rows;
      }
      CHECK(rows == 23);
      CHECK(fused.list.builds() >= 3);
      const std::vector<double> sa = final_state(fused), sb = final_state(plain);
      REQUIRE(sa.size() == sb.size());
      CHECK(std::equal(sa.begin(), sa.end(), sb.begin()));
    }
    }
  }
  set_records_in_place_from(in_place_from);
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
}

// The neighbour list measured against the mean flow (engine/flow_reference.hpp):
// it outlives the plain skin bound in a shear flow and never misses a pair,
// falls back to the plain bound where the flow is not smooth, and a restart
// after the list was reordered goes on bit for bit.
#include <doctest/doctest.h>

#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <random>
#include <set>

#include "engine/parallel.hpp"
#include "io/checkpoint.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {

double shear(double z) { return 1.5 * (z - 4.0); }            // 1.5 / tau: the top moves 12 d/tau past the bottom
double slabs(double z) { return z < 4.4 ? -3.0 : 3.0; }       // two slabs sliding past each other: no smooth profile
double plug(double z) { return 5.0 + 0.0 * z; }               // everything moving together

struct ListLife {
  std::int64_t builds = 0;
  std::size_t missed = 0;
  std::size_t reorders = 0;  // steps at which the list's order changed without a build
};

// Runs 1500 steps (fused and separate drifts mixed) and checks the list
// against brute force at every step.
ListLife run_gas(double (*u)(double), double noise, bool follow, double cohesion_A = 0.0, double push = 0.0) {
  Simulation sim = sheared_gas(u, noise, cohesion_A);
  sim.settings.list_follows_flow = follow;
  sim.settings.gravity_g = push;  // along +x: every grain accelerates alike
  sim.settings.angle_deg = 90.0;
  sim.setup();
  ListLife life;
  AlignedVector<std::uint32_t> before = sim.list.neighbour;
  std::int64_t builds = sim.list.builds();
  for (int k = 1; k <= 1500; ++k) {
    sim.advance(false, nullptr, k % 5 != 0);
    sim.records.write_back(sim.grains, sim.list.flow);  // a fused step leaves the store behind; the chain goes on
    life.missed += missed_pairs(sim);
    if (sim.list.builds() == builds && sim.list.neighbour != before) ++life.reorders;
    builds = sim.list.builds();
    before = sim.list.neighbour;
  }
  life.builds = sim.list.builds();
  return life;
}

}  // namespace

TEST_CASE("flow reference: a fitted profile, its slope and the empty layers between") {
  GrainStore g;
  // Grains at heights 0.25 .. 3.75 and 6.25 .. 7.75 (none in between), moving
  // with u = (2 z, 0, -z) plus a frozen one at rest.
  std::int64_t id = 1;
  for (double z : {0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.25, 3.75, 6.25, 6.75, 7.25, 7.75}) {
    const std::size_t i = g.add(id++, 0.0, 0.0, z, 0.5, 1.0, false);
    g.vx[i] = 2.0 * z;
    g.vz[i] = -z;
  }
  g.z_built = g.z;
  FlowReference flow;
  flow.reset(g.size(), 1.1);
  flow.fit(g, 1.0, FlowReference{}, 0.0);
  REQUIRE(flow.vx.size() == 8);  // layers [0.25, 1.25) .. [7.25, 8.25), nodes at their middles
  // Each filled layer holds two grains, 0.25 and 0.75 into it; the empty
  // ones (4 and 5) lie on the line between their neighbours: at the node
  // zc, V = (2 (zc - 0.25), 0, -(zc - 0.25)).
  for (std::size_t k = 0; k < 8; ++k) {
    const double zc = 0.25 + (static_cast<double>(k) + 0.5) * 1.0;
    CHECK(flow.vx[k] == doctest::Approx(2.0 * (zc - 0.25)).epsilon(1e-12));
    CHECK(flow.vy[k] == 0.0);
    CHECK(flow.vz[k] == doctest::Approx(-(zc - 0.25)).epsilon(1e-12));
  }
  CHECK(flow.slope == doctest::Approx(std::sqrt(5.0)).epsilon(1e-9));
  CHECK(flow.speed == doctest::Approx(std::sqrt(5.0) * 7.5).epsilon(1e-9));
  double ux, uy, uz;
  flow.velocity_at(4.0, ux, uy, uz);  // between the nodes: on the line
  CHECK(ux == doctest::Approx(7.5));
  CHECK(uz == doctest::Approx(-3.75));
  flow.velocity_at(-3.0, ux, uy, uz);  // constant beyond the end nodes
  CHECK(ux == doctest::Approx(1.0));
  CHECK(flow.grain_vx[0] == doctest::Approx(1.0f));
  CHECK(flow.grain_vx.back() == doctest::Approx(15.0f));
  // The order of the grains does not change the profile by a bit.
  std::vector<std::size_t> order(g.size());
  std::iota(order.rbegin(), order.rend(), 0);
  g.permute(order);
  FlowReference reversed;
  reversed.reset(g.size(), 1.1);
  reversed.fit(g, 1.0, FlowReference{}, 0.0);
  CHECK(reversed.vx == flow.vx);
  CHECK(reversed.vz == flow.vz);
  CHECK(reversed.slope == flow.slope);
}

TEST_CASE("flow reference: while the bound is within the skin no unlisted pair can reach, whatever the motion") {
  // Grains at random in a periodic box move on straight lines with a steep
  // shear profile (and, in turn, with noise on it, or with noise alone), or
  // on parabolas with a steep profile of acceleration: at
  // each time the bound allows, every pair the list does not hold is still
  // beyond reach, and no listed pair's separation changed by more than the
  // bound. Leaving out any term of the bound fails this.
  const Box box{10.0, 10.0};
  const double skin = 0.2, reach = 0.0;
  struct Case {
    double noise, gradient;
    bool fitted;  // else the exact profile: the grains follow V to the last bit, E = 0
    double push_gradient = 0.0;  // with the exact profile: a_x = push_gradient (z - 5), A the same
  };
  for (const Case c : {Case{0.0, 4.0, false}, Case{0.0, 4.0, true}, Case{0.3, 4.0, true}, Case{0.3, 0.0, true},
                       Case{0.0, 0.0, false, 80.0}}) {
    {
      const double noise = c.noise, gradient = c.gradient, push = c.push_gradient;
      CAPTURE(push);
      CAPTURE(noise);
      CAPTURE(gradient);
      CAPTURE(c.fitted);
      std::mt19937_64 random(3);
      std::uniform_real_distribution<double> at(0.0, 10.0), v(-1.0, 1.0), r(0.4, 0.6);
      std::vector<double> accel_x;
      GrainStore g;
      for (std::int64_t id = 1; id <= 600; ++id) {
        const std::size_t i = g.add(id, at(random), at(random), at(random), r(random), 1.0, c.fitted && id % 10 == 0);
        if (g.frozen[i]) continue;
        g.vx[i] = gradient * (g.z[i] - 5.0) + noise * v(random);
        g.vy[i] = noise * v(random);
        g.vz[i] = noise * v(random);
      }
      g.x_built = g.x;
      g.y_built = g.y;
      g.z_built = g.z;
      NeighbourList list;
      list.build(g, box, reach, skin, ContactTable{});
      if (c.fitted) {
        list.flow.fit(g, list.flow.pair_reach, FlowReference{}, 0.0);
      } else {
        FlowReference& f = list.flow;
        f.z_min = 0.0;
        f.layer = 1.0;
        for (std::vector<double>* node : {&f.vx, &f.vy, &f.vz, &f.ax, &f.ay, &f.az}) node->assign(10, 0.0);
        for (std::size_t k = 0; k < 10; ++k) {
          f.vx[k] = gradient * (static_cast<double>(k) + 0.5 - 5.0);
          f.ax[k] = push * (static_cast<double>(k) + 0.5 - 5.0);
        }
        f.slope = gradient;
        f.speed = 4.5 * gradient;
        f.slope_a = push;
        f.speed_a = 4.5 * push;
        f.assign(g);
        for (std::size_t i = 0; i < g.size(); ++i) g.vx[i] = g.frozen[i] ? 0.0 : f.grain_vx[i];
        accel_x.assign(f.grain_ax.begin(), f.grain_ax.end());
      }
      accel_x.resize(g.size(), 0.0);
      std::set<std::pair<std::size_t, std::size_t>> listed;
      for (std::size_t i = 0; i < g.size(); ++i)
        for (std::size_t k = 0; k < list.count[i]; ++k) listed.insert({i, list.neighbour[list.slot(i, k)]});
      std::size_t checked = 0;
      double closest = 1e300;  // of an unlisted pair: its gap beyond reach
      for (double t = 0.001; t < 1.0; t += 0.001) {
        double max_off = 0.0;
        for (std::size_t i = 0; i < g.size(); ++i) {
          const double ox = (t * g.vx[i] + 0.5 * t * t * accel_x[i]) -
                            (t * list.flow.grain_vx[i] + 0.5 * t * t * list.flow.grain_ax[i]),
                       oy = t * g.vy[i] - t * list.flow.grain_vy[i], oz = t * g.vz[i] - t * list.flow.grain_vz[i];
          max_off = std::max(max_off, std::sqrt(ox * ox + oy * oy + oz * oz));
        }
        const double bound = list.flow.spread(max_off, t, 0.5 * t * t);
        if (bound > skin) break;
        for (std::size_t i = 0; i < g.size(); ++i) {
          if (g.frozen[i]) continue;
          for (std::size_t j = 0; j < g.size(); ++j) {
            if (j == i) continue;
            const double x0 = box.image_x(g.x[i] - g.x[j]), y0 = box.image_y(g.y[i] - g.y[j]), z0 = g.z[i] - g.z[j];
            const double dx = t * (g.vx[i] - g.vx[j]) + 0.5 * t * t * (accel_x[i] - accel_x[j]),
                         dy = t * (g.vy[i] - g.vy[j]), dz = t * (g.vz[i] - g.vz[j]);
            const double range = g.radius[i] + g.radius[j] + reach;
            if (listed.count({i, j})) {
              CHECK(std::sqrt(dx * dx + dy * dy + dz * dz) <= bound);
              continue;
            }
            if (x0 * x0 + y0 * y0 + z0 * z0 > 9.0) continue;  // 3 d apart: no closer than 3 (1 - L) - 2 E > range
            const double xt = box.image_x(x0 + dx), yt = box.image_y(y0 + dy), zt = z0 + dz;
            const double rt = std::sqrt(xt * xt + yt * yt + zt * zt);
            ++checked;
            closest = std::min(closest, rt - range);
            CHECK(rt >= range);
          }
        }
      }
      MESSAGE("unlisted pairs checked " << checked << ", the closest " << closest / skin << " skin from reach");
      // The bound was put to the test: a pair came within 0.7 skin (the
      // shear closes a pair at 45 degrees by at most half the bound).
      if (!c.fitted) CHECK(closest < 0.7 * skin);
    }
  }
}

TEST_CASE("flow reference: the list outlives the skin in a shear flow and never misses a pair") {
  const ListLife plain = run_gas(shear, 0.3, false);
  const ListLife followed = run_gas(shear, 0.3, true);
  MESSAGE("builds in 1500 steps: plain criterion " << plain.builds << ", following the flow " << followed.builds
                                                   << " (" << followed.reorders << " reorders)");
  CHECK(plain.missed == 0);
  CHECK(followed.missed == 0);
  // The top moves 6 d/tau: the plain bound lasts 0.05 / 6 tau, about 80 steps.
  CHECK(plain.builds >= 15);
  CHECK(followed.builds * 3 <= plain.builds);
  CHECK(followed.reorders >= 2);
  SUBCASE("with cohesion") {
    const ListLife coh = run_gas(shear, 0.3, true, 0.8);
    CHECK(coh.missed == 0);
    CHECK(coh.builds * 3 <= plain.builds);
  }
  SUBCASE("a plug moving as one lives as long as it likes") {
    const ListLife p = run_gas(plug, 0.3, true);
    CHECK(p.missed == 0);
    CHECK(p.builds * 3 <= plain.builds);
  }
}

TEST_CASE("flow reference: an accelerating flow keeps its list too (the t^2 term)") {
  // The sheared gas pushed along x at 100 d/tau^2: the plain bound lasts
  // sqrt(0.1 / 100) tau, about 300 steps, whatever the shear.
  const ListLife plain = run_gas(shear, 0.3, false, 0.0, 100.0);
  const ListLife followed = run_gas(shear, 0.3, true, 0.0, 100.0);
  MESSAGE("pushed, builds in 1500 steps: plain " << plain.builds << ", following " << followed.builds);
  CHECK(plain.missed == 0);
  CHECK(followed.missed == 0);
  CHECK(followed.builds * 2 <= plain.builds);
}

TEST_CASE("flow reference: where the flow has no smooth profile the plain bound decides") {
  const ListLife plain = run_gas(slabs, 0.3, false);
  const ListLife followed = run_gas(slabs, 0.3, true);
  MESSAGE("two slabs, builds in 1500 steps: plain " << plain.builds << ", following " << followed.builds);
  CHECK(plain.missed == 0);
  CHECK(followed.missed == 0);
  CHECK(followed.builds <= plain.builds);
}

TEST_CASE("flow reference: 1 and 2 threads, and a restart after a reorder, give bitwise the same run") {
  const auto state = kinematic_state;
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;
  auto straight = [&](int threads) {
    omp_set_num_threads(threads);
    Simulation sim = sheared_gas(shear, 0.3, 0.0);
    sim.setup();
    for (int k = 1; k <= 900; ++k) sim.advance(false, nullptr, k % 9 != 0 && k != 900);
    return sim;
  };
  const Simulation one = straight(1), two = straight(2);
  CHECK(state(one) == state(two));
  CHECK(one.list.builds() == two.list.builds());

  omp_set_num_threads(2);
  Simulation sim = sheared_gas(shear, 0.3, 0.0);
  sim.setup();
  int k = 1;
  // On to a step where the list has been reordered since its build.
  for (; k <= 900 && (sim.list.slot_order().empty() || k < 300); ++k) sim.advance(false, nullptr, false);
  REQUIRE(k < 900);
  REQUIRE(!sim.list.slot_order().empty());
  const std::string scene = "[run]\ndt = 1e-4\n";
  Simulation resumed = restore_checkpoint(capture_checkpoint(sim, scene), sim.params);
  CHECK(resumed.list.neighbour == sim.list.neighbour);
  CHECK(resumed.list.flow.vx == sim.list.flow.vx);
  CHECK(resumed.list.flow.grain_vx == sim.list.flow.grain_vx);
  CHECK(resumed.list.flow.drifts == sim.list.flow.drifts);
  omp_set_num_threads(1);
  for (; k <= 900; ++k) resumed.advance(false, nullptr, k % 9 != 0 && k != 900);
  CHECK(state(resumed) == state(one));
  CHECK(resumed.list.builds() == one.list.builds());
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
}

TEST_CASE("flow reference: a reorder between fused steps reads the records, and the run stays bit for bit") {
  // The engine reorders from the records the fused step leaves (the store
  // behind them), without writing the state back, and builds after writing
  // back only the kinematics. Against the reorder of the same state
  // written back to the store: the same slots; and a run of fused steps
  // throughout against one whose state goes back to the store before every
  // step: the same run.
  auto state = [](Simulation& sim) {
    sim.records.write_back(sim.grains, sim.list.flow);
    std::vector<double> s;
    const GrainStore& g = sim.grains;
    for (std::size_t i = 0; i < g.size(); ++i)
      for (double v : {g.x[i], g.y[i], g.z[i], g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i]}) s.push_back(v);
    return s;
  };
  auto slots = [](const Simulation& sim) {
    std::vector<double> s;
    for (std::size_t i = 0; i < sim.grains.size(); ++i)
      for (std::size_t k = 0; k < sim.list.count[i]; ++k) {
        const std::size_t at = sim.list.slot(i, k);
        const std::array<double, 3> u = sim.list.history_of(at);
        s.insert(s.end(), {static_cast<double>(sim.list.neighbour[at]), static_cast<double>(sim.list.flags[at]), u[0], u[1], u[2]});
      }
    return s;
  };
  Simulation kept = sheared_gas(shear, 0.3, 0.0);
  kept.setup();
  Simulation written = kept;
  std::size_t reorders = 0;
  for (int k = 1; k <= 900; ++k) {
    if (k == 450) {  // the list is old by now: a reorder moves many slots
      REQUIRE(kept.records.store_behind);
      Simulation from_records = kept, from_store = kept;
      from_records.list.reorder(from_records.grains, from_records.box, from_records.records.pos3.data());
      from_store.records.write_back(from_store.grains, from_store.list.flow);
      from_store.list.reorder(from_store.grains, from_store.box);
      CHECK(slots(from_records) != slots(kept));
      CHECK(slots(from_records) == slots(from_store));
    }
    const std::int64_t builds = kept.list.builds();
    const std::vector<std::uint32_t> before(kept.list.neighbour.begin(), kept.list.neighbour.end());
    kept.advance(false, nullptr, true);
    written.records.write_back(written.grains, written.list.flow);
    written.advance(false, nullptr, true);
    if (kept.list.builds() == builds &&
        !std::equal(before.begin(), before.end(), kept.list.neighbour.begin(), kept.list.neighbour.end()))
      ++reorders;
  }
  CHECK(reorders >= 2);
  // Builds too: the engine frees the build reference before a build
  // without giving the store its build positions back (write_back_for_build).
  CHECK(kept.list.builds() >= 3);
  CHECK(kept.list.builds() == written.list.builds());
  CHECK(state(kept) == state(written));
}

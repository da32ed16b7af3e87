#pragma once
// Small helpers to set up engine-level test cases without files.
#include <cmath>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "engine/simulation.hpp"

namespace plugflow::testing {

inline Simulation empty_simulation(double lx = 10.0, double ly = 10.0) {
  Simulation sim;
  sim.box = Box{lx, ly};
  sim.settings.dt = 1e-4;
  sim.settings.gravity_g = 0.0;
  sim.settings.angle_deg = 0.0;
  return sim;
}

inline std::size_t add_grain(Simulation& sim, std::int64_t id, double x, double y, double z, double vx = 0,
                             double vy = 0, double vz = 0, bool frozen = false) {
  const std::size_t i = sim.grains.add(id, x, y, z, 0.5, 1.0, frozen);
  sim.grains.vx[i] = vx;
  sim.grains.vy[i] = vy;
  sim.grains.vz[i] = vz;
  return i;
}

inline std::size_t index_of(const GrainStore& g, std::int64_t id) {
  for (std::size_t i = 0; i < g.size(); ++i)
    if (g.id[i] == id) return i;
  return g.size();
}

// Pairs within reach (touching, or in the cohesive well) that the list does
// not hold, by brute force over all pairs and periodic images.
inline std::size_t missed_pairs(const Simulation& sim) {
  const GrainStore& g = sim.grains;
  const NeighbourList& list = sim.list;
  std::set<std::pair<std::size_t, std::size_t>> listed;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t k = 0; k < list.count[i]; ++k) listed.insert({i, list.neighbour[list.slot(i, k)]});
  std::size_t missed = 0;
  const double reach = sim.interaction_reach();
  for (std::size_t i = 0; i < g.size(); ++i) {
    if (g.frozen[i]) continue;
    for (std::size_t j = 0; j < g.size(); ++j) {
      if (j == i) continue;
      const double dx = sim.box.image_x(g.x[i] - g.x[j]), dy = sim.box.image_y(g.y[i] - g.y[j]),
                   dz = g.z[i] - g.z[j];
      const double range = g.radius[i] + g.radius[j] + reach;
      if (dx * dx + dy * dy + dz * dz < range * range && !listed.count({i, j})) ++missed;
    }
  }
  return missed;
}

// A dense gas in a periodic box of 8 x 4 (x, y) and 8 d high, without
// gravity: grains on a jittered lattice of spacing 1.1 with the velocity
// profile u(z) (along x) plus random velocities of `noise` d/tau. Soft
// grains, so that they collide often but never overlap much.
inline Simulation sheared_gas(double (*u)(double), double noise, double cohesion_A) {
  Simulation sim = empty_simulation(8.8, 4.4);
  sim.params.kn = 2e4;
  sim.params.kt = 2e4 * 2.0 / 7.0;
  sim.params.cohesion_A = cohesion_A;
  std::mt19937_64 random(11);
  std::uniform_real_distribution<double> jitter(-0.04, 0.04), v(-1.0, 1.0);
  std::int64_t id = 1;
  for (int ix = 0; ix < 8; ++ix)
    for (int iy = 0; iy < 4; ++iy)
      for (int iz = 0; iz < 8; ++iz) {
        const double z = 0.6 + 1.1 * iz + jitter(random);
        add_grain(sim, id++, 0.55 + 1.1 * ix + jitter(random), 0.55 + 1.1 * iy + jitter(random), z,
                  u(z) + noise * v(random), noise * v(random), noise * v(random));
      }
  return sim;
}

// x, y, z, v and w of every grain in store order, one after another: for
// bitwise comparisons of two runs.
inline std::vector<double> kinematic_state(const Simulation& sim) {
  std::vector<double> s;
  const GrainStore& g = sim.grains;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (double v : {g.x[i], g.y[i], g.z[i], g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i]}) s.push_back(v);
  return s;
}

}  // namespace plugflow::testing

#include "engine/scene_builder.hpp"

namespace plugflow::testing {

// A pile of `count` grains dropped on a frozen, slightly rough square floor in
// a small periodic box, tilted 24 degrees, optionally cohesive. Not settled.
inline Simulation falling_pile(std::int64_t count, double cohesion_A = 0.0, double l = 6.0) {
  Simulation sim = empty_simulation(l, l);
  sim.settings.gravity_g = 1.0;
  sim.settings.angle_deg = 24.0;
  sim.params.cohesion_A = cohesion_A;
  std::int64_t id = 1;
  const int n = static_cast<int>(l);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy)
      sim.grains.add(id++, (ix + 0.5) * l / n, (iy + 0.5) * l / n, 0.1 * std::sin(3.0 * ix + 7.0 * iy), 0.5, 1.0, true, 2);
  PileRecipe pile;
  pile.count = count;
  pile.seed = 7;
  pile.spacing = 1.02;  // nearly touching: the pile is dense within a few hundred steps
  place_pile(sim.grains, sim.box, pile, id);
  return sim;
}

}  // namespace plugflow::testing

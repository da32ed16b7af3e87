#pragma once
// Small helpers to set up engine-level test cases without files.
#include <cmath>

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

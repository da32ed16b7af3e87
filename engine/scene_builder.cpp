#include "engine/scene_builder.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>

#include "engine/integrator.hpp"
#include "engine/simulation.hpp"
#include "engine/stability.hpp"

namespace plugflow {

namespace {

constexpr double kRadius = 0.5, kMass = 1.0;

struct Lattice {
  int nx, ny;
  double sx, sy;
};
Lattice lattice_for(const Box& box, double spacing) {
  Lattice l{std::max(1, static_cast<int>(std::floor(box.lx / spacing))),
            std::max(1, static_cast<int>(std::floor(box.ly / spacing))), 0, 0};
  l.sx = box.lx / l.nx;
  l.sy = box.ly / l.ny;
  return l;
}

// Grains placed on a jittered lattice with spacing >= `spacing` > 1:
// neighbours along each axis stay at least 1 apart, so nothing overlaps.
double fill_lattice(GrainStore& g, const Box& box, std::int64_t count, double spacing, double z0,
                    std::mt19937_64& rng, std::int64_t first_id, bool frozen, double speed) {
  const Lattice l = lattice_for(box, spacing);
  const double jitter_x = 0.5 * (l.sx - 1.0), jitter_y = 0.5 * (l.sy - 1.0), jitter_z = 0.5 * (spacing - 1.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double top = z0;
  for (std::int64_t k = 0; k < count; ++k) {
    const std::int64_t layer = k / (static_cast<std::int64_t>(l.nx) * l.ny);
    const std::int64_t in_layer = k % (static_cast<std::int64_t>(l.nx) * l.ny);
    const double px = (static_cast<double>(in_layer % l.nx) + 0.5) * l.sx + jitter_x * unit(rng);
    const double py = (static_cast<double>(in_layer / l.nx) + 0.5) * l.sy + jitter_y * unit(rng);
    const double pz = z0 + static_cast<double>(layer) * spacing + jitter_z * unit(rng);
    const std::size_t i = g.add(first_id + k, px, py, pz, kRadius, kMass, frozen);
    Box::wrap(g.x[i], box.lx);
    Box::wrap(g.y[i], box.ly);
    g.vx[i] = speed * unit(rng);
    g.vy[i] = speed * unit(rng);
    g.vz[i] = speed * unit(rng);
    top = std::max(top, pz);
  }
  return top;
}

// A disordered floor that nothing falls through: frozen grains at random
// positions, 5 per d^2 in a thin layer (frozen grains may overlap, they
// never interact), so the packing settled on it does not crystallise.
void random_floor(GrainStore& g, const Box& box, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> ux(0.0, box.lx), uy(0.0, box.ly), uz(-0.3, 0.0);
  const auto count = static_cast<std::int64_t>(std::ceil(5.0 * box.lx * box.ly));
  for (std::int64_t k = 0; k < count; ++k) g.add(k + 1, ux(rng), uy(rng), uz(rng), kRadius, kMass, true);
}

}  // namespace

GrainStore build_rough_base(const Box& box, const ContactParams& params, const BaseRecipe& recipe,
                            std::int64_t first_id, const Progress& progress) {
  std::mt19937_64 rng(recipe.seed);
  Simulation sim;
  sim.box = box;
  sim.params = params;
  sim.settings.named_stability_limit = collision_estimates(params, 1.0, recipe.dt).stability_limit;
  sim.params.mu = 0.0;
  sim.params.cohesion_A = 0.0;
  sim.params.gamma_t = 0.0;
  sim.settings.dt = recipe.dt;
  sim.settings.angle_deg = 0.0;
  sim.settings.tilt_step = 0;
  random_floor(sim.grains, box, rng);
  const std::int64_t floor_count = static_cast<std::int64_t>(sim.grains.size());
  // Enough loose grains for a packing thickness + 6 d high at volume fraction ~0.6.
  const double layers = recipe.thickness + 6.0;
  const auto count = static_cast<std::int64_t>(std::ceil(layers * box.lx * box.ly * 0.6 / (std::numbers::pi / 6.0)));
  fill_lattice(sim.grains, box, count, 1.15, 1.2, rng, floor_count + 1, false, 0.5);

  // A numerical failure says where it happened: the steps it names are
  // the base's own, before the scene's run begins.
  auto settling = [](auto&& work) {
    try {
      work();
    } catch (const NumericalFailure& e) {
      throw NumericalFailure(e.step, std::string("while the rough base settled (a packing of its own, frictionless "
                                                 "and without cohesion, at the scene's dt; its own steps): ") +
                                         e.what());
    }
  };
  settling([&] { sim.setup(); });
  const auto max_steps = static_cast<std::int64_t>(recipe.max_settle_time / recipe.dt);
  // Frictionless packings ring for a long time; after the first collapse the
  // velocities are quenched every 0.5 tau (the packing falls a little,
  // collides, and stops), which reaches rest in a few tau without changing
  // what kind of packing it is.
  const std::int64_t check_every = std::max<std::int64_t>(1, static_cast<std::int64_t>(0.5 / recipe.dt));
  const std::int64_t quench_after = static_cast<std::int64_t>(3.0 / recipe.dt);
  // Rest is judged where the slab is cut: a frictionless free surface has no
  // angle of repose and keeps creeping long after the interior is still.
  const double z_top_cut = 3.0 + recipe.thickness;
  auto slab_kinetic_energy_per_grain = [&] {
    double ke = 0.0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < sim.grains.size(); ++i) {
      if (sim.grains.frozen[i] || sim.grains.z[i] > z_top_cut + 1.0) continue;
      ke += 0.5 * sim.grains.mass[i] *
            (sim.grains.vx[i] * sim.grains.vx[i] + sim.grains.vy[i] * sim.grains.vy[i] + sim.grains.vz[i] * sim.grains.vz[i]);
      ++n;
    }
    return n ? ke / static_cast<double>(n) : 0.0;
  };
  double ke_per_grain = INFINITY;
  while (sim.step < max_steps) {
    settling([&] { sim.advance(); });
    if (sim.step % check_every != 0) continue;
    ke_per_grain = slab_kinetic_energy_per_grain();
    if (progress && sim.step % (2 * check_every) == 0) {
      std::ostringstream line;
      line << "base: settling " << count << " grains, t = " << sim.time() << " tau, KE/grain = " << ke_per_grain;
      progress(line.str());
    }
    if (sim.step < quench_after) continue;
    if (ke_per_grain < recipe.rest_energy) break;
    for (std::size_t i = 0; i < sim.grains.size(); ++i)
      sim.grains.vx[i] = sim.grains.vy[i] = sim.grains.vz[i] = sim.grains.wx[i] = sim.grains.wy[i] = sim.grains.wz[i] = 0.0;
  }

  // Cut the slab from the middle of the packing, clear of the floor and the surface.
  GrainStore base;
  std::int64_t next = first_id;
  std::vector<std::size_t> keep;
  for (std::size_t i = 0; i < sim.grains.size(); ++i)
    if (!sim.grains.frozen[i] && sim.grains.z[i] <= z_top_cut && sim.grains.z[i] > z_top_cut - recipe.thickness)
      keep.push_back(i);
  std::sort(keep.begin(), keep.end(), [&](std::size_t a, std::size_t b) { return sim.grains.id[a] < sim.grains.id[b]; });
  for (std::size_t i : keep) {
    double px = sim.grains.x[i], py = sim.grains.y[i];
    Box::wrap(px, box.lx);
    Box::wrap(py, box.ly);
    base.add(next++, px, py, sim.grains.z[i] - z_top_cut, kRadius, kMass, true, 2);
  }
  if (progress) {
    std::ostringstream line;
    line << "base: " << base.size() << " frozen grains cut from a packing settled for " << sim.time()
         << " tau (KE/grain " << ke_per_grain << ")";
    progress(line.str());
  }
  return base;
}

double place_pile(GrainStore& grains, const Box& box, const PileRecipe& pile, std::int64_t first_id) {
  std::mt19937_64 rng(pile.seed);
  double z_floor = 0.0;
  for (double z : grains.z) z_floor = std::max(z_floor, z);
  return fill_lattice(grains, box, pile.count, pile.spacing, z_floor + 1.0 + pile.spacing - 1.0, rng, first_id,
                      false, 0.05);
}

double pile_top_height(const Box& box, const PileRecipe& pile) {
  const Lattice l = lattice_for(box, pile.spacing);
  const double layers = std::ceil(static_cast<double>(pile.count) / (static_cast<double>(l.nx) * l.ny));
  return pile.spacing + (layers - 1.0) * pile.spacing;
}

}  // namespace plugflow

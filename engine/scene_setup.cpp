#include "engine/scene_setup.hpp"

#include <limits>

namespace plugflow {

SimulationSettings settings_for(const Scene& scene) {
  SimulationSettings s;
  s.dt = scene.dt;
  s.gravity_g = scene.g;
  s.angle_deg = scene.angle_deg;
  s.skin = scene.skin;
  s.base_skin = scene.skin;
  s.adapt_skin = scene.skin_auto;
  s.sort_every_builds = scene.sort_every;
  s.list_follows_flow = scene.follow_flow;
  s.log_contacts = scene.contacts_log;
  s.cohesive_contacts = scene.contacts_definition == "cohesive";
  return s;
}

Simulation build_chute(const Scene& scene, const Progress& progress) {
  Simulation sim;
  sim.box = Box{scene.lx, scene.ly};
  sim.params = scene.contact;
  sim.settings = settings_for(scene);
  // Until the pile has settled, gravity stays along -z.
  sim.settings.tilt_step = std::numeric_limits<std::int64_t>::max();
  BaseRecipe base;
  base.thickness = scene.base_thickness;
  base.seed = scene.base_seed;
  base.dt = scene.dt;
  sim.grains = build_rough_base(sim.box, scene.contact, base, 1, progress);
  PileRecipe pile;
  pile.count = scene.pile_count;
  pile.seed = scene.pile_seed;
  place_pile(sim.grains, sim.box, pile, static_cast<std::int64_t>(sim.grains.size()) + 1);
  return sim;
}

Simulation simulation_from_grains(const Scene& scene, GrainStore grains, const Box& box) {
  Simulation sim;
  sim.box = box;
  sim.params = scene.contact;
  sim.settings = settings_for(scene);
  sim.settings.tilt_step = 0;
  sim.grains = std::move(grains);
  return sim;
}

bool settle_finished(const Simulation& sim, const Scene& scene, double kinetic_energy) {
  if (sim.step >= sim.settings.tilt_step) return true;
  const double per_grain = kinetic_energy / static_cast<double>(std::max<std::size_t>(1, sim.grains.mobile_count()));
  return sim.time() >= scene.pile_settle_time || (sim.time() > 1.0 && per_grain < scene.pile_settle_energy);
}

}  // namespace plugflow

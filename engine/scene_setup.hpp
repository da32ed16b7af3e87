#pragma once
// Turns a resolved Scene into a ready Simulation: builds the rough base and
// the pile, or takes grains imported from a file (io reads them).
#include "engine/scene.hpp"
#include "engine/scene_builder.hpp"
#include "engine/simulation.hpp"

namespace plugflow {

SimulationSettings settings_for(const Scene& scene);

// Base + pile of the scene. The pile settles with gravity along -z until
// it is at rest (or for pile.settle_time), then gravity tilts: the run
// loop calls settle_finished() to decide when.
Simulation build_chute(const Scene& scene, const Progress& progress = {});

// Imported grains (box from the file); gravity is tilted from the start.
Simulation simulation_from_grains(const Scene& scene, GrainStore grains, const Box& box);

// True once a pile that is settling has come to rest or used its time.
bool settle_finished(const Simulation& sim, const Scene& scene, double kinetic_energy);

}  // namespace plugflow

#pragma once
// Velocity Verlet for translation and rotation (SPEC 3), moment of inertia
// 0.4 m R^2. Frozen grains are never integrated.
#include "engine/grain_store.hpp"

namespace plugflow {

// Half kick of v and w with the current forces, then drift of x.
void kick_and_drift(GrainStore& grains, double dt);
// Half kick of v and w with the new forces.
void kick(GrainStore& grains, double dt);

struct KineticEnergy {
  double translational = 0, rotational = 0;
  double total() const { return translational + rotational; }
};
KineticEnergy kinetic_energy(const GrainStore& grains);

}  // namespace plugflow

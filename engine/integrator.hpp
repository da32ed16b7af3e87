#pragma once
// Velocity Verlet for translation and rotation (SPEC 3), moment of inertia
// 0.4 m R^2. Frozen grains are never integrated.
#include "engine/flow_reference.hpp"
#include "engine/grain_store.hpp"
#include "engine/simd8.hpp"

namespace plugflow {

inline constexpr double kInertiaFactor = 0.4;  // solid sphere: I = 0.4 m R^2
// On doubles or on simd8::V (the force kernel's lanes).
template <class T>
T moment_of_inertia(T mass, T radius) { return kInertiaFactor * mass * radius * radius; }
// A half kick's change of v per unit force and of w per unit torque. Both
// the opening kick (kick_and_drift) and the closing one (the force loop) use
// these, so that the two halves are the same arithmetic.
template <class T>
T half_kick_per_force(double dt, T mass) { return 0.5 * dt / mass; }
template <class T>
T half_kick_per_torque(double dt, T mass, T radius) {
  return 0.5 * dt / kInertiaFactor / (radius * radius * mass);
}

// How far the grains are from where the list was built, after a drift
// (both bounds of FlowReference; Simulation rebuilds when both fail).
struct DriftExtent {
  bool beyond_skin = false;   // some grain is more than skin / 2 from its build position
  double max_shift_off = 0.0;  // the largest |x - x_built - t V(z_built)| (t: the time since the build)
};

// Half kick of v and w with the current forces, then drift of x; counts
// the step in flow.drifts and measures the DriftExtent in the same pass.
// The closing half kick is taken by the force loop (ForceRequest::kick).
// Written with explicit FMAs: the force kernel takes the same kick and drift
// for the next step in its own pass (ForceRequest::drift_next) and the two
// must agree bit for bit.
DriftExtent kick_and_drift(GrainStore& grains, FlowReference& flow, double dt, double skin);
// The rebuild criterion |x - x_built|^2 > (skin / 2)^2, on doubles or simd8::V.
template <class T>
auto beyond_skin(T dx, T dy, T dz, double skin) {
  return simd8::fma(dx, dx, simd8::fma(dy, dy, dz * dz)) > 0.25 * skin * skin;
}

struct KineticEnergy {
  double translational = 0, rotational = 0;
  double total() const { return translational + rotational; }
};
KineticEnergy kinetic_energy(const GrainStore& grains);

}  // namespace plugflow

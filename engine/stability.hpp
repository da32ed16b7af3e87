#pragma once
// Closed forms of the contact law that `plugflow check` prints and tests use,
// and the head-on collision of the real integrator they are checked against.

namespace plugflow {

struct ContactParams;

struct CollisionEstimates {
  double contact_time;     // head-on pair of grains of mass m: pi / sqrt(2 kn/m - gamma_n^2/4)
  double restitution;      // exp(-gamma_n t_c / 2)
  double stability_limit;  // largest stable dt, see stability.cpp
  double steps_per_collision;  // t_c / dt
};

// mass: grain mass; dt: the scene's step.
CollisionEstimates collision_estimates(const ContactParams& params, double mass, double dt);

// Two grains of diameter 1 and mass 1, `gap` apart, approach along x at
// relative speed 1 without gravity and collide once under `params` with
// step dt. e_n is the relative speed after; t_c runs between the overlap's
// zero crossings, each linearly interpolated between steps.
struct MeasuredCollision {
  double restitution, contact_time;
};
MeasuredCollision measure_head_on(const ContactParams& params, double dt, double gap = 0.01);

}  // namespace plugflow

#pragma once
// Closed forms of the contact law that `plugflow check` prints and tests use.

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

}  // namespace plugflow

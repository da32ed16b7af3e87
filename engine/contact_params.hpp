#pragma once
// Parameters of the contact law (SPEC 3), reduced units m = d = g = 1.

namespace plugflow {

struct ContactParams {
  double kn = 2e5;              // normal spring, m g / d
  double kt = 2e5 * 2.0 / 7.0;  // tangential spring, m g / d
  double gamma_n = 50.0;        // normal damping rate, 1/tau
  double gamma_t = 0.0;         // tangential damping rate, 1/tau
  double mu = 0.5;              // Coulomb friction coefficient
  double cohesion_A = 0.0;      // well depth, m g d
  double cohesion_ell = 0.01;   // well width, d
  double cohesion_cutoff = 1.0; // cohesion acts while overlap > -ell * cutoff

  bool has_cohesion() const { return cohesion_A > 0.0; }
  bool has_tangential_damping() const { return gamma_t > 0.0; }
  // Extra reach beyond touching that the neighbour list must cover.
  double cohesion_reach() const { return has_cohesion() ? cohesion_ell * cohesion_cutoff : 0.0; }
};

}  // namespace plugflow

#pragma once
// Gaussian cohesive well U = -A exp(-delta^2 / ell^2) (paper eq. 5, SPEC 3),
// acting while delta > -ell * cutoff; F = -dU/dr along n. Undamped.
// NoCohesion is the empty default: kernels built with it contain no cohesion code.
#include <cmath>

namespace plugflow::laws {

struct GaussianCohesion {
  static constexpr bool enabled = true;
  double depth;           // A, m g d
  double inv_width_sq;    // 1 / ell^2
  double overlap_cutoff;  // -ell * cutoff (negative)

  bool in_range(double overlap) const { return overlap > overlap_cutoff; }
  double force(double overlap) const {
    return 2.0 * depth * overlap * inv_width_sq * std::exp(-overlap * overlap * inv_width_sq);
  }
  double energy(double overlap) const { return -depth * std::exp(-overlap * overlap * inv_width_sq); }
};

struct NoCohesion {
  static constexpr bool enabled = false;
  bool in_range(double) const { return false; }
  double force(double) const { return 0.0; }
  double energy(double) const { return 0.0; }
};

}  // namespace plugflow::laws

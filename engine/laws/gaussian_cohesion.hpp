#pragma once
// Gaussian cohesive well U = -A exp(-delta^2 / ell^2) (paper eq. 5, SPEC 3),
// acting while delta > -ell * cutoff; F = -dU/dr along n. Undamped.
// NoCohesion is the empty default: kernels built with it contain no cohesion code.
#include <cmath>

#include "engine/simd8.hpp"

namespace plugflow::laws {

struct GaussianCohesion {
  static constexpr bool enabled = true;
  double depth;           // A, m g d
  double inv_width_sq;    // 1 / ell^2
  double overlap_cutoff;  // -ell * cutoff (negative)

  // On doubles or on simd8::V (eight pairs; simd8::exp there, within 1 ulp
  // of std::exp).
  template <class T>
  auto in_range(T overlap) const { return overlap > overlap_cutoff; }
  template <class T>
  T force(T overlap) const {
    return 2.0 * depth * overlap * inv_width_sq * simd8::exp(-overlap * overlap * inv_width_sq);
  }
  template <class T>
  T energy(T overlap) const { return -depth * simd8::exp(-overlap * overlap * inv_width_sq); }
};

struct NoCohesion {
  static constexpr bool enabled = false;
  bool in_range(double) const { return false; }
  double force(double) const { return 0.0; }
  double energy(double) const { return 0.0; }
};

}  // namespace plugflow::laws

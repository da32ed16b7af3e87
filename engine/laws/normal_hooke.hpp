#pragma once
// Hookean normal spring with linear velocity damping (SPEC 3).
// Scalars are components along n = r_ab / |r_ab|; positive pushes a away from b.

namespace plugflow::laws {

struct NormalHooke {
  double kn;
  double gamma_n;

  // On doubles or on simd8::V (eight pairs).
  template <class T>
  T spring(T overlap) const { return kn * overlap; }
  // normal_speed = v_ab . n (negative while approaching)
  template <class T>
  T damping(T effective_mass, T normal_speed) const {
    return -effective_mass * gamma_n * normal_speed;
  }
  template <class T>
  T energy(T overlap) const { return 0.5 * kn * overlap * overlap; }
};

}  // namespace plugflow::laws

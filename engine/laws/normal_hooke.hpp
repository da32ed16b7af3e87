#pragma once
// Hookean normal spring with linear velocity damping (SPEC 3).
// Scalars are components along n = r_ab / |r_ab|; positive pushes a away from b.

namespace plugflow::laws {

struct NormalHooke {
  double kn;
  double gamma_n;

  double spring(double overlap) const { return kn * overlap; }
  // normal_speed = v_ab . n (negative while approaching)
  double damping(double effective_mass, double normal_speed) const {
    return -effective_mass * gamma_n * normal_speed;
  }
  double energy(double overlap) const { return 0.5 * kn * overlap * overlap; }
};

}  // namespace plugflow::laws

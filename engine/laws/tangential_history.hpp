#pragma once
// Tangential spring with history and Coulomb truncation (SPEC 3), with an
// optional linear damping that is compiled out when gamma_t = 0.
#include <cmath>

#include "engine/simd8.hpp"

namespace plugflow::laws {

template <bool kDamped>
struct TangentialHistory {
  double kt;
  double gamma_t;
  double mu;

  // SPEC 3, with selects instead of branches, on plain doubles or on
  // simd8::V (eight pairs at once, masks for bools): n the unit normal, vt
  // the relative tangential velocity at the contact point, normal_force the
  // whole normal force; u (in/out) the spring displacement; writes the
  // tangential force on the first grain into ft. The caller discards the
  // result of pairs that do not touch.
  //   u += vt dt; u -= (u . n) n; ft = -(kt u + m_eff gamma_t vt);
  //   if |ft| > mu |F_N|: u = s (u + m_eff gamma_t vt / kt) - m_eff gamma_t vt / kt
  //   and ft *= s with s = mu |F_N| / |ft| (ft = 0 if u was 0).
  // The comparison is |ft|^2 > (mu F_N)^2 and 1 / |ft| comes from
  // simd8::sqrt_and_inverse, so the divider is not on the kernel's critical
  // path.
  // kAdvance: false for the evaluation before the first step (the history
  // does not advance); a template argument, as a runtime flag would be a
  // select the vectoriser refuses.
  template <bool kAdvance, class T>
  void apply_branch_free(T nx, T ny, T nz, T vt0, T vt1, T vt2, T effective_mass, T normal_force, double dt,
                         T& u0, T& u1, T& u2, T& ft0, T& ft1, T& ft2) const {
    using simd8::select;
    T u_magnitude_sq = u0 * u0 + u1 * u1 + u2 * u2;
    if constexpr (kAdvance) {
      u0 += vt0 * dt;
      u1 += vt1 * dt;
      u2 += vt2 * dt;
      u_magnitude_sq = u0 * u0 + u1 * u1 + u2 * u2;
      const T un = u0 * nx + u1 * ny + u2 * nz;
      u0 -= un * nx;
      u1 -= un * ny;
      u2 -= un * nz;
    }
    // Without damping the terms in gamma_t are left out, not multiplied by
    // zero (the compiler must keep x * 0 and x + 0 for infinities and the
    // sign of zero).
    T damp{}, d0{}, d1{}, d2{};
    if constexpr (kDamped) {
      damp = effective_mass * gamma_t;
      ft0 = -(kt * u0 + damp * vt0);
      ft1 = -(kt * u1 + damp * vt1);
      ft2 = -(kt * u2 + damp * vt2);
    } else {
      ft0 = -(kt * u0);
      ft1 = -(kt * u1);
      ft2 = -(kt * u2);
    }
    const T ft_sq = ft0 * ft0 + ft1 * ft1 + ft2 * ft2;
    const T bound = mu * simd8::abs(normal_force);
    const auto slide = ft_sq > bound * bound;
    const auto stuck_at_zero = u_magnitude_sq == 0.0;
    const T scale = bound * simd8::rsqrt(ft_sq);
    const T zero = T{} * 0.0;
    T us0 = scale * u0, us1 = scale * u1, us2 = scale * u2;
    if constexpr (kDamped) {
      d0 = damp * vt0 / kt;
      d1 = damp * vt1 / kt;
      d2 = damp * vt2 / kt;
      us0 = scale * (u0 + d0) - d0;
      us1 = scale * (u1 + d1) - d1;
      us2 = scale * (u2 + d2) - d2;
    }
    const auto rescale_u = slide && !stuck_at_zero;
    u0 = select(rescale_u, us0, u0);
    u1 = select(rescale_u, us1, u1);
    u2 = select(rescale_u, us2, u2);
    ft0 = select(slide, select(stuck_at_zero, zero, ft0 * scale), ft0);
    ft1 = select(slide, select(stuck_at_zero, zero, ft1 * scale), ft1);
    ft2 = select(slide, select(stuck_at_zero, zero, ft2 * scale), ft2);
  }

  template <class T>
  T energy(T u0, T u1, T u2) const { return 0.5 * kt * (u0 * u0 + u1 * u1 + u2 * u2); }
};

}  // namespace plugflow::laws

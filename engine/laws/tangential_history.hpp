#pragma once
// Tangential spring with history and Coulomb truncation (SPEC 3), with an
// optional linear damping that is compiled out when gamma_t = 0.
#include <cmath>

#include "engine/simd8.hpp"

namespace plugflow::laws {

// The state between TangentialHistory's two stages.
template <class T>
struct TangentialTrial {
  T u0, u1, u2;     // after the step and the rotation
  T ft0, ft1, ft2;  // the trial force
  T u_sq;           // with damping: |u|^2 before the rotation (0: no force if it slides)
  T d0, d1, d2;     // with damping: m_eff gamma_t vt / kt
};

template <bool kDamped>
struct TangentialHistory {
  double kt;
  double gamma_t;
  double mu;

  // SPEC 3 in two stages, with selects instead of branches, on plain
  // doubles or on simd8::V (eight pairs at once, masks for bools):
  //   stick: u += vt dt; u -= (u . n) n; ft = -(kt u + m_eff gamma_t vt)
  //   (the trial force, as if the contact sticks);
  //   slide: if |ft| > mu |F_N|: u = s (u + m_eff gamma_t vt / kt) -
  //   m_eff gamma_t vt / kt and ft *= s with s = mu |F_N| / |ft| (ft = 0 if
  //   u was 0 before the rotation).
  // n is the unit normal, vt the relative tangential velocity at the
  // contact point; u (in/out) the spring displacement; ft the tangential
  // force on the first grain. The caller discards the results of pairs
  // that do not touch. The force kernel runs the stages in separate passes
  // over a group's contacts (force_loop.cpp), so the state between them is
  // explicit: TangentialTrial.

  // kAdvance: false for the evaluation before the first step (the history
  // does not advance); a template argument, as a runtime flag would be a
  // select the vectoriser refuses.
  template <bool kAdvance, class T>
  TangentialTrial<T> stick(T nx, T ny, T nz, T vt0, T vt1, T vt2, T effective_mass, double dt, T u0, T u1,
                           T u2) const {
    TangentialTrial<T> t;
    if constexpr (kAdvance) {
      u0 += vt0 * dt;
      u1 += vt1 * dt;
      u2 += vt2 * dt;
    }
    // Without damping, u = 0 before the rotation is u = 0 and ft = 0 after
    // it, which never slides: the test is needed only with damping.
    if constexpr (kDamped) t.u_sq = u0 * u0 + u1 * u1 + u2 * u2;
    if constexpr (kAdvance) {
      const T un = u0 * nx + u1 * ny + u2 * nz;
      u0 -= un * nx;
      u1 -= un * ny;
      u2 -= un * nz;
    }
    t.u0 = u0;
    t.u1 = u1;
    t.u2 = u2;
    // Without damping the terms in gamma_t are left out, not multiplied by
    // zero (the compiler must keep x * 0 and x + 0 for infinities and the
    // sign of zero).
    if constexpr (kDamped) {
      const T damp = effective_mass * gamma_t;
      t.ft0 = -(kt * u0 + damp * vt0);
      t.ft1 = -(kt * u1 + damp * vt1);
      t.ft2 = -(kt * u2 + damp * vt2);
      t.d0 = damp * vt0 / kt;
      t.d1 = damp * vt1 / kt;
      t.d2 = damp * vt2 / kt;
    } else {
      t.ft0 = spring_force(u0);
      t.ft1 = spring_force(u1);
      t.ft2 = spring_force(u2);
    }
    return t;
  }

  // The undamped trial force, one component: -kt u.
  template <class T>
  T spring_force(T u) const { return -(kt * u); }

  // The bound is mu |F_N| (F_N the whole normal force). The comparison is
  // |ft|^2 > bound^2 and 1 / |ft| comes from simd8::rsqrt, so the divider
  // is not on the kernel's critical path.
  template <class T>
  void slide(const TangentialTrial<T>& t, T bound, T& u0, T& u1, T& u2, T& ft0, T& ft1, T& ft2) const {
    using simd8::select;
    u0 = t.u0;
    u1 = t.u1;
    u2 = t.u2;
    ft0 = t.ft0;
    ft1 = t.ft1;
    ft2 = t.ft2;
    const T ft_sq = ft0 * ft0 + ft1 * ft1 + ft2 * ft2;
    const auto slides = ft_sq > bound * bound;
    const T scale = bound * simd8::rsqrt(ft_sq);
    if constexpr (kDamped) {
      const auto stuck_at_zero = t.u_sq == 0.0;
      const T zero = T{} * 0.0;
      const T us0 = scale * (u0 + t.d0) - t.d0, us1 = scale * (u1 + t.d1) - t.d1, us2 = scale * (u2 + t.d2) - t.d2;
      const auto rescale_u = slides && !stuck_at_zero;
      u0 = select(rescale_u, us0, u0);
      u1 = select(rescale_u, us1, u1);
      u2 = select(rescale_u, us2, u2);
      ft0 = select(slides, select(stuck_at_zero, zero, ft0 * scale), ft0);
      ft1 = select(slides, select(stuck_at_zero, zero, ft1 * scale), ft1);
      ft2 = select(slides, select(stuck_at_zero, zero, ft2 * scale), ft2);
    } else {  // u = 0 before the rotation never slides (stick)
      u0 = select(slides, scale * u0, u0);
      u1 = select(slides, scale * u1, u1);
      u2 = select(slides, scale * u2, u2);
      ft0 = select(slides, ft0 * scale, ft0);
      ft1 = select(slides, ft1 * scale, ft1);
      ft2 = select(slides, ft2 * scale, ft2);
    }
  }

  template <class T>
  T energy(T u0, T u1, T u2) const { return 0.5 * kt * (u0 * u0 + u1 * u1 + u2 * u2); }
};

}  // namespace plugflow::laws

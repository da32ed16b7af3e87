#pragma once
// The mean flow at the last neighbour-list build, so that the list lives as
// long as the grains move with their neighbours (a chute's velocity
// profile), not only as long as every grain stays within skin / 2 of where
// it was built.
//
// Why it is exact. A pair that is not in the list was at least R + s apart
// at the build (R: the largest reach of a pair, two radii and the cohesive
// reach; s: the skin), and its separation has since shrunk by at most
// |D_i - D_j|, D a grain's displacement since the build. Take any function
// F of the build height z0 with |F(a) - F(b)| <= L |a - b|, and E the
// largest |D_i - F(z0_i)|. Then |D_i - D_j| <= 2 E + L |z0_i - z0_j| <= 2 E +
// L r0 (r0 the pair's separation at the build), and the pair is still R
// apart while 2 E + L (R + s) <= s. F = 0 is the usual criterion, every
// grain within s / 2 of its build position; here F(z) = t V(z), t the time
// since the build and V the mean velocity of the grains in each layer of
// the build, piecewise linear in z. In a steady chute flow E grows with the
// grains' velocity fluctuations, not with the surface speed, and the list
// lives 3 to 4 times as long (bench/README.md). While the flow
// accelerates (after a tilt, for hundreds of tau in a deep chute), F also
// has a term t^2 / 2 A(z), A the change of V since the previous build over
// its age, so that the list lives long there too; L is then t's slope of V
// plus t^2 / 2 A's. Simulation rebuilds when both bounds fail.
//
// The same holds per step for a listed pair (r0 < R + s) and the
// displacement d of one step from t to t + dt, against F(t + dt) - F(t) =
// dt V + (t + dt/2) dt A: it bounds how much the pair's gap shrank, which
// is what NeighbourList::travel adds up for the rows' clearances.
#include <cstdint>
#include <vector>

#include "engine/aligned_vector.hpp"
#include "engine/grain_store.hpp"
#include "engine/simd8.hpp"

namespace plugflow {

struct FlowReference {
  // V at the nodes z_min + (k + 1/2) layer, linear in between and constant
  // beyond the first and last.
  double z_min = 0.0, layer = 1.0;
  std::vector<double> vx, vy, vz;
  std::vector<double> ax, ay, az;  // A at the same nodes
  double slope = 0.0;       // the largest |V_{k+1} - V_k| / layer
  double speed = 0.0;       // the largest |V_k|
  double slope_a = 0.0, speed_a = 0.0;  // the same of A
  double pair_reach = 0.0;  // R + s: no listed pair was further apart at the build
  std::int64_t drifts = 0;  // steps taken since the build (t = drifts dt)
  // The list is put smallest gap first again (NeighbourList::reorder) every
  // reorder_every drifts once the plain bound has failed the first time
  // (then reorder_every is that list age; 0 before).
  std::int64_t reorder_every = 0, next_reorder = 0;
  // V at each grain's build height, in the list's store order. Floats: the
  // bounds allow for their rounding (2^-24 |V| each).
  AlignedVector<float> grain_vx, grain_vy, grain_vz;
  AlignedVector<float> grain_ax, grain_ay, grain_az;
  // The fused step holds them in its build reference (GrainRecords::built),
  // which gives them back when it is released.
  void release_grain_flow();

  // V = 0 (the usual criterion) for n grains; drifts = 0, no reorder due.
  void reset(std::size_t n, double reach_of_pairs);
  // The layers' mean velocities (frozen grains count at rest) from the
  // store's velocities at its build heights (z_built), in layers of
  // `thickness`; empty layers take the line between their neighbours. A:
  // the change from `previous` (the list before this build, `age` =
  // its drifts times dt; 0: A = 0).
  void fit(const GrainStore& grains, double thickness, const FlowReference& previous, double age);
  // What fit() needs of the list before a build: the velocity profile,
  // moved out, and the list's age (the per-grain arrays stay, for the
  // build's reset() to reuse).
  FlowReference take_profile();
  // grain_v and grain_a from the profiles and z_built (after fit, or after
  // a restart restored the profiles).
  void assign(const GrainStore& grains);
  void velocity_at(double z, double& ux, double& uy, double& uz) const { at(vx, vy, vz, z, ux, uy, uz); }
  void acceleration_at(double z, double& ux, double& uy, double& uz) const { at(ax, ay, az, z, ux, uy, uz); }
  // A bound on |D_i - D_j| for the pairs the criterion covers if every
  // grain is within `max_off` of cv V(z0) + ca A(z0): since the build, cv =
  // t and ca = t^2 / 2; over one step from t to t + dt, cv = dt and ca =
  // ((t + dt)^2 - t^2) / 2. With margins for the round-off of computing it.
  double spread(double max_off, double cv, double ca) const { return spread(max_off, max_off, cv, ca); }
  // The same for the pairs of a grain within off_i and one within off_j.
  double spread(double off_i, double off_j, double cv, double ca) const {
    return ((off_i + off_j) + (cv * slope + ca * slope_a) * pair_reach + 0x1p-22 * (cv * speed + ca * speed_a)) *
               (1.0 + 1e-9) +
           1e-10;
  }
  // cv and ca for the time since the build after `drifts` steps of dt.
  static double since_build_v(std::int64_t drifts, double dt) { return static_cast<double>(drifts) * dt; }
  static double since_build_a(std::int64_t drifts, double dt) {
    const double t = static_cast<double>(drifts) * dt;
    return 0.5 * t * t;
  }

  // |d - (cv u + ca a)|^2: a grain's displacement d against cv V + ca A at
  // its build height (u, a: grain_v, grain_a), on doubles or simd8::V. In
  // explicit FMAs, so that the kernel's fused drift and kick_and_drift()
  // measure it bit for bit alike.
  template <class T>
  static T off_sq(T dx, T dy, T dz, T ux, T uy, T uz, T ax, T ay, T az, double cv, double ca) {
    using simd8::fma;
    const T v = T{} + cv, a = T{} + ca;
    const T ox = dx - fma(a, ax, v * ux), oy = dy - fma(a, ay, v * uy), oz = dz - fma(a, az, v * uz);
    return fma(ox, ox, fma(oy, oy, oz * oz));
  }

 private:
  void at(const std::vector<double>& px, const std::vector<double>& py, const std::vector<double>& pz, double z,
          double& ux, double& uy, double& uz) const;
};

}  // namespace plugflow

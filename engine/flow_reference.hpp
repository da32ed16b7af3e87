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
// lives 3 to 4 times as long (bench/README.md). Simulation rebuilds when
// both bounds fail.
//
// The same holds per step for a listed pair (r0 < R + s) and the
// displacement d of one step: |d_i - d_j| <= 2 max |d - dt V| + dt L (R + s)
// bounds how much its gap shrank, which is what NeighbourList::travel adds
// up for the rows' clearances.
#include <cstdint>
#include <vector>

#include "engine/grain_store.hpp"

namespace plugflow {

struct FlowReference {
  // V at the nodes z_min + (k + 1/2) layer, linear in between and constant
  // beyond the first and last.
  double z_min = 0.0, layer = 1.0;
  std::vector<double> vx, vy, vz;
  double slope = 0.0;       // L / t: the largest |V_{k+1} - V_k| / layer
  double speed = 0.0;       // the largest |V_k|
  double pair_reach = 0.0;  // R + s: no listed pair was further apart at the build
  std::int64_t drifts = 0;  // steps taken since the build (t = drifts dt)
  // The list is put nearest first again (NeighbourList::reorder) every
  // reorder_every drifts once the plain bound has failed the first time
  // (then reorder_every is that list age; 0 before).
  std::int64_t reorder_every = 0, next_reorder = 0;
  // V at each grain's build height, in the list's store order. Floats: the
  // bounds allow for their rounding (2^-24 |V| each).
  std::vector<float> grain_vx, grain_vy, grain_vz;

  // V = 0 (the usual criterion) for n grains; drifts = 0, no reorder due.
  void reset(std::size_t n, double reach_of_pairs);
  // The layers' mean velocities (frozen grains count at rest) from the
  // store's velocities at its build heights (z_built), in layers of
  // `thickness`; empty layers take the line between their neighbours.
  void fit(const GrainStore& grains, double thickness);
  // grain_v from the profile and z_built (after fit, or after a restart
  // restored the profile).
  void assign(const GrainStore& grains);
  void velocity_at(double z, double& ux, double& uy, double& uz) const;
  // A bound on |D_i - D_j| for the pairs the criterion covers, after
  // `time` since the build if every grain is within `max_off` of t V(z0)
  // (or, per step: of dt V(z0) with time = dt), with margins for the
  // round-off of computing it.
  double spread(double max_off, double time) const {
    return (2.0 * max_off + time * (slope * pair_reach + 0x1p-22 * speed)) * (1.0 + 1e-9) + 1e-10;
  }
};

}  // namespace plugflow

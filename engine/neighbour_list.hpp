#pragma once
// Cell list plus Verlet list with a skin, in two views:
//  - pairs, each once: the pairs "owned" by grain i (those whose partner has
//    a larger store index, or is frozen) are pair_offset[i] .. pair_offset[i+1],
//    in partner-id order. Each pair carries the tangential history of its
//    contact and is evaluated once per step (force_loop's pair pass), in the
//    orientation a -> b with a the smaller id, whoever owns it.
//  - slots, the full list for the gather: every mobile grain lists all its
//    neighbours, mobile and frozen (frozen grains list nothing), sorted by
//    neighbour id, each slot naming its pair; a grain sums its pair forces
//    in this order, which depends neither on storage order nor on the
//    thread count.
#include <cstdint>
#include <vector>

#include "engine/box.hpp"
#include "engine/contact_history.hpp"
#include "engine/grain_store.hpp"

namespace plugflow {

// Uniform cells in x and y (periodic) and z (clamped to the occupied range).
struct CellGrid {
  int nx = 1, ny = 1, nz = 1;
  double size_x = 1, size_y = 1, size_z = 1, z_min = 0;
  std::vector<std::uint32_t> cell_start;    // CSR over cells, size nx*ny*nz + 1
  std::vector<std::uint32_t> grain_of_slot;  // grains, grouped by cell

  void build(const GrainStore& grains, const Box& box, double min_cell_size);
  int cell_of(double x, double y, double z) const;
  // Distinct cells adjacent to (and including) cell (cx, cy, cz).
  int neighbour_cells(int cx, int cy, int cz, int out[27]) const;
};

// What the pair pass leaves for the gather, per pair, oriented a -> b
// (a = the smaller id). Scratch: resized with the list, valid for one step.
struct PairForces {
  std::vector<std::uint8_t> state;  // 0 out of reach, 1 cohesion only, 2 touching
  std::vector<double> f_damp;                        // along n (the spring's is kn overlap where touching)
  std::vector<double> f_cohesion;                    // along n; sized by the force loop, only with cohesion
  std::vector<double> nx, ny, nz;                    // unit normal, a from b
  std::vector<double> fx, fy, fz;                    // the whole pair force on a: (fs + fd + fc) n + ft
  std::vector<double> tx, ty, tz;                    // n x ft (each grain's torque is -R n x ft)
  std::vector<double> overlap;                       // radsum - |r_ab| (in reach)
  void resize(std::size_t pairs);
};

// The force loop sweeps the grains in blocks of kSweepBlock store indices
// (pairs, then the gather of each grain, then the works of each pair). What
// each block waits for, from the last build, with cell-sorted grains all
// within a block or two:
struct SweepBlock {
  std::uint32_t first_owner = 0;  // lowest block owning a pair of one of its mobile grains: its gather waits for it
  std::uint32_t partners_lo = 0, partners_hi = 0;  // blocks of the grains of its pairs: its works wait for their gathers
  std::uint32_t gather_lo = 0;    // lowest first_owner over partners_lo .. partners_hi
  double work = 0;                // relative cost (grains + slots + 2 pairs), to split blocks among threads
};
inline constexpr std::size_t kSweepBlock = 512;

class NeighbourList {
 public:
  // Full view: the slots of grain i are offset[i] .. offset[i+1].
  std::vector<std::size_t> offset;
  std::vector<std::uint32_t> neighbour;  // the neighbour's store index
  std::vector<std::uint32_t> slot_pair;  // the pair of the slot, kSlotIsB set where the grain is b
  static constexpr std::uint32_t kSlotIsB = 1u << 31;
  // Pair view: grain i owns pairs pair_offset[i] .. pair_offset[i+1].
  std::vector<std::size_t> pair_offset;
  std::vector<std::uint32_t> pair_a, pair_b;  // the two grains, a the smaller id
  std::vector<double> pair_meff;              // effective mass (the mobile grain's if one is frozen)
  // Contact history per pair, oriented from the smaller id to the larger.
  std::vector<double> ux, uy, uz;
  std::vector<std::int64_t> begin_step;  // -1: not in contact
  std::vector<double> begin_height;
  PairForces forces;  // force_loop scratch
  std::vector<SweepBlock> sweep;  // per block of kSweepBlock grains

  // reach: largest separation beyond touching at which a pair interacts.
  void build(const GrainStore& grains, const Box& box, double reach, double skin,
             const ContactTable& history);
  // The contacts currently held in slots, once per pair.
  ContactTable extract_history(const GrainStore& grains) const;

  std::int64_t builds() const { return builds_; }
  void set_builds(std::int64_t n) { builds_ = n; }
  std::size_t slot_count() const { return neighbour.size(); }
  std::size_t pair_count() const { return pair_a.size(); }
  // The partner of `owner` in pair p (one of its own pairs).
  std::uint32_t pair_partner(std::size_t owner, std::size_t p) const {
    return pair_a[p] == owner ? pair_b[p] : pair_a[p];
  }
  std::size_t pair_of_slot(std::size_t s) const { return slot_pair[s] & ~kSlotIsB; }
  // The radius every grain has, or 0 if they differ (at the last build).
  double uniform_radius() const { return uniform_radius_; }
  double min_radius() const { return min_radius_; }

 private:
  template <class Owns>
  void plan_sweep(const GrainStore& grains, Owns&& owns);
  std::int64_t builds_ = 0;
  double uniform_radius_ = 0.0;
  double min_radius_ = 0.0;
};

// Order that groups frozen grains first, then mobile grains by cell, ties by id.
std::vector<std::size_t> cell_sort_order(const GrainStore& grains, const Box& box, double cell_size);

}  // namespace plugflow

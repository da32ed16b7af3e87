#pragma once
// The grains' positions, velocities and spins as the force kernel reads
// them: records of 3 doubles per grain (x y z, vx vy vz, wx wy wz), so
// that 8 partners come in by 8 loads and a transpose (simd8::gather3)
// rather than 9 gathers, and a group's own 8 grains by 3 loads
// (simd8::load3).
//
// Between the fused steps (ForceRequest::drift_next) the state lives here
// only: the fused kernel writes the next step's records and not the
// store's x, v and w, whose bytes the step then neither reads nor writes
// (bench/README.md, session 14). On a large store (records_in_place_from,
// force_loop.hpp) it writes them over the current ones in place, each
// block once no group reads it any more (NextRecords); below, into a
// second copy (next_*, swapped in at the end: 72 B per grain more, and 4
// to 7% faster on 2 threads where both copies stay in the caches;
// bench/README.md, session 17). `store_behind`
// says so; write_back() brings the store up to date. Any evaluation that
// is not fused reads and writes the store alone (it writes the records
// back first and releases them). Owned by the Simulation beside its
// store, so that a copy of a simulation between two fused steps carries
// its state, and two simulations stepped in turn keep theirs.
//
// The state is held twice at no time, so that the peak is that of one
// copy (bench/README.md, sessions 15 and 16):
//   - the fused step holds the records (and the second copy below
//     records_in_place_from) and the build reference. The store's x, v,
//     w, f and t are released (the force kernel,
//     GrainStore::release_forces), and so are what
//     the build reference copies, the store's build positions and the
//     flow's per-grain values (GrainStore::release_build_positions,
//     FlowReference::release_grain_flow). The first fused step of a run
//     of them packs the records array by array, each store array released
//     once it is in: one array is held twice at a time;
//   - an evaluation that is not fused holds the store alone: write_back()
//     frees the next records, gives the build reference's values back to
//     the store and the flow (release_next), then unpacks the records
//     array by array, each freed once it is out; the forces come back
//     (zeros) for the kernel to write.
// So the build positions and the per-grain flow are released only while
// the store is behind its records. A fused step that measures (a thermo
// row, below records_in_place_from) also writes the store's x, v and w,
// the state it measured, and they stay sized until the next plain
// evaluation (72 B per grain more, no allocation per row).
#include <cstddef>

#include "engine/aligned_vector.hpp"
#include "engine/flow_reference.hpp"
#include "engine/grain_store.hpp"

namespace plugflow {

// What the fused step's list bounds compare each grain's drift with, for
// the 8 grains of a group in one block of 384 B: their positions at the
// list build (GrainStore::x_built) and the list's mean flow at them
// (FlowReference::grain_vx ... grain_az). One stream instead of nine
// arrays: on the 125000-grain slab the nine cost 13 to 15% of the step,
// far more than their 48 B per grain (bench/README.md, session 14).
struct alignas(64) BuildReference {
  double x[8], y[8], z[8];
  float vx[8], vy[8], vz[8], ax[8], ay[8], az[8];
};

struct GrainRecords {
  // next_*: the second copy, empty where the fused step writes in place
  // (records_in_place_from).
  AlignedVector<double> pos3, vel3, rot3, next_pos3, next_vel3, next_rot3;
  AlignedVector<BuildReference> built;  // per group; packed with the records when they are not current
  std::size_t n = 0;          // grains the records were written for
  bool valid = false;         // they hold the store's state (or the state the store is behind)
  bool store_behind = false;  // the store's x, v, w are older than the records

  // The records hold the state of a store of n grains.
  bool current_for(std::size_t grains) const { return valid && n == grains; }
  // Copies the records into the store's x, v, w (only when it is behind)
  // and frees them; the records are then no longer current (the next
  // fused step packs them from the store). The store's forces stay
  // released: a list build needs none.
  void write_back(GrainStore& g, FlowReference& flow);
  // The same before a list build, which sets the build positions and the
  // flow's per-grain values anew: the build reference is freed without
  // giving them back, and they stay released until the build (48 B per
  // grain fewer at its peak).
  void write_back_for_build(GrainStore& g);
  // Group G's build reference from the store's build positions and the
  // flow's per-grain values (built sized to the groups first); lanes past
  // the last grain get 0. release_next() undoes it.
  void pack_build_reference(std::size_t G, const GrainStore& g, const FlowReference& flow);
  // Frees the buffers (they are packed again from the store on the next
  // evaluation); the store must not be behind (so it has everything the
  // build reference holds).
  void release();
  std::size_t bytes() const;

 private:
  // write_back (flow given) and write_back_for_build (flow null).
  void write_back(GrainStore& g, FlowReference* flow);
  // Frees the next records and the build reference (an evaluation that
  // is not fused needs neither), which first gives the store its build
  // positions and the flow its per-grain values back where the fused step
  // released them (unless flow is null: a build sets them anew); the
  // records are then no longer current, so valid records always have both.
  void release_next(GrainStore& g, FlowReference* flow);
};

}  // namespace plugflow

#pragma once
// The force kernel: one pass over groups of 8 grains, a vector lane per
// grain, each grain summing its own pairs in its list's order (nearest
// first at the build) and writing only its own force, torque and kicked
// velocities (see force_loop.cpp). Each pair is computed from both sides
// with exactly opposite arithmetic, so the two grains get exactly opposite
// forces, and the result is bitwise independent of the thread count and
// storage order.
#include <cstdint>
#include <string>
#include <vector>

#include "engine/box.hpp"
#include "engine/contact_params.hpp"
#include "engine/energy_tally.hpp"
#include "engine/grain_records.hpp"
#include "engine/grain_store.hpp"
#include "engine/neighbour_list.hpp"

namespace plugflow {

// A contact that ended during an evaluation (SPEC 4 contact log).
struct ContactEnd {
  std::int64_t id_a, id_b;
  std::int64_t begin_step, end_step;
  double begin_height, end_height;
};

struct ForceRequest {
  double dt = 1e-4;
  double gravity[3] = {0, 0, -1};
  std::int64_t step = 0;        // step whose forces are being computed
  bool advance_history = true;  // false for the evaluation before the first step
  bool measure = false;         // potential energies and contact count
  bool kick = false;            // then the closing half kick of v and w with the new forces
  // With kick: then also the next step's opening half kick and drift, so
  // that `records` hold x_{k+1} and v_{k+1/2} (not v_k; the forces are not
  // stored) and the store's x, v, w are left behind them
  // (GrainRecords::store_behind), and the tally says whether a grain moved beyond skin / 2 of
  // its position at the last list build and how far the grains are from
  // the list's mean flow (Simulation::advance decides on a rebuild; the
  // drift counts in list.flow.drifts). Only with kick and advance_history
  // and without measure or virial (nothing reads that state): the fused
  // step has kernels of its own (compute_forces throws otherwise).
  bool drift_next = false;
  double skin = 0.0;
  std::vector<double>* virial = nullptr;  // if set: 9 per grain, sum_j r_ij (x) F_ij / 2
  std::vector<ContactEnd>* ended = nullptr;  // if set: contacts that ended
  // Contact begin/end (NeighbourList::begin_step, the log): false: while the
  // grains overlap; true: while the pair is inside the cohesive well (same
  // as overlap in a scene without cohesion).
  bool cohesive_contacts = false;
  // How far any grain may have moved (the longest distance) since the
  // previous evaluation on this list, other than by that evaluation's own
  // drift (drift_next), which the kernel counts itself: 0 right after such
  // an evaluation (Simulation::advance), when nothing else has changed the
  // positions or velocities either; negative: unknown, every slot row is
  // looked at (NeighbourList::clear_until) and the kernel's grain records
  // are packed from the store again. Rows that are skipped hold no contact
  // and none can begin in them, so the result is the same either way.
  double moved = -1.0;
  // The caller's records of this store (GrainRecords; needed with
  // drift_next, which leaves the state there). Null: the kernel packs its
  // own on every call.
  GrainRecords* records = nullptr;
  // With virial: only grains virial_first .. virial_first + virial_grains
  // - 1 (0: every grain), whose groups alone are evaluated; the virial
  // holds 9 values for each of them. For another look at a state already
  // evaluated, before the first step (no history step, no kick): the other
  // groups' forces stay as they were, and the tally counts only these
  // groups (Simulation::initial_virial, a frame's virial piece by piece).
  std::size_t virial_first = 0, virial_grains = 0;
};

// Computes fx..tz for every grain (zero for frozen ones) and the tally.
EnergyTally compute_forces(GrainStore& grains, NeighbourList& list, const Box& box,
                           const ContactParams& params, const ForceRequest& request);

// The fused step writes its next records over the current ones (in place,
// NextRecords) on a store of at least this many grains, and into a second
// copy below (GrainRecords::next_pos3 ...). In place holds 72 B per grain
// less and streams 72 B per grain-step less from memory: 1.12 to 1.15
// times faster on the 125000-grain slab, 2 threads. On stores whose two
// copies stay in the caches the second copy is 4 to 7% faster on 2
// threads: chute_20000 and chute_42000 (bench/README.md, session 17).
inline constexpr std::size_t kRecordsInPlaceFrom = 80000;
std::size_t records_in_place_from();
// Sets it (tests and benches; between calls, from one thread).
void set_records_in_place_from(std::size_t grains);

// Frees the calling thread's kernel buffers (its row buffers and the
// records of calls that bring none), which hold nothing between calls; the
// next call allocates them again. A list rebuild calls it so that its own
// temporaries take their place instead of adding to the peak.
void release_force_buffers();

// The bytes the calling thread's kernel buffers hold now (MemoryCensus).
std::size_t force_buffer_bytes();

// Where a step's time goes, block by block (bench/block_times.sh): with
// PLUGFLOW_BLOCK_TIMES in the environment, each evaluation of the calling
// thread adds every block's wall time (kBlockGroups groups of 8 grains, in
// store order) and notes the thread that ran it and whether it ran it as a
// steal (a block of another thread's share). Off, a branch per block.
bool block_times_on();
// The calling thread's block times as the table bench/block_times.sh
// reads: a line per block (us per evaluation, thread, steals in %) under
// a header line.
std::string block_times_table();

}  // namespace plugflow

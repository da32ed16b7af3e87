#include "engine/force_loop.hpp"
#include "engine/integrator.hpp"
#include "engine/next_records.hpp"
#include "engine/parallel.hpp"
#include "engine/simd8.hpp"
#include "engine/work_split.hpp"

#include <omp.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "engine/laws/gaussian_cohesion.hpp"
#include "engine/laws/normal_hooke.hpp"
#include "engine/laws/tangential_history.hpp"

namespace plugflow {

namespace {

using simd8::M;
using simd8::V;

// A slot row that goes to the kernel's full path, as the passes fill it in.
struct ContactRow {
  V dx, dy, dz, rsq;                         // pass 1: the geometry
  V nx, ny, nz, f_spring, f_damp, f_coh;     // pass 2: the normal and the normal force parts
  laws::TangentialTrial<V> trial;            // pass 2: the tangential step, as if it sticks (ft, u_sq, d: with gamma_t)
  M counted;                                 // pass 2, with kMeasure: the lanes that touch and speak
  std::size_t k;                             // the row (slot depth) in its group
  bool holds;                                // pass 2: some lane touches (the row keeps a history block)
  bool well_only;                            // pass 1: lanes in the cohesive well, none touching or holding
};

// The records of grains [first, last) (a block's share of the partner
// window's front, NeighbourList::window_front) prefetched into L1 a part
// before each of the block's groups: partners are gathered, so on a store
// larger than the caches their records' first reads in a step went to
// memory unforeseen. The 125000-grain slab's whole runs: 0.74 on 1 thread,
// 0.82 on 2 (bench/README.md, session 33).
class WindowPrefetch {
 public:
  WindowPrefetch() = default;
  WindowPrefetch(const GrainRecords& rec, std::size_t first, std::size_t last, std::size_t groups) {
    if (last <= first || groups == 0) return;
    const std::size_t begin = simd8::kRecord * first * sizeof(double), end = simd8::kRecord * last * sizeof(double);
    const std::size_t line = begin / kLine;
    pos_ = reinterpret_cast<const char*>(rec.pos3.data()) + line * kLine;
    vel_ = reinterpret_cast<const char*>(rec.vel3.data()) + line * kLine;
    rot_ = reinterpret_cast<const char*>(rec.rot3.data()) + line * kLine;
    lines_ = (end + kLine - 1) / kLine - line;
    per_group_ = (lines_ + groups - 1) / groups;
  }
  // Before each group: its part of the lines.
  void next() {
    for (std::size_t k = 0; k < per_group_ && done_ < lines_; ++k, ++done_) {
      const std::size_t at = done_ * kLine;
      __builtin_prefetch(pos_ + at, 0, 3);
      __builtin_prefetch(vel_ + at, 0, 3);
      __builtin_prefetch(rot_ + at, 0, 3);
    }
  }

 private:
  static constexpr std::size_t kLine = 64;
  const char *pos_ = nullptr, *vel_ = nullptr, *rot_ = nullptr;
  std::size_t lines_ = 0, per_group_ = 0, done_ = 0;
};

// The block times of a thread's evaluations (block_times_on()).
struct BlockTimes {
  std::size_t calls = 0;              // evaluations summed (since the block count last changed)
  std::vector<double> seconds;        // per block, summed
  std::vector<int> thread;            // per block: the thread of the last evaluation
  std::vector<std::uint32_t> stolen;  // per block: evaluations that ran it as a steal
};

// Per-call buffers kept between calls, so that a step allocates nothing.
struct ForceScratch {
  std::vector<std::vector<ContactRow>> rows;  // per team thread: a group's rows for the full path
  std::vector<EnergyTally> partial;            // per block
  std::vector<std::vector<ContactEnd>> ended;  // per block
  // The records of a call whose request brings none (ForceRequest::
  // records): packed from the store on every such call.
  GrainRecords records;
  WorkSplit split;                             // the threads' shares of the blocks
  ShareClaims claims;                          // and who takes which block of them
  std::vector<NextRecords> next;               // per team thread: the fused step's next records, until written in place
  // Per block: the call that last ran it (the fused step writes a block's
  // next records over its current ones once every block that reads them
  // is done).
  struct alignas(64) DoneMark {
    std::atomic<std::uint64_t> mark{0};  // a line each: the other thread polls them (NextRecords::write_read_held)
  };
  std::unique_ptr<DoneMark[]> done;
  std::size_t done_blocks = 0;
  std::uint64_t calls = 0;
  BlockTimes times;  // with block_times_on()
};

// One per calling thread (the OpenMP team works inside one call).
ForceScratch& force_scratch() {
  static thread_local ForceScratch scratch;
  return scratch;
}

struct Laws {
  laws::NormalHooke normal;
  laws::GaussianCohesion cohesion;
  double kt, gamma_t, mu, reach;
};

// Box::image_near with the box's constants as vectors, taken once per
// group rather than broadcast for every row (the same results; 8
// instructions fewer per row, no speed-up kernel_ab can tell from its A/A
// control).
struct PeriodicAxis {
  V length, half, neg_half;
  explicit PeriodicAxis(double l)
      : length(simd8::broadcast(l)), half(simd8::broadcast(0.5 * l)), neg_half(simd8::broadcast(-(0.5 * l))) {}
  V nearest(V d) const { return Box::image_near(d, length, half, neg_half); }
};

constexpr std::uint64_t kHeldInEveryByte = NeighbourList::kHeldInEveryByte;
constexpr std::size_t kBlockGroups = NeighbourList::kBlockGroups;  // groups per block: the unit of work of a thread and of the tallies (32: a share moves by 256 grains)

// The force kernel. Each group of 8 consecutive grains runs as one
// simd8::V per quantity, one lane per grain; lane l walks the slots of its
// grain, smallest gap first (NeighbourList), in three passes over the slot rows
// (row k: the k-th slot of each of the 8 grains):
//  1. every row: the geometry, from its own grain i to the partner j
//     (the 8 partners' position records, GrainRecords::pos3). Rows where no lane touches,
//     none is in the cohesive reach and none holds history stop here; the
//     others keep dx, dy, dz, r^2 in a per-thread L1 buffer (ContactRow).
//     Rows that held history are kept without those tests (a branch on
//     their flag bytes: kernel_ab 0.96 to 0.98 at A = 0, 0.99 at A = 0.8).
//  2. those rows: the normal, the normal and cohesive forces and the
//     tangential spring's step with its trial force (TangentialHistory::
//     stick), all in the orientation i -> j, into the row buffer. The two
//     slots of a pair compute the same arithmetic on negated inputs, so
//     they hold exactly opposite histories and forces (the rotational term
//     R_i w_i + R_j w_j is written symmetrically in i and j so that FMA
//     contraction cannot tell the two apart). Contact begins and ends
//     (rare) are logged by the pair's representative slot, lane by lane.
//  3. those rows, in slot order: the Coulomb bound (TangentialHistory::
//     slide), the history stored, and each part's force (normal spring,
//     normal damping, cohesion, tangential) and n x f_t summed per grain;
//     the grain's pair force is the sum of its parts.
// Separate passes keep the long dependency chain of a contact short, so
// that the out-of-order core overlaps consecutive rows: pass 2 is free of
// the geometry's gathers and branches and of the 12 per-part sums
// (bench/kernel_ab: 4 to 8% on chute_20000, session 7), and of the Coulomb
// bound (|f_t|^2, 1 / |f_t| and selects, about 40 cycles at the end of
// the chain) and the 6 sums, which pass 3 takes row after row (1.01 to
// 1.09, session 10).
// Then, per grain: gravity, the total force and torque, the work of each
// part over the trapezoid halves that meet at this evaluation (the part's
// summed force . the grain's step s_i, known once its force is: the sum
// over grains of F_part,i . dx_i equals the sum over pairs of F_part .
// (dx_i - dx_j); a fourth pass over the rows, F_part,ij . s_i row by row,
// was 2 to 4% slower, bench/kernel_ab in session 20) and, with
// ForceRequest::drift_next, the closing half kick and the next step's
// opening kick and drift. The fused step reads the
// group's own grains and its partners from the records (GrainRecords) and
// writes the next records only (the store stays behind them); any other
// evaluation reads the store, writes its forces, and kicks its v and w
// once every group is done (kick_store). No group waits for another: the threads take contiguous shares of the
// blocks of groups (each core keeps its share in cache), sized by the time
// each took on the last calls (WorkSplit: the base's blocks cost more);
// a thread done with its share takes the other's last blocks (ShareClaims:
// the two cores of a shared machine change speed from call to call); each
// block's arithmetic and tally are the same whoever runs it, and
// tallies add in block order.
// kUniform: every grain has the radius list.uniform_radius() and the mass
// list.uniform_mass() (the paper's monodisperse grains): constants instead
// of gathers and of the per-slot effective mass, with the same values.
// kFused: ForceRequest::drift_next (then never kVirial, always kAdvance and
// a kick), so that the fused step's code has no test of it. With kMeasure
// (a thermo row) it also writes the state it measured, x, v and w at this
// step, into the store (Simulation::observe reads it there), and the
// budget's pending half and telescoping term of that state: the same
// values a plain evaluation leaves, so a row is the same bit for bit.
template <class Cohesion, bool kDamped, bool kMeasure, bool kVirial, bool kUniform, bool kAdvance, bool kFused>
class Kernel {
  // An evaluation that is not fused reads the store itself, not records:
  // the state is then in the store alone (a thermo row, a dump frame with
  // its virial, 72 B per grain, or the evaluation before the first step,
  // would otherwise hold it twice: bench/README.md, sessions 15 and 16).
  static constexpr bool kFromStore = !kFused;

 public:
  Kernel(GrainStore& g, NeighbourList& list, const Box& box, const Laws& laws_in, const ForceRequest& req,
         ForceScratch& scratch)
      : g_(g), list_(list), box_(box), req_(req), scratch_(scratch), rec_(req.records ? *req.records : scratch.records),
        normal_(laws_in.normal),
        tangential_{laws_in.kt, laws_in.gamma_t, laws_in.mu},
        reach_(laws_in.reach),
        uniform_radius_(list.uniform_radius()),
        mass_alone_(simd8::broadcast(list.uniform_mass())),
        mass_pair_(simd8::broadcast(list.uniform_mass() * list.uniform_mass() /
                                    (list.uniform_mass() + list.uniform_mass()))) {  // as the list's meff
    if constexpr (kUniform) uniform_inertia_ = Inertia(mass_alone_, simd8::broadcast(uniform_radius_), req.dt);
    if constexpr (Cohesion::enabled) cohesion_ = laws_in.cohesion;
  }

  EnergyTally run() {
    const std::size_t n = g_.size();
    const std::size_t groups = list_.groups();
    const std::size_t blocks = list_.blocks();  // (NeighbourList::kBlockGroups groups each)
    scratch_.partial.assign(blocks, EnergyTally{});
    if (req_.ended) {
      if (scratch_.ended.size() < blocks) scratch_.ended.resize(blocks);
      for (std::size_t b = 0; b < blocks; ++b) scratch_.ended[b].clear();
    }
    if (req_.moved < 0.0 || list_.travel.size() != blocks) list_.forget_clearances();
    else
      for (double& travel : list_.travel) travel += 2.0 * req_.moved;  // a pair's gap shrinks by at most both grains' moves
    if (kFused && list_.partner_blocks_begin.size() != blocks + 1) list_.find_partner_blocks();  // (once per build)
    const std::size_t deepest = std::max<std::size_t>(1, list_.max_depth());
    // The records hold the state when nothing but the kernel's fused drift
    // has moved the grains since it wrote them (ForceRequest::moved >= 0);
    // else the store must be up to date (the fused step packs them from it).
    GrainRecords& rec = rec_;
    const bool records_current = req_.records && req_.moved >= 0.0 && rec.current_for(n);
    if (!records_current && (rec.store_behind || g_.kinematics_released()))
      throw std::logic_error("compute_forces: the store is behind its records (GrainRecords::write_back first)");
    const std::size_t record_doubles = simd8::kRecord * n + 1;  // gather3 reads one double past the last record
    // One copy of the state at a time (grain_records.hpp): the fused step
    // releases the store's f and t (nothing reads them before an evaluation
    // that is not fused writes them) and, as it packs the records, its x, v
    // and w, and the build positions and per-grain flow its build
    // reference copies. Any other evaluation reads and writes the store
    // alone: the records go back to it and are released.
    const bool in_place = kFused && n >= records_in_place_from();
    if (n < records_in_place_from() && !scratch_.next.empty())  // (a smaller store: kept between fused steps and plain ones)
      std::vector<NextRecords>().swap(scratch_.next);
    if constexpr (kFused) {
      if (in_place && list_.reader_first.size() != groups) list_.find_readers();  // (once per build)
      if (!records_current) {
        g_.release_forces();
        rec.pos3.resize(record_doubles);  // (the others as their arrays are released)
      }
      // A measuring step leaves the state it measured in the store's x, v,
      // w for Simulation::observe (sized here, kept when packing); they
      // stay for the next row (no allocation per row) until an evaluation
      // that is not fused. Simulation::advance asks for it only below
      // records_in_place_from, where holding them beside the records is
      // the second copy's trade.
      if constexpr (kMeasure)
        for (AlignedVector<double>* a : {&g_.x, &g_.y, &g_.z, &g_.vx, &g_.vy, &g_.vz, &g_.wx, &g_.wy, &g_.wz})
          if (a->size() != n) a->resize(n);
      if (records_current) rec.built.resize(groups);  // (else once the store's x, v and w are released, below)
      // The second copy of the records only where they are not written in place.
      for (AlignedVector<double>* v : {&rec.next_pos3, &rec.next_vel3, &rec.next_rot3}) {
        if (in_place) AlignedVector<double>().swap(*v);
        else if (records_current) v->resize(record_doubles);  // (else once the store's arrays are released)
      }
    } else {
      rec.write_back(g_, list_.flow);  // (if the store is behind)
      rec.release();
      g_.restore_motion();
    }
    // The mean-flow reference after this evaluation's drift, since the
    // build and over the step (FlowReference::spread).
    const std::uint64_t call = ++scratch_.calls;
    shift_cv_ = FlowReference::since_build_v(list_.flow.drifts + 1, req_.dt);
    shift_ca_ = FlowReference::since_build_a(list_.flow.drifts + 1, req_.dt);
    step_ca_ = shift_ca_ - FlowReference::since_build_a(list_.flow.drifts, req_.dt);
    // The team's shares, claims and buffers before it starts, for the team
    // OpenMP will give (no barrier in a step; again, in a single, should
    // the team be another size).
    const int expected_team = n > parallel_threshold() ? omp_get_max_threads() : 1;
    prepare_team(expected_team, blocks, deepest, in_place);
    const bool timing = block_times_on();
    if (timing) count_block_times(blocks);
    const auto team_work = [&] {
      if (omp_get_num_threads() != expected_team) {
#pragma omp single
        prepare_team(omp_get_num_threads(), blocks, deepest, in_place);
      }
      if constexpr (kFused) {
        if (!records_current) {  // every thread reads every other's: a barrier at the end
          // Array by array, each released once it is in the records (a
          // barrier each): the two copies of the state are never held at
          // once, only one array of it twice (bench/README.md, session 16).
#pragma omp for schedule(static)
          for (std::size_t G = 0; G < groups; ++G) pack_records(G, rec.pos3.data(), g_.x, g_.y, g_.z);
#pragma omp single
          {
            if constexpr (!kMeasure) g_.release_positions();
            rec.vel3.resize(record_doubles);
          }
#pragma omp for schedule(static)
          for (std::size_t G = 0; G < groups; ++G) pack_records(G, rec.vel3.data(), g_.vx, g_.vy, g_.vz);
#pragma omp single
          {
            if constexpr (!kMeasure) g_.release_velocities();
            rec.rot3.resize(record_doubles);
          }
#pragma omp for schedule(static)
          for (std::size_t G = 0; G < groups; ++G) pack_records(G, rec.rot3.data(), g_.wx, g_.wy, g_.wz);
#pragma omp single
          {
            if constexpr (!kMeasure) g_.release_spins();
            rec.built.resize(groups);  // in the memory of the store's x, v and w
          }
#pragma omp for schedule(static)
          for (std::size_t G = 0; G < groups; ++G) rec.pack_build_reference(G, g_, list_.flow);
#pragma omp single
          {
            g_.release_build_positions();  // in the build reference now, as the flow's per-grain values
            list_.flow.release_grain_flow();
            if (!in_place)
              for (AlignedVector<double>* v : {&rec.next_pos3, &rec.next_vel3, &rec.next_rot3}) v->resize(record_doubles);
          }
        }
      }
      const int me = omp_get_thread_num();
      ContactRow* rows = scratch_.rows[me].data();
      auto run_block = [&](std::size_t b, const RecordsOut& out, bool steal, bool first) {
        const double began = timing ? omp_get_wtime() : 0.0;
        LaneTally t;
        std::vector<ContactEnd>* ended = req_.ended ? &scratch_.ended[b] : nullptr;
        std::size_t G0 = b * kBlockGroups, G1 = std::min(groups, (b + 1) * kBlockGroups);
        if constexpr (kVirial) {
          if (req_.virial_grains > 0) {  // only the groups of those grains
            G0 = std::max(G0, req_.virial_first / kGroupSize);
            G1 = std::min(G1, (req_.virial_first + req_.virial_grains + kGroupSize - 1) / kGroupSize);
          }
        }
        WindowPrefetch ahead;
        if constexpr (kFused) ahead = window_prefetch(rec, b, first || steal, G1 - G0);
        for (std::size_t G = G0; G < G1; ++G) {
          ahead.next();
          group(G, t, ended, rows, out);
        }
        scratch_.partial[b] = t.sum();
        if (timing) {  // (each block is run by one thread per call)
          BlockTimes& times = scratch_.times;
          times.seconds[b] += omp_get_wtime() - began;
          times.thread[b] = me;
          times.stolen[b] += steal ? 1 : 0;
        }
      };
      // In place (the fused step on a large store, records_in_place_from),
      // a block's next records wait in `next` until nothing reads its
      // current ones, and are then written over them; otherwise they go to
      // the second copy (GrainRecords::next_pos3 ...).
      const int team = omp_get_num_threads();
      const Sweep sweep{scratch_.split.first(me), scratch_.split.last(me)};
      NextRecords* next = nullptr;
      if (in_place) {
        next = &scratch_.next[me];
        next->prepare((kBlockGroups - 1 + list_.readers_ahead) / kBlockGroups + 2, kBlockGroups * simd8::kLanes);
      }
      const RecordsOut second_copy{rec.next_pos3.data(), rec.next_vel3.data(), rec.next_rot3.data(), 0};
      ForceScratch::DoneMark* done = scratch_.done.get();
      const auto put = [&](std::size_t c, const double* slot) { put_block(c, slot, *next); };
      const auto all_done = [&](std::size_t first, std::size_t last) {  // blocks first .. last
        for (std::size_t c = first; c <= last; ++c)
          if (done[c].mark.load(std::memory_order_acquire) != call) return false;
        return true;
      };
      const double start = omp_get_wtime();
      std::size_t own = 0;
      for (std::size_t b; (b = scratch_.claims.take_front(me)) != ShareClaims::kNone; ++own) {
        RecordsOut out = second_copy;
        if (in_place) {
          const auto [readers_first, readers_last] = block_readers(b, groups);
          out = in_slot(next->in_order(b, sweep, readers_first, readers_last), b, *next);
        }
        run_block(b, out, false, own == 0);  // (one call: GCC then keeps the kernel inlined in one copy of run_block)
        if (in_place) {
          done[b].mark.store(call, std::memory_order_release);
          next->done_in_order(sweep, b, put);
          next->write_read_held(all_done, put);
        }
      }
      // The split steers by the time the whole share would have taken.
      const std::size_t share = sweep.last - sweep.first;
      const double seconds = omp_get_wtime() - start;
      scratch_.split.record(me, own > 0 ? seconds * static_cast<double>(share) / static_cast<double>(own) : seconds);
      // Then the other shares' last blocks.
      for (int step = 1; step < team; ++step) {
        const int other = (me + step) % team;
        // (In place, only as many as there are slots to hold them: the
        // owner runs the rest.)
        for (std::size_t b;
             (!in_place || next->can_hold()) && (b = scratch_.claims.take_back(other)) != ShareClaims::kNone;) {
          RecordsOut out = second_copy;
          if (in_place) {
            const auto [readers_first, readers_last] = block_readers(b, groups);
            out = in_slot(next->held(b, readers_first, readers_last), b, *next);
          }
          run_block(b, out, true, false);
          if (in_place) done[b].mark.store(call, std::memory_order_release);
        }
      }
      if (in_place) {
        next->write_when_read(all_done, put);
      } else if constexpr (!kFused) {
        if (req_.kick) {  // once no group reads the store's v and w any more
#pragma omp barrier
#pragma omp for schedule(static)
          for (std::size_t G = 0; G < groups; ++G) kick_store(G);
        }
      }
    };
    // A team of one does its work on the calling thread: with GCC's
    // runtime a parallel region of one thread still joins through a futex
    // call, 1.5 us a step on these VMs (bench/README.md, session 32; LLVM's
    // makes none). Inside another parallel region it is a region still, so
    // that the worksharing constructs bind to a team of their own.
    if (expected_team > 1 || omp_in_parallel()) {
#pragma omp parallel if (expected_team > 1)
      team_work();
    } else {
      team_work();
    }
    scratch_.split.update();
    // Only the fused step writes the records of the state it leaves, and
    // only there (the store is behind); any other writes the store.
    rec.valid = kFused;
    rec.store_behind = kFused;
    rec.n = n;
    if (kFused && !in_place) {
      std::swap(rec.pos3, rec.next_pos3);
      std::swap(rec.vel3, rec.next_vel3);
      std::swap(rec.rot3, rec.next_rot3);
    }
    EnergyTally total;
    for (const EnergyTally& p : scratch_.partial) total.add(p);
    // Each listed pair's separation shrank by at most the drift of both
    // grains (the margin: the drift's own round-off, far below it), or by
    // the bound against the mean flow (FlowReference), whichever is less:
    // for the rows of block b, the largest drift (and offset) of b's grains
    // and of its partner blocks' (NeighbourList::partner_blocks), so that
    // a calm block's rows stay clear longer however fast the surface
    // moves: 2 to 11% fewer rows looked at, 1 to 2% faster on 1 thread
    // (bench/README.md, session 29).
    if constexpr (kFused) {
      const std::uint32_t* begin = list_.partner_blocks_begin.data();
      const std::uint32_t* partner = list_.partner_blocks.data();
      for (std::size_t b = 0; b < blocks; ++b) {
        const EnergyTally& own = scratch_.partial[b];
        double drift = 0.0, off = 0.0;  // the partner blocks' largest
        for (std::uint32_t c = begin[b]; c < begin[b + 1]; ++c) {
          drift = std::max(drift, scratch_.partial[partner[c]].max_drift);
          off = std::max(off, scratch_.partial[partner[c]].max_drift_off);
        }
        list_.travel[b] += std::min((own.max_drift + drift) * (1.0 + 1e-12),
                                    list_.flow.spread(own.max_drift_off, off, req_.dt, step_ca_));
      }
      ++list_.flow.drifts;
    }
    if (req_.ended)
      for (std::size_t b = 0; b < blocks; ++b)
        req_.ended->insert(req_.ended->end(), scratch_.ended[b].begin(), scratch_.ended[b].end());
    return total;
  }

 private:
  // Block b's prefetch of the records it reads first (window_front); a
  // thread's first block and a stolen one take their own grains too,
  // which the blocks before them in store order may not have run here.
  WindowPrefetch window_prefetch(const GrainRecords& rec, std::size_t b, bool cold, std::size_t block_groups) const {
    const std::size_t own_first = b * kBlockGroups * kGroupSize;
    const std::size_t first = b == 0 || cold ? own_first : std::max<std::size_t>(own_first, list_.window_front[b - 1]);
    return WindowPrefetch(rec, first, list_.window_front[b], block_groups);
  }
  // One more evaluation in the block times (block_times_on()), which start
  // again from zero when the block count changes.
  void count_block_times(std::size_t blocks) {
    BlockTimes& times = scratch_.times;
    if (times.seconds.size() != blocks) {
      times.calls = 0;
      times.seconds.assign(blocks, 0.0);
      times.thread.assign(blocks, 0);
      times.stolen.assign(blocks, 0);
    }
    ++times.calls;
  }
  // The threads' shares of the blocks and their buffers, for a team of
  // `team` threads.
  void prepare_team(int team, std::size_t blocks, std::size_t deepest, bool in_place) {
    scratch_.split.prepare(team, blocks);
    list_.history_blocks.ensure_threads(team);  // a run of fresh blocks per thread
    scratch_.claims.reset(scratch_.split, team);
    if (scratch_.rows.size() < static_cast<std::size_t>(team)) scratch_.rows.resize(team);
    for (std::vector<ContactRow>& r : scratch_.rows)
      if (r.size() < deepest) r.resize(deepest);
    if (in_place) {
      if (scratch_.next.size() < static_cast<std::size_t>(team)) scratch_.next.resize(team);
      if (scratch_.done_blocks < blocks) {
        scratch_.done = std::make_unique<ForceScratch::DoneMark[]>(blocks);  // (zeros: no call yet)
        scratch_.done_blocks = blocks;
      }
    }
  }
  // Where a block's next records go: grain i's at pos + 3 (i - first) and
  // the same in vel and rot.
  struct RecordsOut {
    double *pos = nullptr, *vel = nullptr, *rot = nullptr;
    std::size_t first = 0;
  };
  // In a NextRecords slot for block b.
  static RecordsOut in_slot(double* slot, std::size_t b, const NextRecords& next) {
    return {slot, slot + next.part(), slot + 2 * next.part(), b * kBlockGroups * simd8::kLanes};
  }
  // The first and last block whose groups read block b's records.
  std::pair<std::size_t, std::size_t> block_readers(std::size_t b, std::size_t groups) const {
    std::uint32_t first = ~std::uint32_t{0}, last = 0;
    for (std::size_t G = b * kBlockGroups; G < std::min(groups, (b + 1) * kBlockGroups); ++G) {
      first = std::min(first, list_.reader_first[G]);
      last = std::max(last, list_.reader_last[G]);
    }
    return {first / kBlockGroups, last / kBlockGroups};
  }
  // Block c's next records from their slot over its current ones.
  void put_block(std::size_t c, const double* slot, const NextRecords& next) {
    const std::size_t first = c * kBlockGroups * simd8::kLanes;
    const std::size_t count = simd8::kRecord * (std::min(g_.size(), first + kBlockGroups * simd8::kLanes) - first);
    const std::size_t at = simd8::kRecord * first, part = next.part();
    std::memcpy(rec_.pos3.data() + at, slot, count * sizeof(double));
    std::memcpy(rec_.vel3.data() + at, slot + part, count * sizeof(double));
    std::memcpy(rec_.rot3.data() + at, slot + 2 * part, count * sizeof(double));
  }

  // Lanes i0 .. i0+7 of a per-grain array (lanes past the end get `fill`).
  static V lanes(const double* p, std::size_t i0, std::size_t valid, double fill) {
    if (valid == simd8::kLanes) return simd8::load(p + i0);
    V v = simd8::broadcast(fill);
    for (std::size_t l = 0; l < valid; ++l) v[l] = p[i0 + l];
    return v;
  }
  static V lanes(const float* p, std::size_t i0, std::size_t valid) {  // as doubles; 0 past the end
    if (valid == simd8::kLanes) return simd8::load_widened(p + i0);
    V v{};
    for (std::size_t l = 0; l < valid; ++l) v[l] = p[i0 + l];
    return v;
  }
  static void put(double* p, std::size_t i0, std::size_t valid, V v) {
    if (valid == simd8::kLanes) return simd8::store(p + i0, v);
    for (std::size_t l = 0; l < valid; ++l) p[i0 + l] = v[l];
  }
  // 1/m, 1/I and the half kicks per force and torque, lane by lane; for one
  // kind of grain computed once (the same values).
  struct Inertia {
    V inv_m, inv_i, kick_m, kick_i;
    Inertia() = default;
    Inertia(V mass, V radius, double dt)
        : inv_m(1.0 / mass), inv_i(1.0 / moment_of_inertia(mass, radius)), kick_m(half_kick_per_force(dt, mass)),
          kick_i(half_kick_per_torque(dt, mass, radius)) {}
  };

  // Grains i0 .. i0 + valid - 1 as records (a, b, c) at `records`.
  static void put_records(double* records, std::size_t i0, std::size_t valid, V a, V b, V c) {
    if (valid == simd8::kLanes) return simd8::put3(records + simd8::kRecord * i0, a, b, c);
    for (std::size_t l = 0; l < valid; ++l) {
      double* r = records + simd8::kRecord * (i0 + l);
      r[0] = a[l];
      r[1] = b[l];
      r[2] = c[l];
    }
  }
  // Grains i0 .. i0 + valid - 1 from their records (lanes past the end: 0).
  [[gnu::always_inline]] static void own_records(const double* records, std::size_t i0, std::size_t valid, V& a,
                                                 V& b, V& c) {
    if (valid == simd8::kLanes) return simd8::load3(records + simd8::kRecord * i0, a, b, c);
    a = b = c = V{};
    for (std::size_t l = 0; l < valid; ++l) {
      const double* r = records + simd8::kRecord * (i0 + l);
      a[l] = r[0];
      b[l] = r[1];
      c[l] = r[2];
    }
  }
  // Group G's records at `records` from the store's arrays a, b, c.
  void pack_records(std::size_t G, double* records, const AlignedVector<double>& a, const AlignedVector<double>& b,
                    const AlignedVector<double>& c) const {
    const std::size_t i0 = G * simd8::kLanes, valid = std::min<std::size_t>(simd8::kLanes, g_.size() - i0);
    put_records(records, i0, valid, lanes(a.data(), i0, valid, 0.0), lanes(b.data(), i0, valid, 0.0),
                lanes(c.data(), i0, valid, 0.0));
  }

  static void put3(AlignedVector<double>& x, AlignedVector<double>& y, AlignedVector<double>& z, std::size_t i0,
                   std::size_t valid, V a, V b, V c) {
    put(x.data(), i0, valid, a);
    put(y.data(), i0, valid, b);
    put(z.data(), i0, valid, c);
  }

  // Where a contact begins or ends: on the line of centres, from the centre
  // of the pair's larger-id grain b by R_b less half the overlap.
  double contact_height(std::uint32_t i, std::uint32_t j) const {
    const GrainStore& g = g_;
    const std::uint32_t a = g.id[i] < g.id[j] ? i : j, b = a == i ? j : i;
    double pa[3], pb[3];
    if constexpr (!kFromStore) {  // the records: the store may be behind them
      std::memcpy(pa, rec_.pos3.data() + simd8::kRecord * a, sizeof pa);
      std::memcpy(pb, rec_.pos3.data() + simd8::kRecord * b, sizeof pb);
    } else {
      pa[0] = g.x[a], pa[1] = g.y[a], pa[2] = g.z[a];
      pb[0] = g.x[b], pb[1] = g.y[b], pb[2] = g.z[b];
    }
    const double dx = box_.image_near_x(pa[0] - pb[0]), dy = box_.image_near_y(pa[1] - pb[1]), dz = pa[2] - pb[2];
    const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
    const double radsum = g.radius[a] + g.radius[b];
    return pb[2] + (g.radius[b] - 0.5 * (radsum - r)) * dz / r;
  }

  // Contact begins and ends in the lanes of `changed` (slots s0 + lane).
  void log_events(unsigned changed, M engaged, std::size_t s0, std::size_t i0, simd8::I partner,
                  std::vector<ContactEnd>* ended) {
    NeighbourList& list = list_;
    for (int l = 0; l < simd8::kLanes; ++l) {
      if (!(changed >> l & 1u)) continue;
      const std::size_t s = s0 + l;
      const auto i = static_cast<std::uint32_t>(i0 + l), j = partner[l];
      if (engaged[l]) list.flags[s] |= NeighbourList::kEngaged;
      else list.flags[s] &= static_cast<std::uint8_t>(~NeighbourList::kEngaged);
      if (!list.track_begins) continue;
      const double height = contact_height(i, j);
      if (engaged[l]) {
        list.begin_step[s] = req_.step;
        list.begin_height[s] = height;
      } else {
        if (ended)
          ended->push_back({std::min(g_.id[i], g_.id[j]), std::max(g_.id[i], g_.id[j]), list.begin_step[s],
                            req_.step, list.begin_height[s], height});
        list.begin_step[s] = -1;
      }
    }
  }

  // A slot row's lanes: in the list, touching, in the cohesive reach, and
  // their flags.
  struct RowState {
    M in_list, touching, in_reach, flags, held, before, speaks;
  };
  RowState classify(M real, std::size_t k, V rsq, V radsum, const std::uint8_t* flag_row) const {
    RowState r;
    r.in_list = real > static_cast<std::int64_t>(k);
    r.touching = r.in_list & (rsq < radsum * radsum);
    r.in_reach = M{};
    if constexpr (Cohesion::enabled) {
      const V interact = radsum + reach_;
      r.in_reach = r.in_list & (rsq < interact * interact);
    }
    r.flags = simd8::widen(simd8::load8(flag_row));
    r.held = (r.flags & NeighbourList::kHeld) != 0;  // u is zero elsewhere: not even loaded
    r.before = (r.flags & NeighbourList::kEngaged) != 0;
    r.speaks = (r.flags & NeighbourList::kSpeaks) != 0;
    return r;
  }

  // A block's tally, lane by lane (summed over lanes once per block).
  struct LaneTally {
    V work_gravity{}, work_spring{}, work_damp{}, work_coh{}, work_tan{}, pending{}, telescoping{};
    V max_overlap{}, e_spring{}, e_tangential{}, e_cohesion{};
    M contacts{};
    V max_drift_sq{}, max_shift_off_sq{}, max_drift_off_sq{};
    std::int64_t rows_skipped = 0;
    bool beyond_skin = false;
    EnergyTally sum() const {
      EnergyTally t;
      t.work_gravity = simd8::sum(work_gravity);
      t.work_normal_spring = simd8::sum(work_spring);
      t.work_normal_damping = simd8::sum(work_damp);
      t.work_cohesion = simd8::sum(work_coh);
      t.work_tangential = simd8::sum(work_tan);
      t.pending = simd8::sum(pending);
      t.telescoping = simd8::sum(telescoping);
      for (int l = 0; l < simd8::kLanes; ++l) t.max_overlap = std::max(t.max_overlap, max_overlap[l]);
      t.energy_normal_spring = simd8::sum(e_spring);
      t.energy_tangential_spring = simd8::sum(e_tangential);
      t.energy_cohesion = simd8::sum(e_cohesion);
      for (int l = 0; l < simd8::kLanes; ++l) t.contacts += contacts[l];
      t.beyond_skin = beyond_skin;
      t.rows_skipped = rows_skipped;
      double drift_sq = 0.0, shift_off_sq = 0.0, drift_off_sq = 0.0;
      for (int l = 0; l < simd8::kLanes; ++l) {
        drift_sq = std::max(drift_sq, max_drift_sq[l]);
        shift_off_sq = std::max(shift_off_sq, max_shift_off_sq[l]);
        drift_off_sq = std::max(drift_off_sq, max_drift_off_sq[l]);
      }
      t.max_drift = std::sqrt(drift_sq);
      t.max_shift_off = std::sqrt(shift_off_sq);
      t.max_drift_off = std::sqrt(drift_off_sq);
      return t;
    }
  };

  // The closing half kick (explicit FMAs: the same in every kernel);
  // frozen grains keep their v and w.
  static void closing_kick(M live, const Inertia& in, V fx, V fy, V fz, V tx, V ty, V tz, V vx, V vy, V vz, V wx,
                           V wy, V wz, V& nvx, V& nvy, V& nvz, V& nwx, V& nwy, V& nwz) {
    using simd8::fma;
    nvx = live ? fma(in.kick_m, fx, vx) : vx, nvy = live ? fma(in.kick_m, fy, vy) : vy;
    nvz = live ? fma(in.kick_m, fz, vz) : vz;
    nwx = live ? fma(in.kick_i, tx, wx) : wx, nwy = live ? fma(in.kick_i, ty, wy) : wy;
    nwz = live ? fma(in.kick_i, tz, wz) : wz;
  }
  // A fused step's group of 8 frozen grains (the rough base: a build sorts
  // frozen grains first in the store, and lane balance puts them at the end
  // of their windows, so most of them fill whole groups): what the whole
  // path gives them, bit for bit, without it. They list no partners, get no force,
  // kick or drift (their next records are their records), add +0 to every
  // work, and leave their positions exactly as built (dx = 0); only their
  // offset from the list's mean flow is measured, as for every grain
  // (FlowReference: V need not vanish at the base). A frozen group cost a
  // mobile one's per-grain part: 1.4 us a step for the 256 frozen grains
  // of chute_5000's first block (bench/README.md, session 28).
  void frozen_group(std::size_t G, std::size_t i0, LaneTally& t, const RecordsOut& out) const {
    const std::size_t at = simd8::kRecord * i0, to = simd8::kRecord * (i0 - out.first);
    constexpr std::size_t bytes = simd8::kRecord * simd8::kLanes * sizeof(double);
    std::memcpy(out.pos + to, rec_.pos3.data() + at, bytes);
    std::memcpy(out.vel + to, rec_.vel3.data() + at, bytes);
    std::memcpy(out.rot + to, rec_.rot3.data() + at, bytes);
    const V zero{};
    flow_offsets(rec_.built[G], zero, zero, zero, zero, zero, zero, t);
  }
  // A group's offsets from the list's mean flow (FlowReference; frozen
  // grains too: they stay where they were built, and V need not vanish
  // there): its displacement since the build (d) and over this step (m).
  void flow_offsets(const BuildReference& built, V dx, V dy, V dz, V mx, V my, V mz, LaneTally& t) const {
    const V ux = simd8::load_widened(built.vx), uy = simd8::load_widened(built.vy), uz = simd8::load_widened(built.vz);
    const V ax = simd8::load_widened(built.ax), ay = simd8::load_widened(built.ay), az = simd8::load_widened(built.az);
    t.max_shift_off_sq = simd8::max(
        t.max_shift_off_sq, FlowReference::off_sq(dx, dy, dz, ux, uy, uz, ax, ay, az, shift_cv_, shift_ca_));
    t.max_drift_off_sq = simd8::max(
        t.max_drift_off_sq, FlowReference::off_sq(mx, my, mz, ux, uy, uz, ax, ay, az, req_.dt, step_ca_));
  }
  M live_lanes(std::size_t i0, std::size_t valid) const {
    M live{};
    if (valid == simd8::kLanes) live = simd8::widen(simd8::load8(g_.frozen.data() + i0)) == 0;
    else for (std::size_t l = 0; l < valid; ++l) live[l] = g_.frozen[i0 + l] ? 0 : -1;
    return live;
  }
  Inertia inertia(std::size_t i0, std::size_t valid) const {
    if constexpr (kUniform) return uniform_inertia_;
    return Inertia(lanes(g_.mass.data(), i0, valid, 1.0), lanes(g_.radius.data(), i0, valid, 1.0), req_.dt);
  }
  // Group G's closing half kick, in the store, from its forces there (an
  // evaluation that is not fused, after every group's forces).
  void kick_store(std::size_t G) {
    GrainStore& g = g_;
    const std::size_t i0 = G * simd8::kLanes, valid = std::min<std::size_t>(simd8::kLanes, g.size() - i0);
    const auto load = [&](const AlignedVector<double>& a) { return lanes(a.data(), i0, valid, 0.0); };
    V nvx, nvy, nvz, nwx, nwy, nwz;
    closing_kick(live_lanes(i0, valid), inertia(i0, valid), load(g.fx), load(g.fy), load(g.fz), load(g.tx),
                 load(g.ty), load(g.tz), load(g.vx), load(g.vy), load(g.vz), load(g.wx), load(g.wy), load(g.wz), nvx,
                 nvy, nvz, nwx, nwy, nwz);
    put3(g.vx, g.vy, g.vz, i0, valid, nvx, nvy, nvz);
    put3(g.wx, g.wy, g.wz, i0, valid, nwx, nwy, nwz);
  }

  // out (the fused step): where G's next records go.
  [[gnu::always_inline]] void group(std::size_t G, LaneTally& t, std::vector<ContactEnd>* ended,
                                    ContactRow* __restrict rows, const RecordsOut& out) {
    GrainStore& g = g_;
    NeighbourList& list = list_;
    const std::size_t n = g.size();
    const std::size_t i0 = G * simd8::kLanes, valid = std::min<std::size_t>(simd8::kLanes, n - i0);
    const double dt = req_.dt;
    if constexpr (kFused && !kMeasure && !kVirial)
      if (valid == simd8::kLanes && !simd8::any(live_lanes(i0, valid))) return frozen_group(G, i0, t, out);
    const auto normal = normal_;
    const auto tangential = tangential_;
    const double* __restrict prad = g.radius.data();
    const double* __restrict pos3 = rec_.pos3.data();
    const double* __restrict vel3 = rec_.vel3.data();
    const double* __restrict rot3 = rec_.rot3.data();
    const std::uint32_t* __restrict pj = list.neighbour.data();
    const double* __restrict pmeff = list.meff.data();
    HistoryPool& history = list.history_blocks;
    HistoryBlock* __restrict blocks = history.blocks();  // (a take never moves them)
    std::uint8_t* __restrict pflags = list.flags.data();

    V xi, yi, zi, vxi, vyi, vzi, wxi, wyi, wzi;
    if constexpr (!kFromStore) {
      own_records(pos3, i0, valid, xi, yi, zi);
      own_records(vel3, i0, valid, vxi, vyi, vzi);
      own_records(rot3, i0, valid, wxi, wyi, wzi);
    } else {
      xi = lanes(g.x.data(), i0, valid, 0.0), yi = lanes(g.y.data(), i0, valid, 0.0), zi = lanes(g.z.data(), i0, valid, 0.0);
      vxi = lanes(g.vx.data(), i0, valid, 0.0), vyi = lanes(g.vy.data(), i0, valid, 0.0);
      vzi = lanes(g.vz.data(), i0, valid, 0.0);
      wxi = lanes(g.wx.data(), i0, valid, 0.0), wyi = lanes(g.wy.data(), i0, valid, 0.0);
      wzi = lanes(g.wz.data(), i0, valid, 0.0);
    }
    const V ri = kUniform ? simd8::broadcast(uniform_radius_) : lanes(prad, i0, valid, 1.0);
    M real{};  // slots per lane
    if (valid == simd8::kLanes) real = simd8::widen(simd8::load(list.count.data() + i0));
    else for (std::size_t l = 0; l < valid; ++l) real[l] = list.count[i0 + l];

    V nftx{}, nfty{}, nftz{};  // n x f_t, summed in slot order
    V max_overlap{};
    V vir[9] = {};
    V e_spring{}, e_tangential{}, e_cohesion{};
    M contacts{};
    const std::size_t base = list.group_offset[G], deep = list.depth(G);
    // Pass 1, every slot row: the geometry. Rows where some lane touches, is
    // in the cohesive reach or holds history go to pass 2 (in `rows`);
    // elsewhere only a cohesive contact that left the reach can end.
    std::size_t full = 0;
    const PeriodicAxis along_x(box_.lx), along_y(box_.ly);
    const double travel = list.travel[G / kBlockGroups];
    double* __restrict clear_until = list.clear_until.data() + base / simd8::kLanes;  // this group's rows
    std::uint32_t* __restrict history_row = list.history_row.data() + base / simd8::kLanes;
    for (std::size_t k = 0; k < deep; ++k) {
      if (travel < clear_until[k]) {  // nothing can have come within reach since the row's last look
        ++t.rows_skipped;
        continue;
      }
      const std::size_t s0 = base + k * simd8::kLanes;
      const simd8::I j = simd8::load(pj + s0);
      V xj, yj, zj;
      if constexpr (!kFromStore) simd8::gather3(pos3, pj + s0, xj, yj, zj);
      else xj = simd8::gather(g.x.data(), j), yj = simd8::gather(g.y.data(), j), zj = simd8::gather(g.z.data(), j);
      const V dx = along_x.nearest(xi - xj);
      const V dy = along_y.nearest(yi - yj);
      const V dz = zi - zj;
      const V rsq = dx * dx + dy * dy + dz * dz;
      rows[full].dx = dx;
      rows[full].dy = dy;
      rows[full].dz = dz;
      rows[full].rsq = rsq;
      rows[full].k = k;
      // A row where some lane held history at the last evaluation goes to
      // pass 2 whatever its geometry: a branch on its flag bytes (loaded
      // long before the gathers arrive), past the tests below. Its history
      // is asked for now, so that pass 2 does not wait for it (kernel_ab
      // 0.95 to 0.99 against an A/A control of 0.97 to 1.02: up to 3%).
      std::uint64_t flag_bytes;
      std::memcpy(&flag_bytes, pflags + s0, sizeof flag_bytes);
      if (flag_bytes & kHeldInEveryByte) {
        const HistoryBlock* h = blocks + history_row[k];
        __builtin_prefetch(h->u[0]);
        __builtin_prefetch(h->u[1]);
        __builtin_prefetch(h->u[2]);
        if constexpr (Cohesion::enabled) rows[full].well_only = false;
        ++full;
        continue;
      }
      const V radsum = kUniform ? ri + ri : ri + simd8::gather(prad, j);
      const RowState row = classify(real, k, rsq, radsum, pflags + s0);
      // Without a branch on the geometry (it would wait for the gathers and
      // mispredict at every switch between full and skipped rows): the row
      // is written in any case and kept if it needs the full path.
      const bool needs_full = simd8::any(row.touching | row.in_reach);
      if constexpr (Cohesion::enabled) rows[full].well_only = !simd8::any(row.touching);
      full += needs_full ? 1 : 0;
      // A row that needs nothing now: its clearance, a lower bound of the
      // smallest gap beyond the reach of its lanes (r from the 14-bit
      // estimate, made a lower bound by 2^-13; lanes past the grain's list:
      // none), less a margin for the round-off of the comparisons.
      const V r_low = rsq * simd8::rsqrt_estimate(rsq) * (1.0 - 0x1p-13);
      const V gap = row.in_list ? r_low - (Cohesion::enabled ? radsum + reach_ : radsum) : simd8::broadcast(1e300);
      clear_until[k] = needs_full ? clear_until[k] : travel + simd8::min(gap) - 1e-9;
      const unsigned ended_here = needs_full ? 0u : simd8::bits(row.speaks & row.before);  // touching nowhere
      if (ended_here) log_events(ended_here, row.touching, s0, i0, j, ended);
    }
    // Pass 2: the full path of those rows.
    for (std::size_t q = 0; q < full; ++q) {
      ContactRow& contact = rows[q];
      const std::size_t k = contact.k;
      const std::size_t s0 = base + k * simd8::kLanes;
      const simd8::I j = simd8::load(pj + s0);
      const V dx = contact.dx, dy = contact.dy, dz = contact.dz, rsq = contact.rsq;
      const V rj = kUniform ? ri : simd8::gather(prad, j);
      const V radsum = ri + rj;
      const RowState row = classify(real, k, rsq, radsum, pflags + s0);
      const M in_list = row.in_list, touching = row.touching, in_reach = row.in_reach, flags = row.flags,
              before = row.before, speaks = row.speaks;
      M engaged = touching;
      V r, rinv;
      simd8::sqrt_and_inverse(rsq, r, rinv);
      rinv = in_list ? rinv : V{};  // padding slots: n = 0, not 0 x inf
      const V nx = dx * rinv, ny = dy * rinv, nz = dz * rinv;
      contact.nx = nx;
      contact.ny = ny;
      contact.nz = nz;
      const V overlap = radsum - r;
      max_overlap = touching ? simd8::max(max_overlap, overlap) : max_overlap;
      V f_coh{};
      if constexpr (Cohesion::enabled) {
        const auto cohesion = cohesion_;
        const M in_well = in_reach & cohesion.in_range(overlap);
        f_coh = in_well ? cohesion.force(overlap) : V{};
        if constexpr (kMeasure) e_cohesion += in_well & speaks ? cohesion.energy(overlap) : V{};
        if (req_.cohesive_contacts) engaged = engaged | in_well;
      }
      if (Cohesion::enabled && contact.well_only) {  // (constexpr first: at A = 0 nothing reads well_only)
        // No lane touches or held history: the cohesive force alone. What
        // the full path would find for such lanes (no spring, damping or
        // tangential force, u = 0), without their velocities: pass 3 adds
        // the same to the same sums. Bonds near touching are as many as
        // contacts in a cohesive pile: a quarter of the rows here.
        contact.trial = laws::TangentialTrial<V>{};
        simd8::store(pflags + s0, simd8::narrow(flags & ~std::int64_t{NeighbourList::kHeld}));
        contact.holds = false;
        contact.f_spring = V{};
        contact.f_damp = V{};
        contact.f_coh = f_coh;
        if constexpr (kMeasure) contact.counted = M{};
        const unsigned changed = simd8::bits(speaks & (engaged != before));
        if (changed) log_events(changed, engaged, s0, i0, j, ended);
        continue;
      }
      const V meff = kUniform ? ((flags & NeighbourList::kPartnerFrozen) != 0 ? mass_alone_ : mass_pair_)
                              : simd8::load(pmeff + s0);
      V vxj, vyj, vzj, wxj, wyj, wzj;
      if constexpr (!kFromStore) {
        simd8::gather3(vel3, pj + s0, vxj, vyj, vzj);
        simd8::gather3(rot3, pj + s0, wxj, wyj, wzj);
      } else {
        vxj = simd8::gather(g.vx.data(), j), vyj = simd8::gather(g.vy.data(), j), vzj = simd8::gather(g.vz.data(), j);
        wxj = simd8::gather(g.wx.data(), j), wyj = simd8::gather(g.wy.data(), j), wzj = simd8::gather(g.wz.data(), j);
      }
      const V vx = vxi - vxj, vy = vyi - vyj, vz = vzi - vzj;
      const V vn = vx * nx + vy * ny + vz * nz;
      const V f_spring = touching ? normal.spring(overlap) : V{};
      const V f_damp = touching ? normal.damping(meff, vn) : V{};
      // R_i w_i + R_j w_j, symmetric in i and j bit for bit.
      V sx, sy, sz;
      if constexpr (kUniform) {
        sx = ri * (wxi + wxj);
        sy = ri * (wyi + wyj);
        sz = ri * (wzi + wzj);
      } else {
        const V rs = 0.5 * (ri + rj), rd = 0.5 * (ri - rj);
        sx = rs * (wxi + wxj) + rd * (wxi - wxj);
        sy = rs * (wyi + wyj) + rd * (wyi - wyj);
        sz = rs * (wzi + wzj) + rd * (wzi - wzj);
      }
      const V vt0 = vx - vn * nx - (sy * nz - sz * ny), vt1 = vy - vn * ny - (sz * nx - sx * nz),
              vt2 = vz - vn * nz - (sx * ny - sy * nx);
      const HistoryBlock& h = blocks[history_row[k]];  // block 0 (zeros) where no lane held
      const auto trial = tangential.template stick<kAdvance>(nx, ny, nz, vt0, vt1, vt2, meff, dt, simd8::load(h.u[0]),
                                                             simd8::load(h.u[1]), simd8::load(h.u[2]));
      // Lanes that do not touch get u = 0 and f_t = 0, here rather than
      // after the Coulomb bound: a zero trial force does not slide.
      contact.trial.u0 = touching ? trial.u0 : V{};
      contact.trial.u1 = touching ? trial.u1 : V{};
      contact.trial.u2 = touching ? trial.u2 : V{};
      if constexpr (kDamped) {  // else pass 3 takes the spring force from u again: fewer stores and loads
        contact.trial.ft0 = touching ? trial.ft0 : V{};
        contact.trial.ft1 = touching ? trial.ft1 : V{};
        contact.trial.ft2 = touching ? trial.ft2 : V{};
        contact.trial.u_sq = trial.u_sq;
        contact.trial.d0 = trial.d0;
        contact.trial.d1 = trial.d1;
        contact.trial.d2 = trial.d2;
      }
      const M next_flags = touching ? flags | NeighbourList::kHeld : flags & ~std::int64_t{NeighbourList::kHeld};
      simd8::store(pflags + s0, simd8::narrow(next_flags));
      contact.holds = simd8::any(touching);
      contact.f_spring = f_spring;
      contact.f_damp = f_damp;
      if constexpr (Cohesion::enabled) contact.f_coh = f_coh;
      if constexpr (kMeasure) {
        const M counted = touching & speaks;
        contact.counted = counted;
        contacts -= counted;  // true is -1
        e_spring += counted ? normal.energy(overlap) : V{};
      }
      const unsigned changed = simd8::bits(speaks & (engaged != before));
      if (changed) log_events(changed, engaged, s0, i0, j, ended);
    }
    // Pass 3, in slot order: the Coulomb bound, the history, and each
    // part's force and n x f_t summed per grain (explicit FMAs: as GCC
    // contracted them when these sums were in pass 2).
    V spring_x{}, spring_y{}, spring_z{}, damp_x{}, damp_y{}, damp_z{}, coh_x{}, coh_y{}, coh_z{};
    V tan_x{}, tan_y{}, tan_z{};
    // Each grain holds half of r_ij (x) F_ij.
    const auto add_virial = [&](const ContactRow& row, V fn, V ft0, V ft1, V ft2) {
      const V d[3] = {row.dx, row.dy, row.dz};
      const V f[3] = {simd8::fma(fn, row.nx, ft0), simd8::fma(fn, row.ny, ft1), simd8::fma(fn, row.nz, ft2)};
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) vir[3 * a + c] += 0.5 * d[a] * f[c];
    };
    for (std::size_t q = 0; q < full; ++q) {
      ContactRow& row = rows[q];
      using simd8::fma;
      if (Cohesion::enabled && row.well_only) {  // (pass 2): u = 0 and f_t = 0; nothing adds to the other sums
        if (const std::uint32_t block = history_row[row.k]; block != HistoryPool::kZero) {
          HistoryBlock& h = blocks[block];
          simd8::store(h.u[0], V{});
          simd8::store(h.u[1], V{});
          simd8::store(h.u[2], V{});
        }
        coh_x = fma(row.f_coh, row.nx, coh_x);
        coh_y = fma(row.f_coh, row.ny, coh_y);
        coh_z = fma(row.f_coh, row.nz, coh_z);
        if constexpr (kVirial) add_virial(row, row.f_spring + row.f_damp + row.f_coh, V{}, V{}, V{});
        continue;
      }
      V u0, u1, u2, ft0, ft1, ft2;
      laws::TangentialTrial<V> trial = row.trial;
      if constexpr (!kDamped) {  // as stick's trial force, bit for bit (-0 where u = 0 adds as +0 to the sums)
        trial.ft0 = tangential.spring_force(trial.u0);
        trial.ft1 = tangential.spring_force(trial.u1);
        trial.ft2 = tangential.spring_force(trial.u2);
      }
      const V fn = Cohesion::enabled ? row.f_spring + row.f_damp + row.f_coh : row.f_spring + row.f_damp;
      tangential.slide(trial, tangential.mu * simd8::abs(fn), u0, u1, u2, ft0, ft1, ft2);  // mu |F_N|
      // The history: a row takes a block when it first holds and keeps it,
      // with zeros where no lane touches, until the list is compacted
      // (NeighbourList::compact_history), reordered or rebuilt. Giving it
      // back at once made a row whose one contact flickers take and give
      // again and again (5% of the step on chute_20000, bench/README.md,
      // session 15).
      std::uint32_t& block = history_row[row.k];
      if (row.holds && block == HistoryPool::kZero) block = history.take(omp_get_thread_num());
      if (block != HistoryPool::kZero) {
        HistoryBlock& h = blocks[block];
        simd8::store(h.u[0], u0);
        simd8::store(h.u[1], u1);
        simd8::store(h.u[2], u2);
      }
      const V nx = row.nx, ny = row.ny, nz = row.nz;
      // Each part's force on the grain, summed in slot order: the grain's
      // pair force is their sum, and each part's work over the step that
      // sum's dot product with the grain's step s_i (below, once s_i is
      // known). (Summing the pair force row by row as well was 1 to 3%
      // slower: bench/kernel_ab, session 20.)
      spring_x = fma(row.f_spring, nx, spring_x);
      spring_y = fma(row.f_spring, ny, spring_y);
      spring_z = fma(row.f_spring, nz, spring_z);
      damp_x = fma(row.f_damp, nx, damp_x);
      damp_y = fma(row.f_damp, ny, damp_y);
      damp_z = fma(row.f_damp, nz, damp_z);
      if constexpr (Cohesion::enabled) {
        coh_x = fma(row.f_coh, nx, coh_x);
        coh_y = fma(row.f_coh, ny, coh_y);
        coh_z = fma(row.f_coh, nz, coh_z);
      }
      tan_x = tan_x + ft0;
      tan_y = tan_y + ft1;
      tan_z = tan_z + ft2;
      nftx = nftx + fma(ny, ft2, -(nz * ft1));
      nfty = nfty + fma(nz, ft0, -(nx * ft2));
      nftz = nftz + fma(nx, ft1, -(ny * ft0));
      if constexpr (kMeasure) e_tangential += row.counted ? tangential.energy(u0, u1, u2) : V{};
      if constexpr (kVirial) add_virial(row, fn, ft0, ft1, ft2);
    }

    // Per grain: gravity, force and torque, the energy terms and the kick;
    // frozen grains get no force, torque or displacement.
    const double* __restrict pmass = g.mass.data();
    const M live = live_lanes(i0, valid);
    const V mi = kUniform ? mass_alone_ : lanes(pmass, i0, valid, 1.0);
    const V radius = kUniform ? ri : lanes(prad, i0, valid, 1.0);
    const Inertia in = kUniform ? uniform_inertia_ : Inertia(mi, radius, dt);
    const V gx = live ? mi * req_.gravity[0] : V{}, gy = live ? mi * req_.gravity[1] : V{},
            gz = live ? mi * req_.gravity[2] : V{};
    const auto pair_force = [](V spring, V damp, V coh, V tan) {
      return (Cohesion::enabled ? spring + damp + coh : spring + damp) + tan;
    };
    const V fx = pair_force(spring_x, damp_x, coh_x, tan_x) + gx, fy = pair_force(spring_y, damp_y, coh_y, tan_y) + gy,
            fz = pair_force(spring_z, damp_z, coh_z, tan_z) + gz;
    const V tx = nftx * -radius, ty = nfty * -radius, tz = nftz * -radius;
    if constexpr (!kFused) {  // else the next opening kick is taken here and nothing reads them
      put3(g.fx, g.fy, g.fz, i0, valid, fx, fy, fz);
      put3(g.tx, g.ty, g.tz, i0, valid, tx, ty, tz);
    }
    // Energy budget: work over the trapezoid halves that meet at this
    // evaluation, 1/2 F_k . (dx_{k-1} + dx_k) with dx_k = dt v_{k+1/2};
    // before the first step only the half ahead counts, and v is v_0.
    const bool setup = !req_.advance_history;
    const V vx = live ? vxi : V{}, vy = live ? vyi : V{}, vz = live ? vzi : V{};
    const V wx = live ? wxi : V{}, wy = live ? wyi : V{}, wz = live ? wzi : V{};
    const V inv_m = in.inv_m, inv_i = in.inv_i;
    const double half = setup ? 0.5 : 1.0;
    const V cm = 0.5 * dt * dt * inv_m, ci = 0.5 * dt * dt * inv_i;
    // In explicit FMAs: as written, GCC contracts them differently in the
    // fused step's kernel and the plain one, and the works differed by an
    // ulp between a run and its restart (which ends on a plain step).
    using simd8::fma;
    const V sdx = half * fma(cm, fx, dt * vx), sdy = half * fma(cm, fy, dt * vy), sdz = half * fma(cm, fz, dt * vz);
    const V sax = half * fma(ci, tx, dt * wx), say = half * fma(ci, ty, dt * wy), saz = half * fma(ci, tz, dt * wz);
    const V work_gravity = fma(gz, sdz, fma(gy, sdy, gx * sdx));
    // Each part's work, (sum of F_part,ij over the rows) . s_i.
    const auto dot_s = [&](V ax, V ay, V az) { return fma(az, sdz, fma(ay, sdy, ax * sdx)); };
    const V work_spring = dot_s(spring_x, spring_y, spring_z), work_damp = dot_s(damp_x, damp_y, damp_z);
    const V work_coh = Cohesion::enabled ? dot_s(coh_x, coh_y, coh_z) : V{};
    const V work_tan = fma(tz, saz, fma(ty, say, fma(tx, sax, dot_s(tan_x, tan_y, tan_z))));
    // The budget's pending half and telescoping term describe the state
    // after this evaluation; with drift_next only a measuring step's row
    // reads that state (checkpoints refuse to), and the next evaluation's
    // take their place: otherwise left at 0 (kernel_ab: 1.00 to 1.02).
    V pending{}, telescoping{};
    if constexpr (!kFused || kMeasure) {
      const double next = setup ? 0.5 : 1.0;  // pending half: 1/2 F . dt (v + c dt F / m)
      const V nm = next * dt * dt * inv_m, ni = next * dt * dt * inv_i;
      pending = 0.5 * (fx * (dt * vx + nm * fx) + fy * (dt * vy + nm * fy) + fz * (dt * vz + nm * fz)) +
                0.5 * (tx * (dt * wx + ni * tx) + ty * (dt * wy + ni * ty) + tz * (dt * wz + ni * tz));
      telescoping = 0.125 * dt * dt * (inv_m * (fx * fx + fy * fy + fz * fz) + inv_i * (tx * tx + ty * ty + tz * tz));
    }
    // The closing half kick of velocity Verlet: here in the fused step;
    // any other evaluation kicks the store once every group is done
    // (kick_store: the partners' v and w are read from it).
    if constexpr (kFused) {
      const V kick_m = in.kick_m, kick_i = in.kick_i;
      V nvx, nvy, nvz, nwx, nwy, nwz;
      closing_kick(live, in, fx, fy, fz, tx, ty, tz, vxi, vyi, vzi, wxi, wyi, wzi, nvx, nvy, nvz, nwx, nwy, nwz);
      if constexpr (kMeasure) {  // this step's state, as a plain evaluation and kick_store leave it
        put3(g.x, g.y, g.z, i0, valid, xi, yi, zi);
        put3(g.vx, g.vy, g.vz, i0, valid, nvx, nvy, nvz);
        put3(g.wx, g.wy, g.wz, i0, valid, nwx, nwy, nwz);
      }
      {  // kick_and_drift() of the next step, bit for bit (explicit FMAs in both)
        const V step = simd8::broadcast(dt);
        nvx = live ? fma(kick_m, fx, nvx) : nvx;
        nvy = live ? fma(kick_m, fy, nvy) : nvy;
        nvz = live ? fma(kick_m, fz, nvz) : nvz;
        nwx = live ? fma(kick_i, tx, nwx) : nwx;
        nwy = live ? fma(kick_i, ty, nwy) : nwy;
        nwz = live ? fma(kick_i, tz, nwz) : nwz;
        const V x1 = live ? fma(step, nvx, xi) : xi, y1 = live ? fma(step, nvy, yi) : yi,
                z1 = live ? fma(step, nvz, zi) : zi;
        put_records(out.pos, i0 - out.first, valid, x1, y1, z1);
        put_records(out.vel, i0 - out.first, valid, nvx, nvy, nvz);
        put_records(out.rot, i0 - out.first, valid, nwx, nwy, nwz);
        const BuildReference& built = rec_.built[G];
        const V dx = x1 - simd8::load(built.x), dy = y1 - simd8::load(built.y), dz = z1 - simd8::load(built.z);
        if (simd8::any(beyond_skin(dx, dy, dz, req_.skin))) t.beyond_skin = true;
        const V mx = x1 - xi, my = y1 - yi, mz = z1 - zi;  // exact: x1 and xi are close
        t.max_drift_sq = simd8::max(t.max_drift_sq, mx * mx + my * my + mz * mz);
        flow_offsets(built, dx, dy, dz, mx, my, mz, t);
      }
    }
    if constexpr (kVirial) {
      double* virial = req_.virial->data();
      const std::size_t first = req_.virial_first, last = req_.virial_grains > 0 ? first + req_.virial_grains : n;
      for (std::size_t l = 0; l < valid; ++l) {
        const std::size_t i = i0 + l;
        if (i < first || i >= last) continue;
        for (int c = 0; c < 9; ++c) virial[9 * (i - first) + c] = vir[c][l];
      }
    }
    // Lanes past the end hold zeros throughout (no slots, no velocity).
    t.work_gravity += work_gravity;
    t.work_spring += work_spring;
    t.work_damp += work_damp;
    t.work_coh += work_coh;
    t.work_tan += work_tan;
    t.pending += pending;
    t.telescoping += telescoping;
    t.max_overlap = simd8::max(t.max_overlap, max_overlap);
    if constexpr (kMeasure) {
      t.e_spring += e_spring;
      t.e_tangential += e_tangential;
      t.e_cohesion += e_cohesion;
      t.contacts += contacts;
    }
  }

  GrainStore& g_;
  NeighbourList& list_;
  const Box& box_;
  const ForceRequest& req_;
  ForceScratch& scratch_;
  GrainRecords& rec_;
  laws::NormalHooke normal_;
  laws::TangentialHistory<kDamped> tangential_;
  Cohesion cohesion_{};
  double reach_;
  double uniform_radius_;
  double shift_cv_ = 0.0, shift_ca_ = 0.0, step_ca_ = 0.0;  // with drift_next: FlowReference's cv and ca
  V mass_alone_, mass_pair_;  // kUniform: the effective mass against a frozen grain and a mobile one
  Inertia uniform_inertia_;   // kUniform
};

// with_flags(f, b1, b2, ...) calls f(std::bool_constant<b1>{}, std::bool_constant<b2>{}, ...).
template <class F>
EnergyTally with_flags(F&& f) {
  return f();
}
template <class F, class... Bools>
EnergyTally with_flags(F&& f, bool first, Bools... rest) {
  if (first) return with_flags([&](auto... tail) { return f(std::true_type{}, tail...); }, rest...);
  return with_flags([&](auto... tail) { return f(std::false_type{}, tail...); }, rest...);
}

}  // namespace

EnergyTally compute_forces(GrainStore& grains, NeighbourList& list, const Box& box, const ContactParams& p,
                           const ForceRequest& request) {
  if (request.virial_grains > 0) {
    if (!request.virial || request.advance_history || request.kick || request.drift_next ||
        request.virial_first + request.virial_grains > grains.size())
      throw std::logic_error("compute_forces: a virial of some grains only is for a state already evaluated before the first step");
  }
  if (request.virial) request.virial->assign(9 * (request.virial_grains > 0 ? request.virial_grains : grains.size()), 0.0);
  const Laws laws_in{{p.kn, p.gamma_n},
                     {p.cohesion_A, 1.0 / (p.cohesion_ell * p.cohesion_ell), -p.cohesion_ell * p.cohesion_cutoff},
                     p.kt,
                     p.gamma_t,
                     p.mu,
                     p.cohesion_reach()};
  // Kernels are specialised so that a scene without cohesion, tangential
  // damping or size dispersion runs code that does not evaluate them at all.
  ForceScratch& scratch = force_scratch();
  if (request.drift_next) {
    if (request.virial || !request.advance_history || !request.kick || !request.records)
      throw std::logic_error(
          "compute_forces: drift_next with a virial, no kick, no history step or no records to leave the state in");
    return with_flags(
        [&](auto cohesive, auto damped, auto measure, auto uniform) {
          using Cohesion = std::conditional_t<decltype(cohesive)::value, laws::GaussianCohesion, laws::NoCohesion>;
          return Kernel<Cohesion, decltype(damped)::value, decltype(measure)::value, false, decltype(uniform)::value,
                        true, true>(grains, list, box, laws_in, request, scratch)
              .run();
        },
        p.has_cohesion(), p.has_tangential_damping(), request.measure, list.one_kind());
  }
  return with_flags(
      [&](auto cohesive, auto damped, auto measure, auto virial, auto uniform, auto advance) {
        using Cohesion = std::conditional_t<decltype(cohesive)::value, laws::GaussianCohesion, laws::NoCohesion>;
        return Kernel<Cohesion, decltype(damped)::value, decltype(measure)::value, decltype(virial)::value,
                      decltype(uniform)::value, decltype(advance)::value, false>(grains, list, box, laws_in, request,
                                                                                  scratch)
            .run();
      },
      p.has_cohesion(), p.has_tangential_damping(), request.measure, request.virial != nullptr,
      list.one_kind(), request.advance_history);
}

namespace {
std::size_t in_place_from = kRecordsInPlaceFrom;
}

std::size_t records_in_place_from() { return in_place_from; }
void set_records_in_place_from(std::size_t grains) { in_place_from = grains; }

void release_force_buffers() {
  ForceScratch& s = force_scratch();
  s.records.release();
  std::vector<std::vector<ContactRow>>().swap(s.rows);  // (sized to the deepest group of the list they served)
  std::vector<NextRecords>().swap(s.next);
  huge_pages::return_memory();  // else the freed buffers stay resident in huge pages partly in use
}

bool block_times_on() {
  static const bool on = std::getenv("PLUGFLOW_BLOCK_TIMES") != nullptr;
  return on;
}

std::string block_times_table() {
  const BlockTimes& t = force_scratch().times;
  std::string out = "# block times: " + std::to_string(t.calls) + " evaluations of " + std::to_string(t.seconds.size()) +
                    " blocks of " + std::to_string(kBlockGroups * kGroupSize) + " grains\n# block  us_per_call  thread  stolen_%\n";
  char line[96];
  for (std::size_t b = 0; b < t.seconds.size(); ++b) {
    const double calls = t.calls > 0 ? static_cast<double>(t.calls) : 1.0;
    std::snprintf(line, sizeof line, "%zu %.3f %d %.1f\n", b, 1e6 * t.seconds[b] / calls, t.thread[b],
                  100.0 * t.stolen[b] / calls);
    out += line;
  }
  return out;
}

std::size_t force_buffer_bytes() {
  ForceScratch& s = force_scratch();
  std::size_t bytes = 0;
  bytes += s.records.bytes();
  for (const std::vector<ContactRow>& r : s.rows) bytes += r.capacity() * sizeof(ContactRow);
  for (const NextRecords& r : s.next) bytes += r.bytes();
  return bytes;
}

}  // namespace plugflow

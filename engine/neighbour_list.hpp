#pragma once
// Cell list plus Verlet list with a skin, laid out for the force kernel
// (see NeighbourList).
#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <vector>

#include "engine/box.hpp"
#include "engine/contact_history.hpp"
#include "engine/flow_reference.hpp"
#include "engine/grain_store.hpp"
#include "engine/history_pool.hpp"

namespace plugflow {

// Uniform cells in x and y (periodic) and z (clamped to the occupied range).
struct CellGrid {
  int nx = 1, ny = 1, nz = 1;
  double size_x = 1, size_y = 1, size_z = 1, z_min = 0;
  std::vector<std::uint32_t> cell_start;    // CSR over cells, size nx*ny*nz + 1
  std::vector<std::uint32_t> grain_of_slot;  // grains, grouped by cell
  // Their positions and radii in slot order, and 8 more (zeros) at the end:
  // a search reads a row of cells as whole vectors (NeighbourList::search).
  AlignedVector<double> slot_x, slot_y, slot_z, slot_r;

  void build(const GrainStore& grains, const Box& box, double min_cell_size);
  int cell_of(double x, double y, double z) const;
  // Distinct cells adjacent to (and including) cell (cx, cy, cz).
  int neighbour_cells(int cx, int cy, int cz, int out[27]) const;
};

// The list is one view, in groups of kGroupSize consecutive store indices (the
// force kernel's lanes): slot k of grain i (k < count[i]) is
//   slot(i, k) = group_offset[i / kGroupSize] + k * kGroupSize + i % kGroupSize,
// so that the k-th neighbours of the 8 grains of a group are 8 consecutive
// slots. A group is as deep as its deepest grain; the rest are padding
// (count says which are real). Each grain lists all its neighbours, mobile
// and frozen, smallest gap first at the build (the distance beyond
// touching, r_ij - R_i - R_j; ties by distance, then id; with one radius:
// nearest first): a grain sums its pair forces in this order, which
// depends neither on the storage order nor on the thread count, and the
// slots that touch come first, whatever the partners' sizes. Frozen
// grains list nothing.
// Each mobile-mobile pair has two slots, one per grain, each holding the
// pair's tangential history oriented from its own grain; the kernel keeps
// them exact negatives of each other (force_loop.cpp). The contact's begin
// step and height live on one of them, the pair's representative: the
// grain with the smaller id, or the mobile one against a frozen grain.
inline constexpr std::size_t kGroupSize = 8;

class NeighbourList {
 public:
  std::vector<std::size_t> group_offset;   // per group, and one past the last
  AlignedVector<std::uint32_t> count;        // per grain: its real slots
  AlignedVector<std::uint32_t> neighbour;    // per slot: the partner's store index (padding: 0)
  AlignedVector<double> meff;                // per slot: effective mass (the mobile grain's if one is frozen); empty for one kind of grain
  AlignedVector<std::uint8_t> flags;         // per slot: kSpeaks | kEngaged | kPartnerFrozen | kHeld
  static constexpr std::uint8_t kSpeaks = 1;         // the pair's representative
  static constexpr std::uint8_t kEngaged = 2;        // in contact (on representatives)
  static constexpr std::uint8_t kPartnerFrozen = 4;
  static constexpr std::uint8_t kHeld = 8;           // u may be nonzero (touched at the last evaluation)
  static constexpr std::uint64_t kHeldInEveryByte = 0x0101010101010101ull * kHeld;  // a row's 8 flag bytes at once
  // The tangential history u of each slot, oriented from the slot's grain,
  // by rows (the slots r * kGroupSize .. r * kGroupSize + 7): row r's
  // block in history_blocks, HistoryPool::kZero (u = 0 in every lane)
  // unless some lane of the row has kHeld.
  AlignedVector<std::uint32_t> history_row;
  HistoryPool history_blocks;
  std::array<double, 3> history_of(std::size_t s) const {
    const HistoryBlock& b = history_blocks.block(history_row[s / kGroupSize]);
    const std::size_t lane = s % kGroupSize;
    return {b.u[0][lane], b.u[1][lane], b.u[2][lane]};
  }
  // The history's blocks back in row order (HistoryPool::compact), and
  // the blocks of rows where no lane holds any more given up: rows take
  // their blocks one by one as they begin to hold, from runs of blocks per
  // thread, so that over a list's life the history of neighbouring rows
  // scatters (bench/README.md, session 15). Simulation::advance calls it
  // every kCompactEvery steps, and reorder() and restore_order() after their moves.
  void compact_history();
  static constexpr std::int64_t kCompactEvery = 64;
  // Some lane of row r (slots r * kGroupSize .. + 7) has kHeld.
  bool row_holds(std::size_t r) const {
    std::uint64_t row_flags;
    std::memcpy(&row_flags, flags.data() + r * kGroupSize, sizeof row_flags);
    return (row_flags & kHeldInEveryByte) != 0;
  }
  // Slot s's u and its kHeld flag as a build sets them (a nonzero u is
  // held); by one thread, between evaluations (tests and tools).
  void set_history(std::size_t s, double ux, double uy, double uz);
  // Per slot, on representatives, read and written only when a contact
  // begins or ends: -1 not in contact. Kept only with track_begins (the
  // contact log needs them; 16 B per slot otherwise spent for nothing).
  std::vector<std::int64_t> begin_step;
  std::vector<double> begin_height;
  bool track_begins = true;  // set before build(); Simulation: settings.log_contacts


  // reach: largest separation beyond touching at which a pair interacts.
  // `history` (the contacts the list carries over) is taken by value and
  // freed as soon as its values are in the slots, before the build sizes
  // anything more: at 56 B per contact it is the build's largest transient
  // (std::move it in; bench/README.md, session 28).
  void build(const GrainStore& grains, const Box& box, double reach, double skin,
             ContactTable history);
  // The same, after putting the grains in lane-balance order: the kernel
  // runs a group of 8 grains as deep as its grain with the most slots, and
  // its full contact arithmetic as far as its grain whose slots in reach
  // (touching, or in the cohesive well) go furthest, so each window of
  // balance_window(grains, box) consecutive store indices (a thin layer
  // after cell_sort_order) is sorted by neighbours in reach, then listed
  // ones, most first (ties keep their order; GrainStore::permute). One
  // neighbour search serves both.
  void build_balanced(GrainStore& grains, const Box& box, double reach, double skin,
                      ContactTable history);
  // The windows hold the grains of a layer about kBalanceLayer mean
  // diameters thick across the base (at a volume fraction of 0.6), as the
  // nearest power of two from kMinBalanceWindow to kMaxBalanceWindow. The
  // sort scatters a window's heights, and a grain's partners reach about a
  // diameter up and down, so a window thicker than that makes every group
  // read the whole of the windows on either side, where the threads' shares
  // meet as well: on the demo's 10 x 10 base windows of 256 grains are 2.3
  // d thick, and windows of 64 (0.58 d) made whole runs 0.85 to 0.92 times
  // as long on 2 threads and 0.92 to 0.98 on 1 (bench/README.md, session
  // 34). On bases of 20 x 20 d and more the window is kMaxBalanceWindow
  // (0.6 d or thinner), as it always was: windows of 32 to 128 grains made
  // the 40 x 30 slab 1.22 to 1.28 times slower (session 30). Depends only
  // on the box and the grains' sizes, so a restart lays the store out the
  // same.
  static constexpr std::size_t kMinBalanceWindow = 32, kMaxBalanceWindow = 256;
  static constexpr double kBalanceLayer = 0.6;
  static std::size_t balance_window(const GrainStore& grains, const Box& box);
  // Puts each grain's slots smallest gap first now, as a build would
  // order them, without searching for new neighbours: a list that
  // lives long (FlowReference) keeps its touching slots in its first rows.
  // The positions are the store's, or, given `pos3`, the fused step's
  // records (x y z per grain, GrainRecords::pos3), which hold the state
  // the store is behind: so a reorder between fused steps neither writes
  // the state back to the store nor packs it again.
  void reorder(const GrainStore& grains, const Box& box, const double* pos3 = nullptr);
  // Each grain's partners in slot order, grain after grain, if the list was
  // reordered since its build (else empty: the build's order); and, on a
  // list built from the same positions, that order again (a restart).
  std::vector<std::uint32_t> slot_order() const;
  void restore_order(const std::vector<std::uint32_t>& order);
  // The same order, one partner at a time (a checkpoint streams it to its
  // file: 4 B per slot), and whether there is one.
  bool reordered() const { return reordered_; }
  template <class F>
  void for_each_in_slot_order(F&& f) const {
    for (std::size_t i = 0; i < count.size(); ++i)
      for (std::size_t k = 0; k < count[i]; ++k) f(neighbour[slot(i, k)]);
  }
  // The cell size of the list's grid (and of cell_sort_order): the largest
  // diameter plus the reach and the skin.
  static double cell_size(const GrainStore& grains, double reach, double skin);
  // The contacts currently held, once per pair, u oriented from the smaller id.
  ContactTable extract_history(const GrainStore& grains) const;
  // The same records in store order: all at once, or one at a time (a
  // checkpoint streams them to its file without a table: 56 B per
  // contact), and their number.
  ContactRecords held_records(const GrainStore& grains) const;
  template <class F>
  void for_each_held(const GrainStore& grains, F&& f) const;
  template <class F>  // those of grains first .. last - 1
  void for_each_held(const GrainStore& grains, std::size_t first, std::size_t last, F&& f) const;
  std::size_t held_count() const { return held_count(0, count.size()); }
  std::size_t held_count(std::size_t first, std::size_t last) const;  // of grains first .. last - 1

  // Which groups read each group's grains in an evaluation: per group G,
  // the first and the last group with a grain that lists one of G's
  // (G itself included; frozen grains list nothing but are read), and
  // the furthest any reader is ahead of the group it reads (the fused
  // step writes its next records over the current ones once every reader
  // of a block is done: NextRecords, force_loop.cpp). A build clears them;
  // the kernel finds them when it first needs them (empty: not found).
  AlignedVector<std::uint32_t> reader_first, reader_last;
  std::size_t readers_ahead = 0;  // the largest reader_last[G] - G
  void find_readers();

  // The force kernel's blocks (kBlockGroups groups, its unit of work and
  // of its tallies) whose grains each block's grains list, the block
  // itself among them if it lists one of its own: those of block b are
  // partner_blocks[partner_blocks_begin[b] .. partner_blocks_begin[b + 1]).
  // A pair's gap shrinks by at most the drifts of its two grains, so a
  // block's rows need only its own largest drift and its partner blocks'
  // (travel, below). A build clears them; the kernel finds them when it
  // first needs them (empty: not found).
  static constexpr std::size_t kBlockGroups = 32;
  std::size_t blocks() const { return (groups() + kBlockGroups - 1) / kBlockGroups; }
  std::vector<std::uint32_t> partner_blocks_begin, partner_blocks;
  // Per block b, one past the largest store index that b or a block
  // before it lists: the front of the window of records a thread reads
  // as it runs its blocks in order. Those between the fronts of b - 1 and
  // b are first read in a step by block b, as partners (gathers, which no
  // hardware prefetcher foresees), so the kernel prefetches them while b
  // runs (bench/README.md, session 33). Found with the partner blocks.
  std::vector<std::uint32_t> window_front;
  void find_partner_blocks();

  std::int64_t builds() const { return builds_; }
  void set_builds(std::int64_t n) { builds_ = n; }
  std::size_t groups() const { return group_offset.empty() ? 0 : group_offset.size() - 1; }
  std::size_t depth(std::size_t group) const { return (group_offset[group + 1] - group_offset[group]) / kGroupSize; }
  std::size_t max_depth() const { return max_depth_; }  // of the deepest group
  std::size_t slot(std::size_t i, std::size_t k) const {
    return group_offset[i / kGroupSize] + k * kGroupSize + i % kGroupSize;
  }
  std::size_t slot_count() const;  // real slots (each mobile pair twice)
  std::size_t padded_slot_count() const { return neighbour.size(); }
  // The radius every grain has, or 0 if they differ (at the last build).
  double uniform_radius() const { return uniform_radius_; }
  // The mass every grain has, or 0 if they differ (at the last build).
  double uniform_mass() const { return uniform_mass_; }
  // One kind of grain (one radius and one mass): the kernel then has meff,
  // 1/m and 1/I as constants and the list keeps no per-slot meff.
  bool one_kind() const { return uniform_radius_ > 0.0 && uniform_mass_ > 0.0; }
  double min_radius() const { return min_radius_; }

 private:
  // The one neighbour search of a build: each grain's partners within
  // reach + skin (store indices at the search, in cell order), in pieces of
  // kSearchPiece grains.
  struct Found {
    static constexpr std::size_t kSearchPiece = 256;
    std::vector<AlignedVector<std::uint32_t>> partners;  // per thread: the pieces it searched, one after another
    std::vector<std::uint32_t> thread_of;                // per piece: whose partners hold it
    std::vector<std::uint32_t> first;                    // per grain: where its partners start there
    const std::uint32_t* of(std::size_t i) const {
      return partners[thread_of[i / kSearchPiece]].data() + first[i];
    }
  };
  // The slot arrays of the list before a build: dead once its history is in
  // the build's table, and freed before the search so that the new list
  // takes their memory.
  void free_slots();
  // count (and, if asked, the neighbours in reach: touching, or in the
  // cohesive well) per grain, and the partners found.
  void search(const GrainStore& grains, const Box& box, const CellGrid& grid, double reach, double skin,
              std::vector<std::uint32_t>* in_reach, Found& found);
  // old_of[i]: grain i's store index at the search (empty: the same);
  // new_of: the inverse. Frees `found` once the partners are in, and
  // `history` once its values are.
  void lay_out_and_fill(const GrainStore& grains, const Box& box, Found& found,
                        const std::vector<std::size_t>& old_of, const std::vector<std::uint32_t>& new_of,
                        ContactTable& history);

  // Grain i's slot k takes what its slot from[k] held, in every per-slot
  // field but the history (reorder, restore_order); `u` holds the
  // history of grain i's group by rows, u[3 * k + c] the lanes of row k's
  // component c (GroupHistory).
  void permute_slots(std::size_t i, const std::uint32_t* from, double (*u)[kGroupSize]);
  // Group G's history, row by row, to and from a buffer of 3 * depth(G)
  // rows of 8 lanes; put() gives the group's rows blocks where some lane
  // has kHeld (the rows' own first) and takes them where none has.
  void get_group_history(std::size_t G, double (*u)[kGroupSize]) const;
  void put_group_history(std::size_t G, const double (*u)[kGroupSize], int thread);

  // Slot s holds a contact: the pair's representative, engaged.
  bool holds(std::size_t s) const { return (flags[s] & kSpeaks) && (flags[s] & kEngaged); }

  std::int64_t builds_ = 0;
  std::size_t slots_before_ = 0;  // padded slots of the list a build replaces (free_slots)
  bool reordered_ = false;  // since the build
  double uniform_radius_ = 0.0;
  double uniform_mass_ = 0.0;
  double min_radius_ = 0.0;
  std::size_t max_depth_ = 0;

 public:
  // Rows the force kernel need not look at (ForceRequest::moved):
  // travel[b] bounds how much the separation of any pair listed by a grain
  // of block b has shrunk since the rows' clearances were taken (per drift
  // the kernel took, the lesser of the largest drift of a grain of b plus
  // that of its partner blocks, and FlowReference's bound against the mean
  // flow from the same two blocks' offsets, summed; twice the largest
  // drift of any grain after a step that is not fused); row r (the slots
  // r * kGroupSize .. r * kGroupSize + 7, the k-th of 8 grains, of block b)
  // can have no lane touching or in reach, nor history, while travel[b] <
  // clear_until[r]: its last look found every lane's gap beyond the reach
  // larger than clear_until[r] minus travel[b] then. A build and an
  // evaluation after unknown motion forget them all.
  AlignedVector<double> clear_until;  // per row
  AlignedVector<double> travel;       // per block
  // The mean flow the list's validity and its rows' clearances are
  // measured against (FlowReference): V = 0 after a build, until the
  // caller fits it (Simulation::rebuild) or restores it (a restart).
  FlowReference flow;
  void forget_clearances() {
    clear_until.assign(neighbour.size() / kGroupSize, -1.0);
    travel.assign(blocks(), 0.0);
  }
};

template <class F>
void NeighbourList::for_each_held(const GrainStore& grains, F&& f) const {
  for_each_held(grains, 0, count.size(), f);
}

template <class F>
void NeighbourList::for_each_held(const GrainStore& grains, std::size_t first, std::size_t last, F&& f) const {
  for (std::size_t i = first; i < last; ++i) {
    for (std::size_t k = 0; k < count[i]; ++k) {
      const std::size_t s = slot(i, k);
      if (!holds(s)) continue;
      const std::uint32_t j = neighbour[s];
      const double sign = grains.id[i] < grains.id[j] ? 1.0 : -1.0;  // to the smaller id's orientation
      ContactRecord r;
      r.id_a = std::min(grains.id[i], grains.id[j]);
      r.id_b = std::max(grains.id[i], grains.id[j]);
      const std::array<double, 3> u = history_of(s);
      r.ux = sign * u[0];
      r.uy = sign * u[1];
      r.uz = sign * u[2];
      r.begin_step = track_begins ? begin_step[s] : -1;  // -1: in contact since an untracked step
      r.begin_height = track_begins ? begin_height[s] : 0.0;
      f(r);
    }
  }
}

// The store's order: frozen grains first, then mobile grains by cell, ties
// by id. The cells are the list's grid cut into kSortSlicesPerCell slices
// by height: slices first, then y, then x. So a block of 256 consecutive
// grains (a thread's unit of work, and up to a lane-balance window) is a thin
// layer of the pile across the whole base (0.2 to 0.6 d on the benches'
// chutes), the groups that follow each other read nearly the same
// partners, and the threads' contiguous shares meet at one plane. With
// the grid's own cells (one slice each) a block is a strip of a layer as
// thick as the reach; whole runs took 1.03 to 1.34 times as long (chutes of
// 5000 to 125000 grains, 1 and 2 threads), mostly in the passes that gather
// the partners' records (bench/README.md, session 30). The results do not
// depend on the order (force_loop.hpp).
inline constexpr std::uint64_t kSortSlicesPerCell = 32;
std::vector<std::size_t> cell_sort_order(const GrainStore& grains, const Box& box, double cell_size);

}  // namespace plugflow

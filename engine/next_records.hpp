#pragma once
// Where the fused step's next records of a block of grains wait until no
// group reads the block's current records any more, so that the step
// writes them over the current ones in place (GrainRecords holds one copy
// of the records, not two: 72 B per grain less, and on the 125000-grain
// slab 72 B per grain-step less from memory, the next records' lines no
// longer read for ownership; bench/README.md, session 17).
//
// A block's current records are read by the groups that list its grains
// (NeighbourList::reader_first, reader_last: in cell order, a layer of
// cells or so either side). Each thread runs its share of the blocks in
// order, up from its first (Sweep), and has its own NextRecords:
//   - the blocks it runs in its share's order wait in a ring of slots;
//     after each, those whose readers all lie between the share's start and
//     this block (all run already, by this thread) are written
//     (done_in_order). A block read from before its share's start waits to
//     the end (held), and so does a ring slot's block when the slot is
//     wanted again before it could go;
//   - the blocks it takes from another thread's share are held (only as
//     many as it has slots for: can_hold);
//   - a held block is written as soon as every block that reads it is
//     done, by the blocks' done marks: looked at between blocks
//     (write_read_held), and once the thread has no more blocks to run,
//     waited for (write_when_read).
// Which thread writes a block, and when, never changes what it writes.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <new>
#include <vector>

#include <immintrin.h>

#include "engine/simd8.hpp"

namespace plugflow {

// A thread's share of the blocks [first, last), run up from first.
// (Running the first of two shares down, so that both start where they
// meet, was slower: bench/README.md, session 17.)
struct Sweep {
  std::size_t first = 0, last = 0;
  // Block b's readers [readers_first, readers_last] are all in the part of
  // the share up to and including b.
  bool all_run(std::size_t b, std::size_t readers_first, std::size_t readers_last) const {
    return readers_first >= first && readers_last <= b;
  }
  // Some reader lies before the share's start: a block that cannot be
  // written until the end.
  bool read_from_before(std::size_t readers_first) const { return readers_first < first; }
};

class alignas(64) NextRecords {  // per thread, side by side in a vector: a line of its own
 public:
  static constexpr std::size_t kNone = ~std::size_t{0};

  // Once per call, by the thread itself: `ring` slots (at least 1) for
  // blocks of `block_grains` grains, and as many again, and 8, for blocks
  // held to the end. Allocates only when they change.
  void prepare(std::size_t ring, std::size_t block_grains) {
    block_grains_ = block_grains;
    const std::size_t doubles = kParts * simd8::kRecord * block_grains;
    if (ring_.size() != ring || slot_doubles_ != doubles) {
      slot_doubles_ = doubles;
      ring_.assign(ring, Waiting{});
      held_.clear();
      held_slots_ = ring + 8;
      held_.reserve(held_slots_);
      // Ordinary pages, not the huge-page arena: the slots are few and
      // stay in the core's caches, and a block of the arena would make
      // whole 2 MiB pages resident around it.
      store_.reset(static_cast<double*>(std::aligned_alloc(64, (ring + held_slots_) * doubles * sizeof(double))));
      if (!store_) throw std::bad_alloc();
    }
    held_.clear();
  }
  // Whether a block taken from another thread's share can be held (else
  // the thread leaves it to its owner: memory stays bounded).
  bool can_hold() const { return held_.size() < held_slots_; }

  // The slot that block b's next records go to: pos at the slot, vel at
  // slot + part(), rot at slot + 2 part(), the block's record i at 3 i.
  // For a block of the thread's own share, run in its order, with its
  // readers' blocks [readers_first, readers_last]:
  double* in_order(std::size_t b, const Sweep& sweep, std::size_t readers_first, std::size_t readers_last) {
    if (sweep.read_from_before(readers_first)) return held(b, readers_first, readers_last);
    const std::size_t r = b % ring_.size();
    if (ring_[r].block != kNone) {  // still read: it waits to the end, in a slot of its own
      const Waiting w = ring_[r];
      double* keep = held(w.block, w.readers_first, w.readers_last);  // (first: the slots may move)
      std::copy(ring_slot(r), ring_slot(r) + slot_doubles_, keep);
    }
    ring_[r] = Waiting{b, readers_first, readers_last};
    return ring_slot(r);
  }
  // For a block that waits to the end: taken from another thread's share
  // (only if can_hold()), or read from before its share's start, or moved
  // from the ring. If the held slots are all taken (readers that reach
  // further than the ring is long), they grow: the slots move, so a slot
  // is valid until the next call of held() or in_order().
  double* held(std::size_t b, std::size_t readers_first, std::size_t readers_last) {
    if (!can_hold()) grow();
    held_.push_back(Waiting{b, readers_first, readers_last});
    return held_slot(held_.size() - 1);
  }
  std::size_t part() const { return simd8::kRecord * block_grains_; }

  // After block b, run in the share's order: write(c, slot) for each
  // block waiting in the ring that no block still to run reads.
  template <class Write>
  void done_in_order(const Sweep& sweep, std::size_t b, Write&& write) {
    for (std::size_t r = 0; r < ring_.size(); ++r) {
      Waiting& w = ring_[r];
      if (w.block == kNone || !sweep.all_run(b, w.readers_first, w.readers_last)) continue;
      write(w.block, ring_slot(r));
      w.block = kNone;
    }
  }
  // Between blocks: each held block whose readers read(first, last) says
  // are all done (by any thread) is written.
  template <class Read, class Write>
  void write_read_held(Read&& read, Write&& write) {
    std::size_t waiting = 0;
    for (std::size_t h = 0; h < held_.size(); ++h) write_if_read(held_[h], held_slot(h), read, write, waiting);
  }
  // Once the thread has no more blocks to run: each block that still
  // waits, as soon as read(first, last) says the blocks that read it are
  // all done (by any thread), spinning while none is.
  template <class Read, class Write>
  void write_when_read(Read&& read, Write&& write) {
    for (std::size_t waiting = 1; waiting > 0;) {
      waiting = 0;
      bool wrote = false;
      for (std::size_t r = 0; r < ring_.size(); ++r)
        wrote |= write_if_read(ring_[r], ring_slot(r), read, write, waiting);
      for (std::size_t h = 0; h < held_.size(); ++h)
        wrote |= write_if_read(held_[h], held_slot(h), read, write, waiting);
      if (waiting > 0 && !wrote) _mm_pause();
    }
    held_.clear();
  }

  std::size_t bytes() const {
    return (ring_.size() + held_slots_) * slot_doubles_ * sizeof(double);
  }

 private:
  static constexpr std::size_t kParts = 3;  // pos, vel, rot
  struct Waiting {
    std::size_t block = kNone, readers_first = 0, readers_last = 0;
  };
  template <class Read, class Write>
  static bool write_if_read(Waiting& w, const double* slot, Read& read, Write& write, std::size_t& waiting) {
    if (w.block == kNone) return false;
    if (!read(w.readers_first, w.readers_last)) {
      ++waiting;
      return false;
    }
    write(w.block, slot);
    w.block = kNone;
    return true;
  }
  std::size_t block_grains_ = 0, slot_doubles_ = 0, held_slots_ = 0;
  std::vector<Waiting> ring_;
  double* ring_slot(std::size_t r) { return store_.get() + r * slot_doubles_; }
  double* held_slot(std::size_t h) { return store_.get() + (ring_.size() + h) * slot_doubles_; }
  void grow() {
    const std::size_t slots = ring_.size() + 2 * held_slots_;
    double* more = static_cast<double*>(std::aligned_alloc(64, slots * slot_doubles_ * sizeof(double)));
    if (!more) throw std::bad_alloc();
    std::copy(store_.get(), store_.get() + (ring_.size() + held_.size()) * slot_doubles_, more);
    store_.reset(more);
    held_slots_ *= 2;
  }
  struct Free {
    void operator()(double* p) const { std::free(p); }
  };
  std::unique_ptr<double[], Free> store_;  // the ring's slots, then the held ones
  std::vector<Waiting> held_;              // the held blocks, in the slots after the ring's
};

}  // namespace plugflow

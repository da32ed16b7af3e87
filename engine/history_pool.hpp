#pragma once
// The tangential history of a neighbour list's slots, in blocks of one
// slot row (NeighbourList: the k-th slots of a group's 8 grains): u_x, u_y
// and u_z of its 8 lanes, 192 B. Only a row where some lane holds history
// (NeighbourList::kHeld) has a block of its own; every other row reads
// block 0, which is all zeros and never written. On the chutes fewer than
// half the rows hold history (bench/README.md, session 15: 3.3 of 7.8 per
// group), so the history takes less than half the 24 B per slot that
// arrays per slot took, and the kernel reads a row's history from one
// block rather than from three arrays.
//
// The force kernel takes blocks as rows begin to hold, and a reorder
// (NeighbourList::reorder) gives back those of rows that no longer do, on
// several threads at once, without locks and without allocating:
//   - take() pops the stack of free blocks (an atomic index), or else
//     takes the next block of the thread's own run of kChunk blocks never
//     used before (an atomic count for each new run);
//   - give() puts a block on the giving thread's own list;
//   - settle(), between parallel regions, moves those lists to the stack.
// A block given back is so never taken again in the same region, and the
// stack is only popped there. Which block a row gets depends on the
// threads' timing; the values in it do not, nor anything computed from
// them. The runs keep the blocks one thread takes together, and compact()
// (NeighbourList::compact_history, every 64 steps) puts them back in row
// order: blocks taken one by one from a common count, and left where they
// were taken, made the step 1.19 times slower on 2 threads
// (chute_20000), the runs alone 1.06, both 1.01 (bench/README.md,
// session 15).
//
// The blocks lie in address space for twice as many as there are rows
// (between two compactions a row takes at most one block in the kernel,
// which keeps it, and one in a reorder) and for the threads' runs, of
// which only the blocks ever taken are touched, so resident: the most ever
// in use at once plus those waiting on the stack and the runs' rest.
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace plugflow {

struct alignas(64) HistoryBlock {
  double u[3][8];  // u[c][lane]: component c of lane lane's u
};

class HistoryPool {
 public:
  static constexpr std::uint32_t kZero = 0;  // the block of rows without history

  HistoryPool() = default;
  HistoryPool(const HistoryPool& other);
  HistoryPool& operator=(const HistoryPool& other);
  HistoryPool(HistoryPool&& other) noexcept;
  HistoryPool& operator=(HistoryPool&& other) noexcept;
  ~HistoryPool();

  // Room for the blocks of `rows` rows, taken by up to `threads` threads
  // at once; every block is free again. The memory of the old room is
  // freed first.
  void reset(std::size_t rows, int threads);
  void release();  // frees everything

  const HistoryBlock& block(std::uint32_t b) const { return blocks_[b]; }
  HistoryBlock& block(std::uint32_t b) { return blocks_[b]; }
  HistoryBlock* blocks() { return blocks_; }  // for a loop that holds the base in a register

  // A block for a row that begins to hold history (its content is not
  // defined: the taker writes all of it), and back from a row that no
  // longer does. Both may be called by threads 0 .. threads - 1 at once.
  std::uint32_t take(int thread);
  void give(int thread, std::uint32_t b) { given_[static_cast<std::size_t>(thread)].push_back(b); }
  static constexpr std::uint32_t kChunk = 16;     // blocks per run (an even number: see take())
  static constexpr std::uint32_t kFirstFresh = 2;  // block 1 is padding, so block 0's lines pair with no row's
  // By one thread, between the regions that take and give: the blocks
  // given back can be taken again.
  void settle();
  // Moves the blocks that rows hold (row_block[r] != kZero) to
  // kFirstFresh, kFirstFresh + 1, ... in row order, rewriting row_block,
  // and forgets every free block: the history lies in row order again, as
  // a build lays it, however the rows took their blocks since. By one
  // thread, between regions; allocates nothing.
  void compact(std::uint32_t* row_block, std::size_t rows);
  // Grows the number of threads that may take and give (by one thread,
  // between regions; allocates only when the team is larger than before).
  // Threads past the first kMaxThreads take their blocks one at a time
  // from the common count (the address space holds runs for kMaxThreads).
  void ensure_threads(int threads);

  static constexpr int kMaxThreads = 256;
  std::size_t in_use() const;  // blocks held by rows
  std::size_t touched() const { return fresh_.load(std::memory_order_relaxed); }  // with blocks 0 and 1
  std::size_t capacity() const { return capacity_; }
  // Resident bytes: the touched blocks and the touched part of the free
  // stack and of the threads' lists.
  std::size_t bytes() const;

 private:
  void copy_from(const HistoryPool& other);

  HistoryBlock* blocks_ = nullptr;
  std::size_t capacity_ = 0;  // blocks, with block 0
  struct alignas(64) Run {  // a thread's run of fresh blocks, a cache line of its own
    std::uint32_t next = 0, end = 0;
  };
  // The counters the threads take from, each on a cache line of its own
  // (apart from blocks_, which every history access reads), and the
  // threads' lists of given blocks likewise (their ends move with each
  // give: side by side, two threads' gives passed one line to and fro).
  alignas(64) std::atomic<std::uint32_t> fresh_{kFirstFresh};
  alignas(64) std::atomic<std::int64_t> top_{0};  // free_[0 .. top_) can be taken
  std::vector<std::uint32_t> free_;   // reserved to capacity_: push and pop never allocate
  struct alignas(64) Given : std::vector<std::uint32_t> {};
  std::vector<Given> given_;          // per thread, reserved likewise
  std::vector<Run> runs_;             // per thread
  std::size_t free_high_ = 0;         // the most entries free_ and given_ ever held (for bytes())
  std::vector<std::uint32_t> owner_;  // compact(): the row of each block (reserved to capacity_)
};

}  // namespace plugflow

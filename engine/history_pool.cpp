#include "engine/history_pool.hpp"

#include <algorithm>
#include <cstring>
#include <new>

#include "engine/huge_page_arena.hpp"

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace plugflow {

HistoryPool::HistoryPool(const HistoryPool& other) { copy_from(other); }

HistoryPool& HistoryPool::operator=(const HistoryPool& other) {
  if (this != &other) copy_from(other);
  return *this;
}

HistoryPool::HistoryPool(HistoryPool&& other) noexcept
    : blocks_(other.blocks_),
      capacity_(other.capacity_),
      fresh_(other.fresh_.load(std::memory_order_relaxed)),
      top_(other.top_.load(std::memory_order_relaxed)),
      free_(std::move(other.free_)),
      given_(std::move(other.given_)),
      runs_(std::move(other.runs_)),
      free_high_(other.free_high_),
      owner_(std::move(other.owner_)) {
  other.blocks_ = nullptr;
  other.capacity_ = 0;
  other.fresh_ = kFirstFresh;
  other.top_ = 0;
}

HistoryPool& HistoryPool::operator=(HistoryPool&& other) noexcept {
  if (this == &other) return *this;
  release();
  blocks_ = other.blocks_;
  capacity_ = other.capacity_;
  fresh_ = other.fresh_.load(std::memory_order_relaxed);
  top_ = other.top_.load(std::memory_order_relaxed);
  free_ = std::move(other.free_);
  given_ = std::move(other.given_);
  runs_ = std::move(other.runs_);
  free_high_ = other.free_high_;
  owner_ = std::move(other.owner_);
  other.blocks_ = nullptr;
  other.capacity_ = 0;
  other.fresh_ = kFirstFresh;
  other.top_ = 0;
  return *this;
}

HistoryPool::~HistoryPool() { release(); }

void HistoryPool::release() {
  if (blocks_) huge_pages::release(blocks_, capacity_ * sizeof(HistoryBlock));
  blocks_ = nullptr;
  capacity_ = 0;
  fresh_ = kFirstFresh;
  top_ = 0;
  std::vector<std::uint32_t>().swap(free_);
  std::vector<Given>().swap(given_);
  std::vector<Run>().swap(runs_);
  std::vector<std::uint32_t>().swap(owner_);
  free_high_ = 0;
}

void HistoryPool::reset(std::size_t rows, int threads) {
  release();
  capacity_ = 2 * rows + kFirstFresh + std::size_t{kChunk} * kMaxThreads;
  blocks_ = static_cast<HistoryBlock*>(huge_pages::allocate(capacity_ * sizeof(HistoryBlock)));
  std::memset(blocks_, 0, kFirstFresh * sizeof(HistoryBlock));
  free_.reserve(capacity_);
  owner_.reserve(capacity_);
  ensure_threads(threads);
}

void HistoryPool::ensure_threads(int threads) {
  const std::size_t team = static_cast<std::size_t>(std::max(threads, 1));
  if (given_.size() >= team) return;
  given_.resize(team);
  for (std::vector<std::uint32_t>& g : given_) g.reserve(capacity_);
  runs_.resize(std::min<std::size_t>(team, kMaxThreads));
}

std::uint32_t HistoryPool::take(int thread) {
  if (top_.load(std::memory_order_relaxed) > 0) {
    const std::int64_t at = top_.fetch_sub(1, std::memory_order_relaxed) - 1;
    if (at >= 0) return free_[static_cast<std::size_t>(at)];
  }
  // The address space holds a block for every row twice over and a run for
  // every thread (see the header), so this cannot run past it. Runs start
  // at even blocks: 192 B is 3 cache lines, so a run's lines pair (as the
  // hardware prefetches them, 128 B at a time) with none of another run's.
  if (static_cast<std::size_t>(thread) >= runs_.size()) return fresh_.fetch_add(1, std::memory_order_relaxed);
  Run& run = runs_[static_cast<std::size_t>(thread)];
  if (run.next == run.end) {
    run.next = fresh_.fetch_add(kChunk, std::memory_order_relaxed);
    run.end = run.next + kChunk;
  }
  return run.next++;
}

void HistoryPool::settle() {
  std::int64_t top = std::max<std::int64_t>(top_.load(std::memory_order_relaxed), 0);
  free_.resize(static_cast<std::size_t>(top));  // within the reserve: no allocation
  for (std::vector<std::uint32_t>& g : given_) {
    free_.insert(free_.end(), g.begin(), g.end());
    g.clear();
  }
  top_.store(static_cast<std::int64_t>(free_.size()), std::memory_order_relaxed);
  free_high_ = std::max(free_high_, free_.size());
}

void HistoryPool::compact(std::uint32_t* row_block, std::size_t rows) {
  if (!blocks_) return;
  constexpr std::uint32_t kNoRow = ~std::uint32_t{0};
  const std::uint32_t end = fresh_.load(std::memory_order_relaxed);
  owner_.assign(end, kNoRow);  // within the reserve
  for (std::size_t r = 0; r < rows; ++r)
    if (row_block[r] != kZero) owner_[row_block[r]] = static_cast<std::uint32_t>(r);
  // Row after row, its block moved into the next place; that place's
  // block, if a later row holds it, goes where this row's was (a free
  // block's content is not kept: closing a hole, the common case, copies
  // one block instead of swapping two).
  std::uint32_t next = kFirstFresh;
  for (std::size_t r = 0; r < rows; ++r) {
    const std::uint32_t b = row_block[r];
    if (b == kZero) continue;
    if (b != next) {
      const std::uint32_t other = owner_[next];
      if (other != kNoRow) std::swap(blocks_[next], blocks_[b]);
      else blocks_[next] = blocks_[b];
      owner_[b] = other;
      if (other != kNoRow) row_block[other] = b;
      row_block[r] = next;
      owner_[next] = static_cast<std::uint32_t>(r);
    }
    ++next;
  }
  free_.clear();
  if (next % 2 != 0) free_.push_back(next++);  // runs start at even blocks (take()); this one is free
  fresh_.store(next, std::memory_order_relaxed);
  top_.store(static_cast<std::int64_t>(free_.size()), std::memory_order_relaxed);
  for (std::vector<std::uint32_t>& g : given_) g.clear();
  for (Run& run : runs_) run = Run{};
#if defined(__linux__)
  // The whole 2 MiB pages past the blocks in use go back to the system.
  constexpr std::uintptr_t kPage = std::uintptr_t{2} << 20;
  const auto lo = (reinterpret_cast<std::uintptr_t>(blocks_ + next) + kPage - 1) / kPage * kPage;
  const auto hi = reinterpret_cast<std::uintptr_t>(blocks_ + end) / kPage * kPage;
  if (lo < hi) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_DONTNEED);
#endif
}

std::size_t HistoryPool::in_use() const {
  std::size_t waiting = static_cast<std::size_t>(std::max<std::int64_t>(top_.load(std::memory_order_relaxed), 0));
  for (const std::vector<std::uint32_t>& g : given_) waiting += g.size();
  for (const Run& r : runs_) waiting += r.end - r.next;
  return touched() - kFirstFresh - waiting;
}

std::size_t HistoryPool::bytes() const {
  return blocks_ ? touched() * sizeof(HistoryBlock) + free_high_ * sizeof(std::uint32_t) : 0;
}

void HistoryPool::copy_from(const HistoryPool& other) {
  release();
  if (!other.blocks_) return;
  capacity_ = other.capacity_;
  blocks_ = static_cast<HistoryBlock*>(huge_pages::allocate(capacity_ * sizeof(HistoryBlock)));
  std::memcpy(blocks_, other.blocks_, other.touched() * sizeof(HistoryBlock));
  fresh_ = other.fresh_.load(std::memory_order_relaxed);
  free_.reserve(capacity_);
  free_ = other.free_;
  free_.resize(static_cast<std::size_t>(std::max<std::int64_t>(other.top_.load(std::memory_order_relaxed), 0)));
  top_ = static_cast<std::int64_t>(free_.size());
  ensure_threads(static_cast<int>(other.given_.size()));
  for (std::size_t t = 0; t < other.given_.size(); ++t) given_[t] = other.given_[t];
  runs_ = other.runs_;
  owner_.reserve(capacity_);
  free_high_ = other.free_high_;
}

}  // namespace plugflow

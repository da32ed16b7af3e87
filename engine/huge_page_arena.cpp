#include "engine/huge_page_arena.hpp"

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <iterator>
#include <map>
#include <mutex>
#include <set>
#include <new>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#define PLUGFLOW_HUGE_PAGES_AVAILABLE 1
#ifndef MADV_COLLAPSE
#define MADV_COLLAPSE 25  // Linux 6.1; older kernels refuse it
#endif
#else
#define PLUGFLOW_HUGE_PAGES_AVAILABLE 0
#endif

namespace plugflow::huge_pages {

namespace {

constexpr std::uintptr_t kPage = std::uintptr_t{2} << 20;    // a transparent huge page on x86-64
constexpr std::uintptr_t kSmallPage = 4096;
constexpr std::uintptr_t kChunk = std::uintptr_t{64} << 20;  // address space reserved at a time (or the block, if larger)

std::uintptr_t round_up(std::uintptr_t v, std::uintptr_t to) { return (v + to - 1) / to * to; }
std::uintptr_t round_down(std::uintptr_t v, std::uintptr_t to) { return v / to * to; }

bool on_by_default() {
  const char* v = std::getenv("PLUGFLOW_HUGE_PAGES");
  return v == nullptr || (std::strcmp(v, "off") != 0 && std::strcmp(v, "0") != 0);
}

struct Arena {
  std::mutex mutex;
  std::map<std::uintptr_t, std::uintptr_t> free;              // start -> end, disjoint and coalesced
  std::vector<std::pair<std::uintptr_t, std::uintptr_t>> chunks;  // start, end
  std::size_t reserved = 0, in_use = 0, allocations = 0;
  bool refused = false;  // mmap failed once: ordinary allocations from then on
  // Whether the kernel makes a range huge pages again on request
  // (MADV_COLLAPSE, Linux 6.1): then return_memory() may give back the free
  // parts of huge pages in use (which splits them), and a block later
  // taken there collapses them again. -1: not known yet (no chunk).
  int collapses = -1;
  std::set<std::uintptr_t> split;  // huge pages return_memory() split
  std::atomic<bool> on{on_by_default()};
  bool keep_freed = false;  // freed memory stays resident (keep_freed())

  bool owns(std::uintptr_t p) const {
    return std::any_of(chunks.begin(), chunks.end(), [&](const auto& c) { return p >= c.first && p < c.second; });
  }

  // A chunk of at least `bytes`, aligned to a huge page.
  bool reserve(std::uintptr_t bytes) {
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
    const std::uintptr_t size = std::max(kChunk, round_up(bytes, kPage));
    void* raw = mmap(nullptr, size + kPage, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (raw == MAP_FAILED) return false;
    const auto begin = reinterpret_cast<std::uintptr_t>(raw), end = begin + size + kPage;
    const std::uintptr_t start = round_up(begin, kPage), stop = start + size;
    if (start > begin) munmap(raw, start - begin);
    if (end > stop) munmap(reinterpret_cast<void*>(stop), end - stop);
    madvise(reinterpret_cast<void*>(start), size, MADV_HUGEPAGE);  // refused (THP off): 4 KiB pages, no harm
    if (collapses < 0) {  // a collapse of a page in use says whether the kernel has them
      *reinterpret_cast<volatile char*>(start) = 0;  // the first block's page: touched soon in any case
      collapses = madvise(reinterpret_cast<void*>(start), kPage, MADV_COLLAPSE) == 0 ? 1 : 0;
    }
    chunks.emplace_back(start, stop);
    free.emplace(start, stop);
    reserved += size;
    return true;
#else
    (void)bytes;
    return false;
#endif
  }

  void* take(std::uintptr_t bytes) {
    for (auto it = free.begin(); it != free.end(); ++it) {
      if (it->second - it->first < bytes) continue;
      const std::uintptr_t p = it->first, end = it->second;
      free.erase(it);
      if (p + bytes < end) free.emplace(p + bytes, end);
      in_use += bytes;
      ++allocations;
      rejoin(p, bytes);
      return reinterpret_cast<void*>(p);
    }
    return nullptr;
  }

  // The huge pages of a block just taken that return_memory() split: whole
  // again, before the block's owner touches them. A byte of the block in
  // each is written first (the block's memory is the owner's to fill), so
  // that a page with nothing left in it still has something to collapse.
  void rejoin(std::uintptr_t p, std::uintptr_t bytes) {
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
    for (auto it = split.lower_bound(round_down(p, kPage)); it != split.end() && *it < p + bytes;) {
      *reinterpret_cast<volatile char*>(std::max(*it, p)) = 0;
      madvise(reinterpret_cast<void*>(*it), kPage, MADV_COLLAPSE);
      it = split.erase(it);
    }
#else
    (void)p;
    (void)bytes;
#endif
  }

  // Whether 4 KiB pages go back to the system now (return_all, drop):
  // only where the kernel collapses the huge pages that splits, and not
  // while freed memory is kept.
  bool returns_small_pages() const { return collapses == 1 && !keep_freed; }

  // Every free 4 KiB page back to the system; huge pages that are partly
  // in use are split (and remembered, for rejoin()).
  void return_all() {
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
    if (!returns_small_pages()) return;
    for (const auto& [start, stop] : free) return_pages(start, stop);
#endif
  }

  // The whole 4 KiB pages inside [start, stop) back to the system; the huge
  // pages this splits are remembered, for rejoin(). Only where
  // returns_small_pages().
  void return_pages(std::uintptr_t start, std::uintptr_t stop) {
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
    const std::uintptr_t lo = round_up(start, kSmallPage), hi = round_down(stop, kSmallPage);
    if (lo >= hi) return;
    madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_DONTNEED);
    if (lo % kPage != 0) split.insert(round_down(lo, kPage));
    if (hi % kPage != 0) split.insert(round_down(hi, kPage));
#else
    (void)start;
    (void)stop;
#endif
  }

  void give_back(std::uintptr_t p, std::uintptr_t bytes) {
    in_use -= bytes;
    std::uintptr_t start = p, stop = p + bytes;
    auto next = free.lower_bound(start);
    if (next != free.end() && next->first == stop) {
      stop = next->second;
      next = free.erase(next);
    }
    if (next != free.begin()) {
      auto before = std::prev(next);
      if (before->second == start) {
        start = before->first;
        free.erase(before);
      }
    }
    free.emplace(start, stop);
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
    // The whole pages of the free range that this block touched: their
    // memory goes back now (they read as zeros when touched again), unless
    // it is kept for the next block.
    if (keep_freed) return;
    const std::uintptr_t lo = std::max(round_down(p, kPage), round_up(start, kPage));
    const std::uintptr_t hi = std::min(round_up(p + bytes, kPage), round_down(stop, kPage));
    if (lo < hi) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_DONTNEED);
#endif
  }
};

Arena& arena() {
  static Arena* a = new Arena;  // never destroyed: arrays may be released during static destruction
  return *a;
}

void* ordinary(std::size_t bytes) { return ::operator new(bytes, std::align_val_t{kAlignment}); }

}  // namespace

void* allocate(std::size_t bytes) {
  Arena& a = arena();
  if (bytes < kMinBytes || !a.on.load(std::memory_order_relaxed)) return ordinary(bytes);
  const std::uintptr_t size = round_up(bytes, kAlignment);
  {
    std::lock_guard<std::mutex> lock(a.mutex);
    if (!a.refused) {
      if (void* p = a.take(size)) return p;
      if (a.reserve(size))
        if (void* p = a.take(size)) return p;
      a.refused = true;
    }
  }
  return ordinary(bytes);
}

void release(void* p, std::size_t bytes) noexcept {
  if (p == nullptr) return;
  Arena& a = arena();
  const auto at = reinterpret_cast<std::uintptr_t>(p);
  if (bytes >= kMinBytes) {
    std::lock_guard<std::mutex> lock(a.mutex);
    if (a.owns(at)) {
      a.give_back(at, round_up(bytes, kAlignment));
      return;
    }
  }
  ::operator delete(p, std::align_val_t{kAlignment});
}

void drop(void* p, std::size_t bytes) noexcept {
  Arena& a = arena();
  const auto at = reinterpret_cast<std::uintptr_t>(p);
  std::lock_guard<std::mutex> lock(a.mutex);
  if (!a.returns_small_pages() || !a.owns(at)) return;
  a.return_pages(at, at + bytes);
}

void return_memory() {
  Arena& a = arena();
  std::lock_guard<std::mutex> lock(a.mutex);
  a.return_all();
}

void enable(bool on) { arena().on.store(on, std::memory_order_relaxed); }
bool enabled() { return arena().on.load(std::memory_order_relaxed); }

void keep_freed(bool on) {
  Arena& a = arena();
  std::lock_guard<std::mutex> lock(a.mutex);
  a.keep_freed = on;
}
bool keeps_freed() {
  Arena& a = arena();
  std::lock_guard<std::mutex> lock(a.mutex);
  return a.keep_freed;
}

Usage usage() {
  Arena& a = arena();
  std::lock_guard<std::mutex> lock(a.mutex);
  Usage u{a.reserved, a.in_use, a.allocations, a.collapses == 1, 0};
#if PLUGFLOW_HUGE_PAGES_AVAILABLE
  // In pieces of 4096 pages, so that asking allocates nothing (the
  // no-allocation test asks between its counts).
  unsigned char present[4096];
  for (const auto& [start, stop] : a.chunks) {
    for (std::uintptr_t at = start; at < stop; at += sizeof present * kSmallPage) {
      const std::uintptr_t length = std::min<std::uintptr_t>(stop - at, sizeof present * kSmallPage);
      if (mincore(reinterpret_cast<void*>(at), length, present) != 0) continue;
      for (std::uintptr_t k = 0; k < length / kSmallPage; ++k) u.resident += (present[k] & 1) ? kSmallPage : 0;
    }
  }
#endif
  return u;
}

}  // namespace plugflow::huge_pages

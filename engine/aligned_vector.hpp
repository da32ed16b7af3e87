#pragma once
// std::vector whose data start on a cache line, and whose large blocks lie
// in memory that can be backed by huge pages (huge_page_arena.hpp). The
// force kernel reads and writes the per-grain and per-slot arrays 8 lanes
// at a time (64 bytes of doubles); with malloc's 16-byte alignment every
// such access would span two cache lines (bench/README.md, "Force loop":
// 1.03 on one thread, 1.02 to 1.14 on two).
#include <cstddef>
#include <vector>

#include "engine/huge_page_arena.hpp"

namespace plugflow {

inline constexpr std::size_t kCacheLine = huge_pages::kAlignment;

template <class T>
struct CacheLineAllocator {
  using value_type = T;
  CacheLineAllocator() noexcept = default;
  template <class U>
  CacheLineAllocator(const CacheLineAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) { return static_cast<T*>(huge_pages::allocate(n * sizeof(T))); }
  void deallocate(T* p, std::size_t n) noexcept { huge_pages::release(p, n * sizeof(T)); }
  template <class U>
  bool operator==(const CacheLineAllocator<U>&) const noexcept { return true; }
  template <class U>
  bool operator!=(const CacheLineAllocator<U>&) const noexcept { return false; }
};

template <class T>
using AlignedVector = std::vector<T, CacheLineAllocator<T>>;

}  // namespace plugflow

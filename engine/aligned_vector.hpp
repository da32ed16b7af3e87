#pragma once
// std::vector whose data start on a cache line. The force kernel reads and
// writes the per-grain and per-slot arrays 8 lanes at a time (64 bytes of
// doubles); with malloc's 16-byte alignment every such access would span
// two cache lines (bench/README.md, "Force loop": 1.03 on one thread, 1.02
// to 1.14 on two).
#include <cstddef>
#include <new>
#include <vector>

namespace plugflow {

inline constexpr std::size_t kCacheLine = 64;

template <class T>
struct CacheLineAllocator {
  using value_type = T;
  CacheLineAllocator() noexcept = default;
  template <class U>
  CacheLineAllocator(const CacheLineAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t{kCacheLine}));
  }
  void deallocate(T* p, std::size_t) noexcept { ::operator delete(p, std::align_val_t{kCacheLine}); }
  template <class U>
  bool operator==(const CacheLineAllocator<U>&) const noexcept { return true; }
  template <class U>
  bool operator!=(const CacheLineAllocator<U>&) const noexcept { return false; }
};

template <class T>
using AlignedVector = std::vector<T, CacheLineAllocator<T>>;

}  // namespace plugflow

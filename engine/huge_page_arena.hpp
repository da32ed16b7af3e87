#pragma once
// Memory for the large per-grain and per-slot arrays (AlignedVector), in
// address ranges the kernel may back with 2 MiB transparent huge pages
// (Linux, madvise(MADV_HUGEPAGE)).
//
// The force kernel gathers the partners' positions and velocities from
// nine per-grain arrays, eight partners at a time, scattered over each
// array: with 4 KiB pages a 20000-grain state spans about 360 pages, more
// than the first-level TLB holds, and the gathers wait for page walks. In
// 2 MiB pages the same arrays take two (bench/README.md, "Huge pages").
//
// Blocks of kMinBytes or more come from the arena: chunks of address space
// reserved with MAP_NORESERVE (no memory until touched), handed out first
// fit in address order, so that the arrays lie packed together; a freed
// block's whole huge pages go back to the system at once (resident memory
// stays what is in use). Smaller blocks, and every block when huge pages
// are switched off (enable(false), or PLUGFLOW_HUGE_PAGES=off in the
// environment) or unavailable (not Linux, mmap refused), are ordinary
// 64-byte aligned allocations. Which page size backs an array changes no
// result, only the time.
#include <cstddef>

namespace plugflow::huge_pages {

inline constexpr std::size_t kMinBytes = std::size_t{64} << 10;
inline constexpr std::size_t kAlignment = 64;  // a cache line

// At least `bytes`, 64-byte aligned; throws std::bad_alloc.
void* allocate(std::size_t bytes);
// A block from allocate(), with the same size.
void release(void* p, std::size_t bytes) noexcept;

// The whole 4 KiB pages inside [p, p + bytes) of a block from allocate()
// go back to the system now; the block stays allocated and reads as zeros
// there. For a table whose tail is read no more while its block lives on
// (NeighbourList::lay_out_and_fill packs its contact table's front). Only
// where return_memory() gives memory back (the kernel collapses the huge
// pages it splits when a block is next taken there) and not while
// keep_freed(true); elsewhere nothing.
void drop(void* p, std::size_t bytes) noexcept;

// Gives the free memory in the arena back to the system now, down to 4 KiB
// pages, where the kernel can make huge pages whole again on request
// (MADV_COLLAPSE, Linux 6.1): the huge pages it splits are collapsed when a
// block is next taken in them. For the moments before a peak, such as a
// list rebuild (release_force_buffers); elsewhere only a freed block's
// whole huge pages go back. Nothing while keep_freed(true).
void return_memory();

// Whether allocate() takes large blocks from the arena from now on (blocks
// already handed out stay where they are). On by default unless
// PLUGFLOW_HUGE_PAGES=off.
void enable(bool on);
bool enabled();

// Whether memory freed in the arena stays resident, for the next block to
// take without page faults, instead of going back to the system (release()
// then keeps a freed block's whole huge pages, and return_memory() does
// nothing). Off by default. A list rebuild frees and takes the same
// transient tables each time; on this machine taking them in pages that
// went back costs about 3 ms a build (faults, zeroing, collapses) on a
// 23000-grain chute. Simulation keeps freed memory on stores below the
// memory regime (records_in_place_from) and gives it back from there up
// (bench/README.md, session 26). A process-wide policy: the last call wins.
void keep_freed(bool on);
bool keeps_freed();
// keep_freed(on) for a scope, then the policy before it (tests).
class KeepFreedScope {
 public:
  explicit KeepFreedScope(bool on) : before_(keeps_freed()) { keep_freed(on); }
  ~KeepFreedScope() { keep_freed(before_); }
  KeepFreedScope(const KeepFreedScope&) = delete;
  KeepFreedScope& operator=(const KeepFreedScope&) = delete;

 private:
  bool before_;
};

struct Usage {
  std::size_t reserved = 0;     // address space of the chunks
  std::size_t in_use = 0;       // bytes handed out and not released
  std::size_t allocations = 0;  // blocks handed out so far
  bool collapses = false;       // return_memory() can split huge pages (the kernel collapses them again)
  std::size_t resident = 0;     // bytes of the chunks in memory now (mincore)
};
Usage usage();

}  // namespace plugflow::huge_pages

// The huge-page arena behind AlignedVector (engine/huge_page_arena.hpp):
// aligned blocks that do not overlap, freed ranges merged and reused,
// ordinary memory when switched off, safe from two threads, and, where the
// system offers transparent huge pages, memory in 2 MiB pages.
#include <doctest/doctest.h>

#include <omp.h>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "engine/aligned_vector.hpp"
#include "engine/huge_page_arena.hpp"

using namespace plugflow;

namespace {
std::uintptr_t address(const void* p) { return reinterpret_cast<std::uintptr_t>(p); }

// The system's setting in /sys/kernel/mm/transparent_hugepage/FILE: the
// word in brackets ("" when there is none).
std::string thp_setting(const char* file) {
  std::ifstream in(std::string("/sys/kernel/mm/transparent_hugepage/") + file);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto open = text.find('['), close = text.find(']');
  return open == std::string::npos || close == std::string::npos ? "" : text.substr(open + 1, close - open - 1);
}

// AnonHugePages (kB) of the mapping of this process that holds p.
long huge_kb_at(const void* p) {
  std::ifstream smaps("/proc/self/smaps");
  std::string line;
  bool inside = false;
  while (std::getline(smaps, line)) {
    std::uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-') {
      inside = address(p) >= lo && address(p) < hi;
      continue;
    }
    if (inside && line.rfind("AnonHugePages:", 0) == 0) return std::stol(line.substr(14));
  }
  return -1;
}
}  // namespace

TEST_CASE("huge pages: large blocks are aligned, apart, counted, and merged again when freed") {
  huge_pages::enable(true);
  // Larger than any block the other tests free, so that both come from
  // the untouched part of a chunk, one after the other (first fit in
  // address order). Only their ends are written: no memory for the rest.
  const std::size_t first = std::size_t{12} << 20, second = (std::size_t{20} << 20) + 8;  // the second rounds up
  const std::size_t second_rounded = (second + 63) / 64 * 64;
  const huge_pages::Usage before = huge_pages::usage();
  auto* a = static_cast<unsigned char*>(huge_pages::allocate(first));
  auto* b = static_cast<unsigned char*>(huge_pages::allocate(second));
  CHECK(address(a) % 64 == 0);
  CHECK(address(b) % 64 == 0);
  REQUIRE(address(b) == address(a) + first);
  a[0] = a[first - 1] = 1;
  b[0] = b[second - 1] = 2;
  CHECK(a[first - 1] == 1);
  const huge_pages::Usage held = huge_pages::usage();
  CHECK(held.in_use - before.in_use == first + second_rounded);
  CHECK(held.allocations - before.allocations == 2);
  CHECK(held.reserved >= held.in_use);
  huge_pages::release(a, first);
  huge_pages::release(b, second);
  CHECK(huge_pages::usage().in_use == before.in_use);
  // The two freed blocks are one range again: a block of both sizes fits
  // exactly where the first one was, and its memory is usable.
  auto* both = static_cast<unsigned char*>(huge_pages::allocate(first + second_rounded));
  CHECK(both == a);
  both[0] = both[first + second_rounded - 1] = 3;
  huge_pages::release(both, first + second_rounded);
  CHECK(huge_pages::usage().in_use == before.in_use);
}

TEST_CASE("huge pages: small blocks and blocks taken while switched off are ordinary memory") {
  huge_pages::enable(true);
  const huge_pages::Usage before = huge_pages::usage();
  void* tiny = huge_pages::allocate(huge_pages::kMinBytes - 1);
  CHECK(huge_pages::usage().allocations == before.allocations);
  huge_pages::enable(false);
  CHECK_FALSE(huge_pages::enabled());
  void* off = huge_pages::allocate(4 * huge_pages::kMinBytes);
  CHECK(huge_pages::usage().allocations == before.allocations);
  CHECK(address(tiny) % 64 == 0);
  CHECK(address(off) % 64 == 0);
  std::memset(off, 7, 4 * huge_pages::kMinBytes);
  huge_pages::enable(true);
  huge_pages::release(off, 4 * huge_pages::kMinBytes);  // released after switching on again: still ordinary
  huge_pages::release(tiny, huge_pages::kMinBytes - 1);
  CHECK(huge_pages::usage().in_use == before.in_use);
}

TEST_CASE("huge pages: two threads allocating and freeing at once get blocks that never overlap") {
  huge_pages::enable(true);
  const huge_pages::Usage before = huge_pages::usage();
  int bad = 0;
#pragma omp parallel num_threads(2) reduction(+ : bad)
  {
    const int me = omp_get_thread_num();
    std::vector<std::pair<unsigned char*, std::size_t>> mine;
    for (int k = 0; k < 200; ++k) {
      const std::size_t bytes = huge_pages::kMinBytes * (1 + (k * 7 + me) % 5);
      auto* p = static_cast<unsigned char*>(huge_pages::allocate(bytes));
      std::memset(p, me * 64 + k % 64, bytes);
      mine.emplace_back(p, bytes);
      if (k % 3 == 2) {  // free one of the older blocks, after checking nobody wrote over it
        auto& [q, n] = mine[mine.size() / 2];
        const unsigned char want = q[0];
        for (std::size_t i = 0; i < n; i += 4096) bad += q[i] != want ? 1 : 0;
        huge_pages::release(q, n);
        mine.erase(mine.begin() + static_cast<long>(mine.size() / 2));
      }
    }
    for (auto& [q, n] : mine) {
      const unsigned char want = q[0];
      for (std::size_t i = 0; i < n; i += 4096) bad += q[i] != want || q[n - 1] != want ? 1 : 0;
      huge_pages::release(q, n);
    }
  }
  CHECK(bad == 0);
  CHECK(huge_pages::usage().in_use == before.in_use);
}

TEST_CASE("huge pages: an AlignedVector of a few MB lies in huge pages where the system offers them") {
  huge_pages::enable(true);
  const std::string enabled = thp_setting("enabled"), defrag = thp_setting("defrag");
  if (enabled != "always" && enabled != "madvise") {
    MESSAGE("transparent huge pages are `" << enabled << "` here: nothing to check");
    return;
  }
  AlignedVector<double> v(1 << 20, 1.0);  // 8 MiB, written: its pages are faulted in
  const long kb = huge_kb_at(v.data());
  CAPTURE(defrag);
  CHECK(kb >= 2048);  // at least one 2 MiB page of the four it spans
}

namespace {
long resident_kb() {
  std::ifstream statm("/proc/self/statm");
  long size = 0, resident = 0;
  statm >> size >> resident;
  return resident * 4;
}
}  // namespace

TEST_CASE("huge pages: return_memory gives back the free part of a huge page in use, and it is whole again when taken") {
  huge_pages::enable(true);
  const huge_pages::KeepFreedScope give_back(false);  // (a list build of a small store may have left it on)
  const std::size_t edge = 256 << 10, middle = 1536 << 10;  // three blocks inside one 2 MiB page
  // A fresh huge page: a block that ends on one (its own pages come and go whole).
  void* pad = huge_pages::allocate(2 << 20);
  const std::uintptr_t next = address(pad) + (2 << 20);
  auto* before = static_cast<unsigned char*>(huge_pages::allocate(edge));
  auto* mid = static_cast<unsigned char*>(huge_pages::allocate(middle));
  auto* after = static_cast<unsigned char*>(huge_pages::allocate(edge));
  if (address(pad) % (2 << 20) != 0 || address(before) != next) {
    MESSAGE("the arena's blocks are not where a fresh arena puts them: nothing to check");
    for (auto [p, n] : {std::pair<void*, std::size_t>{pad, 2 << 20}, {before, edge}, {mid, middle}, {after, edge}})
      huge_pages::release(p, n);
    return;
  }
  std::memset(before, 1, edge);
  std::memset(mid, 2, middle);
  std::memset(after, 3, edge);
  huge_pages::release(mid, middle);  // the page is still in use at both ends: nothing goes back yet
  const long held = resident_kb();
  huge_pages::return_memory();
  const long returned = held - resident_kb();
  if (!huge_pages::usage().collapses || thp_setting("enabled") == "never") {
    CHECK(returned == 0);  // without collapse, huge pages in use are never split
  } else {
    CHECK(returned >= 1024);  // the middle 1.5 MiB (the page is split)
    const long huge_split = huge_kb_at(mid);
    auto* again = static_cast<unsigned char*>(huge_pages::allocate(middle));
    CHECK(again == mid);
    std::memset(again, 4, middle);
    CHECK(huge_kb_at(again) - huge_split >= 2048);  // collapsed back into a huge page when taken
    CHECK(before[edge - 1] == 1);      // the neighbours' contents survive the split and the collapse
    CHECK(after[0] == 3);
    huge_pages::release(again, middle);
  }
  huge_pages::release(before, edge);
  huge_pages::release(after, edge);
  huge_pages::release(pad, 2 << 20);
}

TEST_CASE("huge pages: with keep_freed, freed memory stays resident for the next block; without, it goes back") {
  huge_pages::enable(true);
  const std::size_t bytes = std::size_t{8} << 20;  // four huge pages whole, whatever the block's start
  auto resident_after_release = [&](bool keep) {
    const huge_pages::KeepFreedScope policy(keep);
    CHECK(huge_pages::keeps_freed() == keep);
    auto* block = static_cast<unsigned char*>(huge_pages::allocate(bytes));
    std::memset(block, 5, bytes);
    const long held = resident_kb();
    huge_pages::release(block, bytes);
    huge_pages::return_memory();
    const long dropped = held - resident_kb();
    // Taken again (first fit: where it was), a kept block still holds
    // what was written; one that went back reads as zeros.
    auto* again = static_cast<unsigned char*>(huge_pages::allocate(bytes));
    const bool same_place = again == block;
    const unsigned char seen = again[bytes / 2];
    huge_pages::release(again, bytes);
    return std::tuple{dropped, same_place, seen};
  };
  const bool before = huge_pages::keeps_freed();
  const auto [kept_drop, kept_same, kept_seen] = resident_after_release(true);
  CHECK(kept_drop < 512);  // kB: nothing went back
  if (kept_same) CHECK(kept_seen == 5);
  const auto [given_drop, given_same, given_seen] = resident_after_release(false);
  if (thp_setting("enabled") != "never") {
    CHECK(given_drop >= 4096);  // at least the two huge pages wholly inside any 8 MiB block
    if (given_same) CHECK(given_seen == 0);
  }
  CHECK(huge_pages::keeps_freed() == before);  // the scope put the policy back
}

TEST_CASE("huge pages: drop gives back the whole pages of a block's tail, keeps its front, and does nothing while freed memory is kept") {
  huge_pages::enable(true);
  const std::size_t bytes = std::size_t{8} << 20, front = (std::size_t{3} << 20) + 1000;  // the front ends inside a page
  auto dropped_kb = [&](bool keep) {
    const huge_pages::KeepFreedScope policy(keep);
    auto* block = static_cast<unsigned char*>(huge_pages::allocate(bytes));
    std::memset(block, 7, bytes);
    const long held = resident_kb();
    huge_pages::drop(block + front, bytes - front);
    const long dropped = held - resident_kb();
    CHECK(block[0] == 7);  // the front is whole, to its last byte
    CHECK(block[front - 1] == 7);
    huge_pages::release(block, bytes);
    return dropped;
  };
  const long kept = dropped_kb(true);
  CHECK(kept == 0);
  const long dropped = dropped_kb(false);
  if (!huge_pages::usage().collapses || thp_setting("enabled") == "never") {
    CHECK(dropped == 0);  // only where split huge pages are made whole again
  } else {
    CHECK(dropped >= 4096);  // about 5 MiB of the tail's 4 KiB pages
  }
}

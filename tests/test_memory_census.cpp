// The memory census (engine/memory_census.hpp): each part counts the arrays
// it names, the parts add up, and the arena's resident bytes follow what is
// touched and freed.
#include <doctest/doctest.h>

#include <cstring>
#include <string>

#include "engine/aligned_vector.hpp"
#include "engine/huge_page_arena.hpp"
#include "engine/memory_census.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;

namespace {
std::size_t part(const MemoryCensus& c, const std::string& name) {
  for (const MemoryPart& p : c.parts)
    if (p.name == name) return p.bytes;
  FAIL("no part named " << name);
  return 0;
}
}  // namespace

TEST_CASE("memory census: the store, the list's slots and their history are counted from the arrays themselves") {
  Simulation sim = testing::falling_pile(300);
  sim.setup();
  while (sim.list.history_blocks.in_use() < 20 && sim.time() < 3.0) sim.advance();  // until it has landed
  const MemoryCensus c = memory_census(sim);
  const std::size_t n = sim.grains.size(), padded = sim.list.padded_slot_count();
  REQUIRE(padded > n);  // a pile with neighbours
  // 20 doubles per grain at least (positions ... mass), whatever the capacity slack.
  CHECK(part(c, "store") >= n * (20 * sizeof(double) + 2 * 4 + 8 + 4 + 1));
  // The history: a block of 8 lanes x 3 doubles for each row that holds
  // some (and the zero block), 4 B per row for the row's block, and the
  // free stack's touched part (at most a uint32 per block ever taken).
  const std::size_t rows = padded / kGroupSize, blocks = sim.list.history_blocks.touched();
  REQUIRE(sim.list.history_blocks.in_use() > 0);  // the pile has contacts
  CHECK(part(c, "history") >= blocks * sizeof(HistoryBlock) + rows * sizeof(std::uint32_t));
  CHECK(part(c, "history") <= blocks * (sizeof(HistoryBlock) + sizeof(std::uint32_t)) + rows * sizeof(std::uint32_t));
  CHECK(part(c, "list") >= padded * (sizeof(std::uint32_t) + 1));
  // A plain step kicks into the kernel's second velocity buffers: 6 per grain.
  CHECK(part(c, "kernel") >= 6 * sizeof(double) * n);
  std::size_t sum = 0;
  for (const MemoryPart& p : c.parts) sum += p.bytes;
  CHECK(c.held() == sum);
#if defined(__linux__)
  CHECK(c.peak_resident >= c.resident);
  CHECK(c.resident > c.held() / 2);
#endif
  const std::string line = c.line(n);
  CHECK(line.find("B/grain") != std::string::npos);
  CHECK(line.find("history") != std::string::npos);
}

TEST_CASE("memory census: the arena's resident bytes rise with the pages a block touches and fall when it is freed") {
  huge_pages::enable(true);
  if (huge_pages::usage().reserved == 0) {  // no arena yet: make one
    AlignedVector<double> probe(std::size_t{1} << 14);
    (void)probe;
  }
  if (huge_pages::usage().reserved == 0) return;  // not Linux, or mmap refused: nothing to count
  const std::size_t before = huge_pages::usage().resident;
  const std::size_t bytes = std::size_t{24} << 20;
  {
    AlignedVector<unsigned char> block(bytes);  // value-initialised: every page written
    const std::size_t touched = huge_pages::usage().resident;
    CHECK(touched >= before + bytes - (std::size_t{4} << 20));  // but the ends it shares with other blocks
    std::memset(block.data(), 1, 4096);
  }
  // Its whole huge pages go back at once (the arena's give_back).
  CHECK(huge_pages::usage().resident <= before + (std::size_t{4} << 20));
}

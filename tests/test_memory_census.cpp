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
  // A plain step leaves the state in the store alone: the kernel keeps no
  // records of it (grain_records.hpp).
  CHECK(sim.records.bytes() == 0);
  CHECK(part(c, "kernel") < 3 * sizeof(double) * n);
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

TEST_CASE("memory census: the state is held once, in the records through fused steps and in the store otherwise") {
  Simulation sim = testing::falling_pile(300);
  Simulation twin = testing::falling_pile(300);
  sim.setup();
  twin.setup();
  for (int s = 0; s < 100; ++s) sim.advance(), twin.advance();
  const std::size_t n = sim.grains.size();
  auto store_holds_state = [&](bool yes) {
    const std::size_t want = yes ? n : 0;
    CHECK(sim.grains.x.size() == want);
    CHECK(sim.grains.vz.size() == want);
    CHECK(sim.grains.wy.size() == want);
    CHECK(sim.grains.fx.size() == want);
    CHECK(sim.grains.tz.size() == want);
    CHECK(sim.grains.x_built.size() == want);
    CHECK(sim.list.flow.grain_vx.size() == want);
    CHECK(sim.list.flow.grain_az.size() == want);
  };
  store_holds_state(true);
  CHECK(sim.records.bytes() == 0);
  const std::int64_t builds_before = sim.list.builds();
  for (int round = 0; round < 40 && sim.list.builds() < builds_before + 2; ++round) {  // fused steps, then a plain one
    for (int s = 0; s < 400; ++s) {
      sim.advance(false, nullptr, true);
      store_holds_state(false);
      CHECK(sim.records.pos3.size() > 3 * n);
      CHECK(sim.records.rot3.size() > 3 * n);
      CHECK(sim.records.built.size() * kGroupSize >= n);
      twin.advance();
    }
    sim.advance();
    twin.advance();
    store_holds_state(true);
    CHECK(sim.records.bytes() == 0);
    // The same state as the twin's plain steps, bit for bit, build
    // positions and per-grain flow included.
    CHECK(sim.grains.x == twin.grains.x);
    CHECK(sim.grains.vy == twin.grains.vy);
    CHECK(sim.grains.wz == twin.grains.wz);
    CHECK(sim.grains.fx == twin.grains.fx);
    CHECK(sim.grains.tz == twin.grains.tz);
    CHECK(sim.grains.z_built == twin.grains.z_built);
    CHECK(sim.list.flow.grain_vx == twin.list.flow.grain_vx);
    CHECK(sim.list.builds() == twin.list.builds());
  }
  CHECK(sim.list.builds() >= builds_before + 2);  // the rounds went through list builds
}

TEST_CASE("memory census: the arena's resident bytes rise with the pages a block touches and fall when it is freed") {
  huge_pages::enable(true);
  const huge_pages::KeepFreedScope give_back(false);  // (a list build of a small store may have left it on)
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

TEST_CASE("memory census: a list build keeps freed memory resident below the memory regime and gives it back from there") {
  const huge_pages::KeepFreedScope restore(huge_pages::keeps_freed());
  const std::size_t in_place_from = records_in_place_from();
  Simulation sim = testing::falling_pile(300);
  sim.setup();  // a build: 300 grains are far below the regime
  CHECK(huge_pages::keeps_freed());
  set_records_in_place_from(sim.grains.size());  // the same store counted as large
  sim.setup();                                  // (its list built again)
  CHECK_FALSE(huge_pages::keeps_freed());
  set_records_in_place_from(sim.grains.size() + 1);
  sim.setup();
  CHECK(huge_pages::keeps_freed());
  set_records_in_place_from(in_place_from);
}

// The tangential history's blocks (engine/history_pool.hpp): the pool hands
// out distinct blocks, takes a block given back only after settle(), and
// in a running pile a row has a block exactly while some lane of it holds
// history, through fused and plain steps, list rebuilds, reorders,
// compaction and a copy of the simulation; the blocks touched stay bounded
// (no leak).
#include <doctest/doctest.h>

#include <omp.h>

#include <algorithm>
#include <cstring>
#include <set>
#include <vector>

#include "engine/history_pool.hpp"
#include "engine/parallel.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;

namespace {

// Every row where some lane has kHeld has a block (a row keeps its block
// until a reorder or a build); no block is held by two rows; lanes without
// kHeld read zeros. Returns the rows with a block.
std::size_t check_rows(const NeighbourList& list) {
  std::set<std::uint32_t> seen;
  std::size_t holding = 0;
  const std::size_t rows = list.padded_slot_count() / kGroupSize;
  REQUIRE(list.history_row.size() == rows);
  for (std::size_t r = 0; r < rows; ++r) {
    const bool held = list.row_holds(r);
    const std::uint32_t b = list.history_row[r];
    if (held) CHECK(b != HistoryPool::kZero);
    if (b == HistoryPool::kZero) continue;
    ++holding;
    CHECK(seen.insert(b).second);  // distinct
    CHECK(b < list.history_blocks.touched());
    for (std::size_t l = 0; l < kGroupSize; ++l)
      if (!(list.flags[r * kGroupSize + l] & NeighbourList::kHeld))
        for (int c = 0; c < 3; ++c) CHECK(list.history_blocks.block(b).u[c][l] == 0.0);
  }
  // Block 0 is never written.
  for (int c = 0; c < 3; ++c)
    for (std::size_t l = 0; l < kGroupSize; ++l) CHECK(list.history_blocks.block(HistoryPool::kZero).u[c][l] == 0.0);
  CHECK(list.history_blocks.in_use() == holding);
  return holding;
}

}  // namespace

TEST_CASE("history pool: distinct blocks; a block given back is taken again only after settle()") {
  HistoryPool pool;
  pool.reset(10, 2);
  const std::uint32_t a = pool.take(0), b = pool.take(0);
  CHECK(a != HistoryPool::kZero);
  CHECK(b != HistoryPool::kZero);
  CHECK(a != b);
  CHECK(pool.in_use() == 2);
  pool.give(1, a);
  CHECK(pool.in_use() == 1);
  const std::uint32_t c = pool.take(0);  // not a: it is not settled
  CHECK(c != a);
  CHECK(c != b);
  pool.settle();
  CHECK(pool.take(0) == a);  // now it is
  CHECK(pool.touched() == HistoryPool::kFirstFresh + HistoryPool::kChunk);  // blocks 0 and 1, and thread 0's run
  // A thread past the pool's runs (a node with more than kMaxThreads)
  // takes single blocks, still distinct.
  pool.ensure_threads(HistoryPool::kMaxThreads + 2);
  const std::uint32_t far = pool.take(HistoryPool::kMaxThreads + 1), near = pool.take(1);
  CHECK(far != near);
  CHECK(far >= HistoryPool::kFirstFresh);
  CHECK(pool.in_use() == 5);  // b, c, a again, far, near
  HistoryPool copy = pool;
  CHECK(copy.in_use() == pool.in_use());
  CHECK(copy.touched() == pool.touched());
  CHECK(copy.take(1) == pool.take(1));  // the same state: the same next block
}

TEST_CASE("history pool: two threads taking and giving at once never share a block") {
  HistoryPool pool;
  constexpr std::size_t kRows = 4000;
  pool.reset(kRows, 2);
  std::vector<std::uint32_t> got[2];
  for (int round = 0; round < 20; ++round) {
#pragma omp parallel num_threads(2)
    {
      const int me = omp_get_thread_num();
      std::vector<std::uint32_t>& mine = got[me];
      for (int k = 0; k < 50; ++k) {
        if (mine.size() < kRows / 2 - 50 && (k % 3 != 0 || mine.empty())) {
          mine.push_back(pool.take(me));
        } else if (!mine.empty()) {
          pool.give(me, mine.back());
          mine.pop_back();
        }
      }
    }
    pool.settle();
    std::vector<std::uint32_t> all(got[0]);
    all.insert(all.end(), got[1].begin(), got[1].end());
    std::sort(all.begin(), all.end());
    CHECK(std::adjacent_find(all.begin(), all.end()) == all.end());
    CHECK(std::find(all.begin(), all.end(), HistoryPool::kZero) == all.end());
    CHECK(pool.in_use() == all.size());
    CHECK(pool.touched() <= pool.capacity());
  }
}

TEST_CASE("history pool: in a pile, a row has a block exactly while it holds, and the blocks stay bounded") {
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;  // the threaded paths even on this small pile
  for (int threads : {1, 2}) {
    CAPTURE(threads);
    omp_set_num_threads(threads);
    Simulation sim = testing::falling_pile(400, 0.8);
    sim.setup();
    check_rows(sim.list);
    std::size_t most_held = 0, most_touched = 0;
    const std::int64_t builds = sim.list.builds();
    for (int k = 0; k < 20000; ++k) {
      const bool plain = k % 50 == 0;
      sim.advance(plain, nullptr, !plain);  // fused steps, a plain one every 50
      if (k % 500 == 499) {
        sim.records.write_back(sim.grains, sim.list.flow);
        sim.list.reorder(sim.grains, sim.box);  // between steps, as Simulation::advance does
      }
      if (k % 250 == 249) {
        most_held = std::max(most_held, check_rows(sim.list));
        most_touched = std::max(most_touched, sim.list.history_blocks.touched());
      }
    }
    REQUIRE(sim.list.builds() > builds + 2);  // rebuilt along the way
    REQUIRE(most_held > 100);                 // the pile has landed
    // Resident blocks: those held plus those given back and waiting, about
    // a step's (or a reorder's) worth beyond the most ever held (here 154
    // touched for 145 held on 1 and 2 threads).
    CHECK(most_touched <= most_held + most_held / 2 + 16);
    // Compaction keeps every slot's u and lays the blocks in row order.
    std::vector<std::array<double, 3>> before;
    for (std::size_t s = 0; s < sim.list.padded_slot_count(); ++s) before.push_back(sim.list.history_of(s));
    sim.list.compact_history();
    std::uint32_t expected = HistoryPool::kFirstFresh;
    for (std::uint32_t b : sim.list.history_row)
      if (b != HistoryPool::kZero) CHECK(b == expected++);
    for (std::size_t s = 0; s < sim.list.padded_slot_count(); ++s) CHECK(sim.list.history_of(s) == before[s]);
    CHECK(check_rows(sim.list) == expected - HistoryPool::kFirstFresh);
    // A copy runs on with the same history, block for block in value.
    sim.advance(true);
    Simulation copy = sim;
    for (int k = 0; k < 50; ++k) {
      sim.advance(false, nullptr, true);
      copy.advance(false, nullptr, true);
    }
    sim.advance(true);
    copy.advance(true);
    check_rows(copy.list);
    for (std::size_t s = 0; s < sim.list.padded_slot_count(); ++s) CHECK(copy.list.history_of(s) == sim.list.history_of(s));
    CHECK(copy.grains.x == sim.grains.x);
  }
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
}

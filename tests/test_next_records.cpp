// The fused step's next records wait until nothing reads a block's current
// ones (NextRecords): each block is written once, with what was put in its
// slot, and never before every block that reads it is done.
#include <doctest/doctest.h>

#include <cstddef>
#include <random>
#include <vector>

#include "engine/next_records.hpp"

using namespace plugflow;

namespace {
constexpr std::size_t kBlockGrains = 4;  // small slots: the logic does not depend on their size

struct Readers {
  std::size_t first, last;
};

// Blocks whose readers reach `reach` blocks either side (clamped), and
// now and then one read from far away (as a frozen base is, or a grain
// that drifted far in the store's order since the last sort).
std::vector<Readers> readers_of(std::size_t blocks, std::size_t reach, unsigned seed) {
  std::mt19937 random(seed);
  std::vector<Readers> r(blocks);
  for (std::size_t b = 0; b < blocks; ++b) {
    r[b] = {b >= reach ? b - reach : 0, std::min(blocks - 1, b + reach)};
    if (random() % 7 == 0) r[b].last = std::min(blocks - 1, b + 3 * reach + random() % 5);
    if (random() % 11 == 0) r[b].first = 0;
  }
  return r;
}

// One thread's call: its share [first, last) run in order,
// blocks `stolen` of another share after it; every other block counts as
// done by another thread before the end. Checks each write against the
// done marks at that moment, and the slot's contents.
void run_share(const std::vector<Readers>& readers, std::size_t first, std::size_t last,
               const std::vector<std::size_t>& stolen, std::size_t ring) {
  const std::size_t blocks = readers.size();
  NextRecords next;
  next.prepare(ring, kBlockGrains);
  std::vector<bool> done(blocks, false);
  std::vector<int> written(blocks, 0);
  const Sweep sweep{first, last};
  auto all_done = [&](std::size_t a, std::size_t b) {
    for (std::size_t c = a; c <= b; ++c)
      if (!done[c]) return false;
    return true;
  };
  auto write = [&](std::size_t c, const double* slot) {
    CHECK(all_done(readers[c].first, readers[c].last));  // nothing still to run reads it
    for (std::size_t k = 0; k < 3 * next.part(); ++k) CHECK(slot[k] == static_cast<double>(c) + 0.5);
    ++written[c];
  };
  auto fill = [&](double* slot, std::size_t b) {
    for (std::size_t k = 0; k < 3 * next.part(); ++k) slot[k] = static_cast<double>(b) + 0.5;
  };
  for (std::size_t k = 0; k < last - first; ++k) {
    const std::size_t b = first + k;
    fill(next.in_order(b, sweep, readers[b].first, readers[b].last), b);
    done[b] = true;
    next.done_in_order(sweep, b, write);
    next.write_read_held(all_done, write);
  }
  for (std::size_t b : stolen) {
    fill(next.held(b, readers[b].first, readers[b].last), b);
    done[b] = true;
  }
  // The other threads finish theirs.
  for (std::size_t b = 0; b < blocks; ++b) done[b] = true;
  next.write_when_read(all_done, write);
  for (std::size_t b = first; b < last; ++b) CHECK(written[b] == 1);
  for (std::size_t b : stolen) CHECK(written[b] == 1);
  std::size_t total = 0;
  for (int w : written) total += static_cast<std::size_t>(w);
  CHECK(total == last - first + stolen.size());
}
}  // namespace

TEST_CASE("next records: each block written once, after every block that reads it, ring big or small") {
  const std::size_t blocks = 40;
  for (unsigned seed : {1u, 2u, 3u}) {
    const std::vector<Readers> readers = readers_of(blocks, 3, seed);
    for (std::size_t ring : {1u, 2u, 5u, 16u}) {  // 1 and 2: slots wanted again while still read
      CAPTURE(seed);
      CAPTURE(ring);
      run_share(readers, 10, 30, {}, ring);
      run_share(readers, 0, 20, {39, 38, 37, 36, 35, 34, 33, 32, 31, 30, 29, 28, 27, 26}, ring);  // another share's last
      run_share(readers, 25, 40, {}, ring);
    }
  }
}

TEST_CASE("next records: in its share's order, a block read only from there is written before the share's end") {
  // Readers one block either side, share 0 .. 20 up: block b can go once
  // b + 1 is done, so the ring of 3 holds at most 2 and none waits to the
  // end but the last (read by block 20, another share's).
  std::vector<Readers> readers(30);
  for (std::size_t b = 0; b < readers.size(); ++b) readers[b] = {b ? b - 1 : 0, std::min<std::size_t>(29, b + 1)};
  NextRecords next;
  next.prepare(3, kBlockGrains);
  const Sweep sweep{0, 20};
  std::vector<std::size_t> order;
  for (std::size_t b = 0; b < 20; ++b) {
    next.in_order(b, sweep, readers[b].first, readers[b].last);
    next.done_in_order(sweep, b, [&](std::size_t c, const double*) { order.push_back(c); });
  }
  REQUIRE(order.size() == 19);
  for (std::size_t c = 0; c < 19; ++c) CHECK(order[c] == c);
  std::vector<std::size_t> last;
  next.write_when_read([](std::size_t, std::size_t) { return true; },
                       [&](std::size_t c, const double*) { last.push_back(c); });
  CHECK(last == std::vector<std::size_t>{19});
}

// The threads' shares of the force kernel's blocks follow measured time.
#include <doctest/doctest.h>

#include <omp.h>

#include <algorithm>
#include <vector>

#include "engine/work_split.hpp"

using namespace plugflow;

namespace {
// Time thread t would take for its share, if unit u costs cost[u].
double share_time(const WorkSplit& split, int t, const std::vector<double>& cost) {
  double s = 0.0;
  for (std::size_t u = split.first(t); u < split.last(t); ++u) s += cost[u];
  return s;
}

// Runs `calls` calls of a loop whose units cost `cost`, recording each
// share's time as the threads would.
void run_calls(WorkSplit& split, int threads, const std::vector<double>& cost, int calls) {
  for (int c = 0; c < calls; ++c) {
    split.prepare(threads, cost.size());
    for (int t = 0; t < threads; ++t) split.record(t, share_time(split, t, cost));
    split.update();
  }
}

// Every unit in exactly one share, shares in thread order.
void check_partition(const WorkSplit& split, int threads, std::size_t units) {
  CHECK(split.first(0) == 0);
  CHECK(split.last(threads - 1) == units);
  for (int t = 0; t + 1 < threads; ++t) CHECK(split.last(t) == split.first(t + 1));
  for (int t = 0; t < threads; ++t) CHECK(split.first(t) <= split.last(t));
}
}  // namespace

TEST_CASE("work split: starts equal, moves to equal times when the first half costs twice as much") {
  const std::size_t units = 80;
  std::vector<double> cost(units, 1.0);
  for (std::size_t u = 0; u < units / 2; ++u) cost[u] = 2.0;  // the base's blocks
  WorkSplit split;
  split.prepare(2, units);
  CHECK(split.first(1) == 40);
  run_calls(split, 2, cost, 40 * WorkSplit::kWindow);
  check_partition(split, 2, units);
  // Equal times: 2 b = 40 * 2 + ... solve 2 b = 2 * 40 - 2 b + 40 for b < 40: b = 30.
  CHECK(split.bound(1) == doctest::Approx(30.0).epsilon(0.01));
  const double t0 = share_time(split, 0, cost), t1 = share_time(split, 1, cost);
  // Whole units: the times differ by at most one unit's cost (2 of 120).
  CHECK(std::abs(t0 - t1) <= 2.0);
}

TEST_CASE("work split: uniform cost stays equal; three threads; a new team or unit count starts over") {
  std::vector<double> uniform(90, 1.0);
  WorkSplit split;
  run_calls(split, 3, uniform, 10 * WorkSplit::kWindow);
  check_partition(split, 3, 90);
  CHECK(split.first(1) == 30);
  CHECK(split.first(2) == 60);

  std::vector<double> steep(90);
  for (std::size_t u = 0; u < steep.size(); ++u) steep[u] = 1.0 + static_cast<double>(u);  // costs rise along the store
  run_calls(split, 3, steep, 60 * WorkSplit::kWindow);
  check_partition(split, 3, 90);
  const double a = share_time(split, 0, steep), b = share_time(split, 1, steep), c = share_time(split, 2, steep);
  const double total = a + b + c;
  for (double s : {a, b, c}) CHECK(std::abs(s - total / 3) <= 90.0);  // within one unit's largest cost
  CHECK(split.last(0) > split.last(1) - split.first(1));  // the cheap first units: the widest share

  split.prepare(2, 90);  // a new team
  CHECK(split.first(1) == 45);
  split.prepare(2, 50);  // a new unit count
  CHECK(split.first(1) == 25);
  check_partition(split, 2, 50);
}

TEST_CASE("work split: one thread takes everything; an idle thread's empty share is not lost") {
  WorkSplit one;
  run_calls(one, 1, std::vector<double>(7, 1.0), 3 * WorkSplit::kWindow);
  CHECK(one.first(0) == 0);
  CHECK(one.last(0) == 7);

  // Nearly all the cost in the last unit: the second share shrinks to it
  // but the partition stays whole.
  std::vector<double> spike(10, 1e-6);
  spike[9] = 1.0;
  WorkSplit split;
  run_calls(split, 2, spike, 40 * WorkSplit::kWindow);
  check_partition(split, 2, 10);
  CHECK(split.first(1) >= 8);
}

TEST_CASE("share claims: every unit taken exactly once, owners from the front, helpers from the back") {
  WorkSplit split;
  split.prepare(2, 100);
  ShareClaims claims;
  claims.reset(split, 2);
  // One thread alone: its own share in order, then the other's from the back.
  std::vector<std::size_t> order;
  for (std::size_t u; (u = claims.take_front(0)) != ShareClaims::kNone;) order.push_back(u);
  for (std::size_t u; (u = claims.take_back(1)) != ShareClaims::kNone;) order.push_back(u);
  REQUIRE(order.size() == 100);
  for (std::size_t k = 0; k < 50; ++k) CHECK(order[k] == k);
  for (std::size_t k = 50; k < 100; ++k) CHECK(order[k] == 149 - k);
  CHECK(claims.take_front(1) == ShareClaims::kNone);

  // Two threads racing on both shares, many times over: no unit lost or taken twice.
  for (int round = 0; round < 200; ++round) {
    split.prepare(2, 2000);
    claims.reset(split, 2);
    std::vector<int> taken(2000, 0);
#pragma omp parallel num_threads(2)
    {
      const int me = omp_get_thread_num(), other = 1 - me;
      for (std::size_t u; (u = claims.take_front(me)) != ShareClaims::kNone;) {
#pragma omp atomic
        ++taken[u];
      }
      for (std::size_t u; (u = claims.take_back(other)) != ShareClaims::kNone;) {
#pragma omp atomic
        ++taken[u];
      }
    }
    CHECK(std::count(taken.begin(), taken.end(), 1) == 2000);
  }
}

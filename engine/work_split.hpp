#pragma once
// Contiguous shares of a loop over work units (the force kernel's blocks),
// one per thread, moved by the time each thread took: a static split that
// balances itself.
//
// Why: the store is in cell order, so the first thread's half holds the
// grains on the rough base, denser and with more contacts per grain, and a
// 50/50 split of the blocks left it 15 to 35% slower than the second
// (chute_20000, 2 threads); the step waits for the slower. Counts known
// before the step (padded slots) did not predict it (bench/README.md), so
// the split follows measured time instead.
//
// How: each share's time per unit is taken as uniform over the share; over
// kWindow calls the times add up, and the bounds then move halfway towards
// those that would have given every thread the same time. Shares stay
// contiguous (each core keeps most of its grains in cache) and none is
// left empty.
//
// The split decides only which thread runs a unit, never what a unit
// computes or the order in which per-unit results are combined, so results
// stay bitwise independent of it and of the thread count.
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace plugflow {

class WorkSplit {
 public:
  static constexpr int kWindow = 8;  // calls summed before the bounds move (the machine's noise is per call)

  // Before each call, once, with the team's size: a new team size or unit
  // count starts again from equal shares.
  void prepare(int threads, std::size_t units) {
    if (threads != threads_ || units != units_) {
      threads_ = threads;
      units_ = units;
      bound_.assign(threads + 1, 0.0);
      for (int t = 0; t <= threads; ++t) bound_[t] = static_cast<double>(units) * t / threads;
      seconds_.assign(threads, 0.0);
      calls_ = 0;
    }
  }
  // The share [first, last) of thread t.
  std::size_t first(int t) const { return rounded(t); }
  std::size_t last(int t) const { return rounded(t + 1); }

  // Thread t's time for its share of this call (each thread its own slot).
  void record(int t, double seconds) { seconds_[t] += seconds; }

  // After the team has joined: every kWindow calls, move the bounds.
  void update() {
    if (++calls_ < kWindow || threads_ < 2) return;
    calls_ = 0;
    double total = 0.0;
    for (double s : seconds_) total += s;
    if (!(total > 0.0)) return;
    // Cumulative time at each current bound, then the unit at which it
    // reaches t / threads of the total (linear within a share).
    std::vector<double>& target = target_;  // kept: a step allocates nothing
    target.assign(threads_ + 1, 0.0);
    target[threads_] = static_cast<double>(units_);
    int share = 0;
    double before = 0.0;  // time of the shares left of `share`
    for (int t = 1; t < threads_; ++t) {
      const double wanted = total * t / threads_;
      while (share < threads_ - 1 && before + seconds_[share] < wanted) before += seconds_[share++];
      const double width = bound_[share + 1] - bound_[share];
      const double into = seconds_[share] > 0.0 ? (wanted - before) / seconds_[share] : 0.5;
      target[t] = bound_[share] + std::clamp(into, 0.0, 1.0) * width;
    }
    for (int t = 1; t < threads_; ++t) bound_[t] = 0.5 * (bound_[t] + target[t]);
    // Every share keeps at least one unit (when there are enough): an
    // empty share measures nothing to steer by.
    if (units_ >= static_cast<std::size_t>(threads_)) {
      for (int t = 1; t < threads_; ++t) bound_[t] = std::max(bound_[t], bound_[t - 1] + 1.0);
      for (int t = threads_ - 1; t >= 1; --t) bound_[t] = std::min(bound_[t], bound_[t + 1] - 1.0);
    }
    std::fill(seconds_.begin(), seconds_.end(), 0.0);
  }

  // The bound between thread t - 1 and thread t, in units (for tests and benches).
  double bound(int t) const { return bound_[t]; }

 private:
  std::size_t rounded(int t) const {
    return std::min(units_, static_cast<std::size_t>(bound_[t] + 0.5));
  }
  int threads_ = 0;
  std::size_t units_ = 0;
  std::vector<double> bound_;
  std::vector<double> seconds_;
  std::vector<double> target_;
  int calls_ = 0;
};

// The units of each thread's share of a WorkSplit, claimed one at a time:
// the owner from the front, and a thread whose own share is done from the
// back of the others' (the split follows the last calls' times, and the
// two cores of a shared machine change speed from call to call). As with
// the split, who runs a unit never changes what it computes.
class ShareClaims {
 public:
  static constexpr std::size_t kNone = ~std::size_t{0};

  // Once per call, before any claim (in a single construct, then a
  // barrier); allocates only when the team grows.
  void reset(const WorkSplit& split, int threads) {
    if (threads > capacity_) {
      shares_ = std::make_unique<Share[]>(threads);
      capacity_ = threads;
    }
    for (int t = 0; t < threads; ++t)
      shares_[t].range.store(pack(split.first(t), split.last(t)), std::memory_order_relaxed);
  }
  std::size_t take_front(int t) { return take(t, true); }
  std::size_t take_back(int t) { return take(t, false); }

 private:
  struct alignas(64) Share {
    std::atomic<std::uint64_t> range{0};  // front in the low 32 bits, back (one past) in the high
  };
  static std::uint64_t pack(std::size_t front, std::size_t back) {
    return static_cast<std::uint64_t>(front) | static_cast<std::uint64_t>(back) << 32;
  }
  std::size_t take(int t, bool front_end) {
    std::atomic<std::uint64_t>& range = shares_[t].range;
    std::uint64_t now = range.load(std::memory_order_relaxed);
    for (;;) {
      const std::size_t front = now & 0xffffffffu, back = now >> 32;
      if (front >= back) return kNone;
      const std::uint64_t next = front_end ? pack(front + 1, back) : pack(front, back - 1);
      if (range.compare_exchange_weak(now, next, std::memory_order_acq_rel, std::memory_order_relaxed))
        return front_end ? front : back - 1;
    }
  }
  std::unique_ptr<Share[]> shares_;
  int capacity_ = 0;
};

}  // namespace plugflow

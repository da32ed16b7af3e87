// The time a cache line takes from one CPU to another: two threads, pinned
// to CPUs A and B (default the first and the last), pass one atomic back and
// forth; half the round trip is the one-way latency. Every cache line one
// thread of the force kernel writes and the other reads (the records of
// the grains at the boundary between the two threads' shares) pays it, so
// a 2-thread run's speed-up depends on it. On the shared machines here the
// hypervisor places the two vCPUs differently from hour to hour: 85 ns and
// 234 ns were measured on the same machine (bench/README.md, session 16).
//
//   build/bench/core_to_core [A B]
#include <pthread.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

namespace {

bool pin(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return pthread_setaffinity_np(pthread_self(), sizeof set, &set) == 0;
}

// One-way nanoseconds over `trips` round trips between CPUs a and b.
double one_way_ns(int a, int b, int trips) {
  alignas(64) static std::atomic<int> ball{0};
  ball.store(0);
  std::atomic<bool> pinned{true};
  std::thread partner([&] {
    if (!pin(b)) pinned = false;
    for (int i = 0; i < trips; ++i) {
      while (ball.load(std::memory_order_acquire) != 2 * i + 1) {
      }
      ball.store(2 * i + 2, std::memory_order_release);
    }
  });
  if (!pin(a)) pinned = false;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < trips; ++i) {
    ball.store(2 * i + 1, std::memory_order_release);
    while (ball.load(std::memory_order_acquire) != 2 * i + 2) {
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  partner.join();
  return pinned ? seconds / trips * 1e9 / 2 : -1.0;
}

}  // namespace

int main(int argc, char** argv) {
  const long cpus = sysconf(_SC_NPROCESSORS_ONLN);
  if (cpus < 2) {
    std::puts("core to core: one CPU");
    return 0;
  }
  const int a = argc > 2 ? std::atoi(argv[1]) : 0;
  const int b = argc > 2 ? std::atoi(argv[2]) : static_cast<int>(cpus - 1);
  double best = 1e300;
  for (int run = 0; run < 3; ++run) {
    const double ns = one_way_ns(a, b, 200000);
    if (ns < 0) {
      std::printf("core to core: cannot pin to cpu %d and cpu %d\n", a, b);
      return 2;
    }
    best = std::min(best, ns);
  }
  std::printf("core to core: %.0f ns one way, cpu %d to cpu %d (best of 3 x 200000 round trips)\n", best, a, b);
  return 0;
}

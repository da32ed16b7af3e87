// A step allocates nothing (issue 5): between neighbour-list rebuilds the
// force loop, the integrator and the health checks reuse their buffers. The
// test binary counts every operator new, and the huge-page arena counts its
// blocks (engine/huge_page_arena.hpp); a window of steps without a rebuild
// must leave both counts unchanged, threaded or not.
#include <doctest/doctest.h>

#include <omp.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "engine/huge_page_arena.hpp"
#include "engine/parallel.hpp"
#include "sim_fixtures.hpp"

namespace {
std::atomic<long> g_allocations{0};

void* counted(std::size_t size, std::size_t align) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  void* p = align > alignof(std::max_align_t) ? std::aligned_alloc(align, (size + align - 1) / align * align)
                                              : std::malloc(size ? size : 1);
  if (!p) throw std::bad_alloc();
  return p;
}
}  // namespace

void* operator new(std::size_t size) { return counted(size, 0); }
void* operator new[](std::size_t size) { return counted(size, 0); }
void* operator new(std::size_t size, std::align_val_t a) { return counted(size, static_cast<std::size_t>(a)); }
void* operator new[](std::size_t size, std::align_val_t a) { return counted(size, static_cast<std::size_t>(a)); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

using namespace plugflow;
using namespace plugflow::testing;

TEST_CASE("no allocation: steps between list rebuilds allocate nothing, on 1 and 2 threads, with cohesion") {
  const std::size_t threshold = parallel_threshold();
  parallel_threshold() = 0;  // the threaded paths even on this small pile
  for (int threads : {1, 2}) {
    for (double cohesion : {0.0, 0.8}) {
      CAPTURE(threads);
      CAPTURE(cohesion);
      omp_set_num_threads(threads);
      Simulation sim = falling_pile(400, cohesion);
      sim.settings.angle_deg = 0.0;  // a pile that settles, so that windows without a rebuild occur
      sim.setup();
      while (sim.time() < 2.0) sim.advance(sim.step % 100 == 0);  // settles; buffers reach their sizes
      // Windows of 200 steps, one measuring step in each (as an observables
      // row would); only a window without a rebuild counts.
      int clean_windows = 0;
      for (int window = 0; window < 40 && clean_windows < 3; ++window) {
        const std::int64_t builds = sim.list.builds();
        const long before = g_allocations.load();
        const std::size_t arena_before = huge_pages::usage().allocations;
        for (int k = 0; k < 200; ++k) sim.advance(k == 100);
        const long allocated =
            g_allocations.load() - before + static_cast<long>(huge_pages::usage().allocations - arena_before);
        if (sim.list.builds() != builds) continue;
        ++clean_windows;
        CHECK(allocated == 0);
      }
      CHECK(clean_windows == 3);
    }
  }
  omp_set_num_threads(omp_get_num_procs());
  parallel_threshold() = threshold;
}

// Two force kernels side by side in one process: this tree's
// engine/force_loop.cpp (A) and another tree's (B, e.g. a git worktree of an
// earlier commit), each advancing its own copy of the same state, step by
// step in turn. On this shared machine whole runs differ by 10 to 50% with
// the neighbours' load and between the two cores; steps taken in turn see
// the same load, so the ratio of their per-step times is what a kernel
// change is worth.
//
//   cmake -B build -DPLUGFLOW_AB_DIR=/path/to/other/tree && cmake --build build --target kernel_ab
//   OMP_NUM_THREADS=1 build/bench/kernel_ab SCENE.toml [STEPS] [--warm W] [--b-small-pages]
//
// --b-small-pages: B's copy of the state and its kernel's buffers in
// ordinary 4 KiB pages, A's in huge pages (engine/huge_page_arena.hpp);
// with B a tree whose force_loop.cpp is A's, the ratio is what the huge
// pages are worth.
//
// B's force_loop.cpp is compiled with compute_forces, release_force_buffers
// and the simd8 namespace renamed, against this tree's headers
// (bench/CMakeLists.txt; -DPLUGFLOW_AB_OWN_HEADERS=ON for B's own), so the
// two differ only in the kernel: the list, store and integrator are this
// tree's. B's request lacks the fields this tree added at its end. The scene must import a LAMMPS
// data file. Prints the p10 and median ns per grain-step of each and the
// ratio B / A of the per-step times (median over steps), and whether the
// two trajectories stayed bitwise equal.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "engine/huge_page_arena.hpp"
#include "engine/scene_setup.hpp"
#include "io/input_error.hpp"
#include "io/lammps_data.hpp"
#include "io/scene_toml.hpp"

namespace plugflow {
EnergyTally compute_forces_b(GrainStore& grains, NeighbourList& list, const Box& box, const ContactParams& params,
                             const ForceRequest& request);
}

using namespace plugflow;

namespace {
using Kernel = EnergyTally (*)(GrainStore&, NeighbourList&, const Box&, const ContactParams&, const ForceRequest&);

// One step as Simulation::advance takes it between outputs (the opening
// kick and drift already taken by the previous evaluation).
double timed_step(Simulation& sim, Kernel kernel, bool& beyond_skin, bool in_huge_pages = true) {
  huge_pages::enable(in_huge_pages);  // for the buffers the kernel allocates on its first call
  ++sim.step;
  ForceRequest r;
  r.dt = sim.settings.dt;
  sim.gravity_vector(r.gravity);
  r.step = sim.step;
  r.kick = true;
  r.drift_next = true;
  r.skin = sim.settings.skin;
  r.moved = 0.0;  // only the evaluations' own drifts move the grains here
  r.records = &sim.records;  // a kernel before session 14 ignores them and keeps its store up to date
  const auto t0 = std::chrono::steady_clock::now();
  const EnergyTally tally = kernel(sim.grains, sim.list, sim.box, sim.params, r);
  const auto t1 = std::chrono::steady_clock::now();
  huge_pages::enable(true);
  beyond_skin = tally.beyond_skin;
  return std::chrono::duration<double, std::nano>(t1 - t0).count();
}

double quantile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: kernel_ab SCENE.toml [STEPS] [--warm W] [--b-small-pages]\n");
    return 2;
  }
  std::int64_t steps = -1, warm = 20;
  bool b_huge = true;
  for (int k = 2; k < argc; ++k) {
    if (std::strcmp(argv[k], "--warm") == 0 && k + 1 < argc) warm = std::stoll(argv[++k]);
    else if (std::strcmp(argv[k], "--b-small-pages") == 0) b_huge = false;
    else steps = std::stoll(argv[k]);
  }
  try {
    const Scene scene = read_scene(argv[1]).scene;
    if (!scene.imports_grains()) {
      std::fprintf(stderr, "kernel_ab: %s: wanted a scene with initial.lammps_data\n", argv[1]);
      return 2;
    }
    if (steps < 0) steps = scene.steps;
    LammpsData data = read_lammps_data(scene.lammps_data, scene.frozen_types);
    Simulation a = simulation_from_grains(scene, std::move(data.grains), data.box);
    a.setup();
    a.advance(false, nullptr, true);  // from here on each evaluation takes the next kick and drift
    huge_pages::enable(b_huge);
    a.records.write_back(a.grains, a.list.flow);  // B may be a kernel that reads the store
    Simulation b = a;
    huge_pages::enable(true);
    std::vector<double> ta, tb, ratio;
    const double grains = static_cast<double>(a.grains.size());
    std::int64_t taken = 0;
    for (std::int64_t k = 0; k < warm + steps; ++k) {
      bool far_a = false, far_b = false;
      const bool a_first = k % 2 == 0;  // neither always runs on the other's warm cache
      double na, nb;
      if (a_first) {
        na = timed_step(a, compute_forces, far_a);
        nb = timed_step(b, compute_forces_b, far_b, b_huge);
      } else {
        nb = timed_step(b, compute_forces_b, far_b, b_huge);
        na = timed_step(a, compute_forces, far_a);
      }
      if (far_a || far_b) break;  // the next step needs a list rebuild: compare kernels, not builds
      if (k < warm) continue;
      ta.push_back(na / grains);
      tb.push_back(nb / grains);
      ratio.push_back(nb / na);
      ++taken;
    }
    a.records.write_back(a.grains, a.list.flow);  // a kernel since session 14 leaves the state in the records
    b.records.write_back(b.grains, b.list.flow);
    const bool same = a.grains.x == b.grains.x && a.grains.vx == b.grains.vx && a.grains.wz == b.grains.wz;
    std::printf("%s: %.0f grains, %d threads, %lld steps each: ns per grain-step A p10 %.2f median %.2f, "
                "B p10 %.2f median %.2f; B / A per step: median %.4f (p25 %.4f, p75 %.4f); trajectories %s\n",
                argv[1], grains, omp_get_max_threads(), static_cast<long long>(taken), quantile(ta, 0.1),
                quantile(ta, 0.5), quantile(tb, 0.1), quantile(tb, 0.5), quantile(ratio, 0.5), quantile(ratio, 0.25),
                quantile(ratio, 0.75), same ? "bitwise equal" : "differ");
  } catch (const InputError& e) {
    std::fprintf(stderr, "kernel_ab: %s\n", e.what());
    return 2;
  }
  return 0;
}

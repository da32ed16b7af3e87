// Checkpoint write and read time and size for chute-sized states (issue 3):
// N grains on a simple cubic lattice squeezed to spacing 0.999, so every
// grain has 6 contacts (3 per grain in the history table; a flowing chute
// has about 1.7), advanced a few steps so the tangential history is filled.
//
//   build/bench/checkpoint_speed [N ...] [--dir DIR]    (default N: 42000 125000)
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "io/checkpoint.hpp"

using namespace plugflow;

namespace {
double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

Simulation lattice_chute(std::size_t n) {
  const double s = 0.999;
  const int nx = 40, ny = 10;
  Simulation sim;
  sim.box = Box{nx * s, ny * s};
  sim.settings.angle_deg = 22.0;
  sim.params.cohesion_A = 0.8;
  std::int64_t id = 1;
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t layer = k / (nx * ny), in = k % (nx * ny);
    sim.grains.add(id++, (static_cast<double>(in % nx) + 0.5) * s, (static_cast<double>(in / nx) + 0.5) * s,
                   static_cast<double>(layer) * s, 0.5, 1.0, layer == 0, layer == 0 ? 2 : 1);
  }
  sim.setup();
  for (int k = 0; k < 3; ++k) sim.advance();
  return sim;
}
}  // namespace

int main(int argc, char** argv) {
  std::vector<std::size_t> sizes;
  std::string dir = std::filesystem::temp_directory_path().string();
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "--dir") == 0 && k + 1 < argc) dir = argv[++k];
    else sizes.push_back(std::stoul(argv[k]));
  }
  if (sizes.empty()) sizes = {42000, 125000};
  std::printf("# checkpoint write/read, %d threads, folder %s\n", omp_get_max_threads(), dir.c_str());
  std::printf("%10s %10s %12s %12s %14s %10s %10s %10s\n", "grains", "contacts", "size MiB", "bytes/grain",
              "state bytes/g", "capture s", "write s", "read s");
  for (std::size_t n : sizes) {
    Simulation sim = lattice_chute(n);
    const std::string path = dir + "/plugflow_bench_checkpoint.pfck";
    double t0 = now();
    const CheckpointState state = capture_checkpoint(sim, "scene");
    double t1 = now();
    write_checkpoint(path, state);  // includes fsync of file and folder
    double t2 = now();
    const CheckpointState back = read_checkpoint(path);
    double t3 = now();
    // The state itself: every grain field plus one history record per contact.
    double field_bytes = 0;
    sim.grains.for_each_field([&](std::string_view, auto& f) { field_bytes += static_cast<double>(sizeof(f[0])); });
    const double state_bytes =
        field_bytes + static_cast<double>(sizeof(ContactRecord) * state.contacts.size()) / static_cast<double>(n);
    const double size = static_cast<double>(std::filesystem::file_size(path));
    std::printf("%10zu %10zu %12.2f %12.1f %14.1f %10.3f %10.3f %10.3f\n", n, state.contacts.size(), size / 1048576.0,
                size / static_cast<double>(n), state_bytes, t1 - t0, t2 - t1, t3 - t2);
    std::filesystem::remove(path);
    if (back.grains.size() != n) return 1;
  }
  return 0;
}

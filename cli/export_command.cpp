// plugflow export-lammps: a run's state as a LAMMPS data file (atom_style
// sphere, with Velocities), the common starting point for plugflow and LAMMPS
// benchmarks (bench/vs_lammps.sh) and for handing a state to other tools.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <limits>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "io/checkpoint.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"
#include "io/lammps_data.hpp"

namespace fs = std::filesystem;

namespace plugflow {

namespace {

struct ExportedState {
  GrainStore grains;
  Box box;
  std::int64_t step = 0;
  std::string source;
};

ExportedState from_checkpoint(const std::string& dir) {
  const std::vector<std::string> candidates = list_checkpoints(dir);
  if (candidates.empty()) throw InputError(dir + "/checkpoints: no checkpoint to export (the run was never checkpointed)");
  for (const std::string& path : candidates) {
    try {
      CheckpointState state = read_checkpoint(path);
      return {std::move(state.grains), state.box, state.step, path};
    } catch (const CheckpointError& e) {
      if (e.foreign) throw InputError(e.what());
      std::cerr << "plugflow export-lammps: warning: skipping " << e.what() << "\n";
    }
  }
  throw InputError(dir + "/checkpoints: no valid checkpoint (all " + std::to_string(candidates.size()) +
                   " are damaged)");
}

// Row `frame` of /particles/grains/<element>/value, an array [frames, n, width].
template <class T>
std::vector<T> read_frame_rows(hid_t grains, const std::string& element, hsize_t frame, hsize_t n, hsize_t width,
                               hid_t type, const std::string& path) {
  using hdf5::checked;
  using hdf5::Handle;
  const std::string what = "/particles/grains/" + element + "/value";
  Handle ds = checked(H5Dopen2(grains, (element + "/value").c_str(), H5P_DEFAULT), H5Dclose, path,
                      "no dataset " + what);
  Handle fspace = checked(H5Dget_space(ds.get()), H5Sclose, path, "cannot get dataspace of " + what);
  const int rank = H5Sget_simple_extent_ndims(fspace.get());
  if (rank != (width > 1 ? 3 : 2)) hdf5::fail(path, what + " has rank " + std::to_string(rank));
  std::vector<T> out(n * width);
  const hsize_t start[3] = {frame, 0, 0}, count[3] = {1, n, width};
  checked(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start, nullptr, count, nullptr), path,
          "cannot select a frame of " + what);
  const hsize_t mcount[1] = {n * width};
  Handle mspace = checked(H5Screate_simple(1, mcount, nullptr), H5Sclose, path, "cannot create dataspace");
  checked(H5Dread(ds.get(), type, mspace.get(), fspace.get(), H5P_DEFAULT, out.data()), path, "cannot read " + what);
  return out;
}

// The last complete frame of DIR/dump.h5 (every element has it, with the same
// step). The dump has no radius or mass: the SPEC 1 grain (d = 1, m = 1).
ExportedState from_dump(const std::string& dir) {
  using hdf5::checked;
  using hdf5::Handle;
  const std::string path = dir + "/dump.h5";
  if (!fs::exists(path)) throw InputError(path + ": no dump to export (missing file)");
  try {
    hdf5::QuietErrors quiet;
    Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT), H5Fclose);
    if (!file.valid()) file = Handle(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!file.valid()) hdf5::fail(path, "cannot open as HDF5");
    Handle grains = checked(H5Gopen2(file.get(), "/particles/grains", H5P_DEFAULT), H5Gclose, path,
                            "no group /particles/grains");
    const std::vector<std::string> elements = {"position", "velocity", "omega", "id", "image", "frozen"};
    hsize_t frames = std::numeric_limits<hsize_t>::max(), n = 0;
    std::vector<std::vector<std::int64_t>> steps;
    for (const std::string& e : elements) {
      Handle value = checked(H5Dopen2(grains.get(), (e + "/value").c_str(), H5P_DEFAULT), H5Dclose, path,
                             "no dataset /particles/grains/" + e + "/value");
      Handle step = checked(H5Dopen2(grains.get(), (e + "/step").c_str(), H5P_DEFAULT), H5Dclose, path,
                            "no dataset /particles/grains/" + e + "/step");
      Handle space = checked(H5Dget_space(value.get()), H5Sclose, path, "cannot get dataspace");
      hsize_t dims[3] = {0, 0, 0};
      H5Sget_simple_extent_dims(space.get(), dims, nullptr);
      n = dims[1];
      const hsize_t rows = std::min(dims[0], hdf5::extent0(step.get(), path, e + "/step"));
      frames = std::min(frames, rows);
      steps.push_back(hdf5::read_rows<std::int64_t>(step.get(), rows, H5T_NATIVE_INT64, path, e + "/step"));
    }
    // The longest prefix in which every element has the same step.
    hsize_t complete = 0;
    while (complete < frames &&
           std::all_of(steps.begin(), steps.end(), [&](const auto& s) { return s[complete] == steps[0][complete]; }))
      ++complete;
    if (complete == 0) throw InputError(path + ": no complete frame to export");
    const hsize_t k = complete - 1;
    const auto pos = read_frame_rows<double>(grains.get(), "position", k, n, 3, H5T_NATIVE_DOUBLE, path);
    const auto vel = read_frame_rows<double>(grains.get(), "velocity", k, n, 3, H5T_NATIVE_DOUBLE, path);
    const auto omega = read_frame_rows<double>(grains.get(), "omega", k, n, 3, H5T_NATIVE_DOUBLE, path);
    const auto ids = read_frame_rows<std::int64_t>(grains.get(), "id", k, n, 1, H5T_NATIVE_INT64, path);
    const auto image = read_frame_rows<std::int32_t>(grains.get(), "image", k, n, 3, H5T_NATIVE_INT32, path);
    const auto frozen = read_frame_rows<std::uint8_t>(grains.get(), "frozen", k, n, 1, H5T_NATIVE_UINT8, path);
    Handle edges_ds = checked(H5Dopen2(grains.get(), "box/edges", H5P_DEFAULT), H5Dclose, path,
                              "no dataset /particles/grains/box/edges");
    double edges[3] = {0, 0, 0};
    checked(H5Dread(edges_ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, edges), path,
            "cannot read box/edges");
    ExportedState out;
    out.box = Box{edges[0], edges[1]};
    out.step = steps[0][k];
    out.source = path + " frame " + std::to_string(k);
    for (hsize_t i = 0; i < n; ++i) {
      const std::size_t j = out.grains.add(ids[i], pos[3 * i], pos[3 * i + 1], pos[3 * i + 2], 0.5, 1.0, frozen[i] != 0);
      out.grains.vx[j] = vel[3 * i], out.grains.vy[j] = vel[3 * i + 1], out.grains.vz[j] = vel[3 * i + 2];
      out.grains.wx[j] = omega[3 * i], out.grains.wy[j] = omega[3 * i + 1], out.grains.wz[j] = omega[3 * i + 2];
      out.grains.image_x[j] = image[3 * i], out.grains.image_y[j] = image[3 * i + 1];
    }
    return out;
  } catch (const std::runtime_error& e) {
    if (dynamic_cast<const InputError*>(&e)) throw;
    throw InputError(e.what());
  }
}

}  // namespace

int export_lammps_command(const ExportOptions& o) {
  try {
    if (!fs::is_directory(o.run_dir)) throw InputError(o.run_dir + ": no such run directory");
    if (o.frame != "checkpoint" && o.frame != "last")
      throw InputError("--frame " + o.frame + ": expected `checkpoint` (the newest valid checkpoint) or `last` (the "
                       "last complete frame of dump.h5)");
    ExportedState s = o.frame == "checkpoint" ? from_checkpoint(o.run_dir) : from_dump(o.run_dir);
    GrainStore& g = s.grains;
    // Storage order follows the cell sort; a data file reads best in id order.
    std::vector<std::size_t> order(g.size());
    std::iota(order.begin(), order.end(), std::size_t{0});
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return g.id[a] < g.id[b]; });
    g.permute(order);
    double zmin = 0.0, zmax = 0.0;
    for (std::size_t i = 0; i < g.size(); ++i) {
      g.type[i] = g.frozen[i] ? 2 : 1;  // LAMMPS picks the frozen base out by type (fix freeze)
      if (g.frozen[i]) g.vx[i] = g.vy[i] = g.vz[i] = g.wx[i] = g.wy[i] = g.wz[i] = 0.0;
      zmin = i == 0 ? g.z[i] : std::min(zmin, g.z[i]);
      zmax = i == 0 ? g.z[i] : std::max(zmax, g.z[i]);
    }
    // A fixed z boundary in LAMMPS drops grains that leave it: room below the
    // base and well above the surface for grains thrown up by the flow.
    const double zlo = std::floor(zmin) - 5.0, zhi = std::ceil(zmax) + 50.0;
    write_lammps_data(o.out_file, g, s.box, zlo, zhi);
    std::cerr << "plugflow export-lammps: " << o.out_file << ": " << g.size() << " grains (" << g.size() - g.mobile_count()
              << " frozen, type 2) at step " << s.step << " from " << s.source << "\n";
    return 0;
  } catch (const InputError& e) {
    std::cerr << "plugflow export-lammps: " << e.what() << "\n";
    return 2;
  } catch (const std::system_error& e) {
    std::cerr << "plugflow export-lammps: I/O error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace plugflow

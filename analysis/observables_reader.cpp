#include "analysis/observables_reader.hpp"

#include <hdf5.h>

#include <algorithm>
#include <filesystem>

#include "io/h5md_writer.hpp"
#include "io/hdf5_read.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"

namespace plugflow::analysis {
namespace {

// HDF5's own error printing stays off while one is alive (we report our own).
using QuietHdf5 = hdf5::QuietErrors;

using hdf5::Handle;
using hdf5::row_width;

// Why a dataset is looked for, in the messages of a missing one.
const char* const kWhy = "not a plugflow dump, or one from another version";

Handle open_dump(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such dump (expected the dump.h5 of a plugflow run)");
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);  // already open plain in this process
  if (f < 0) throw InputError(path + ": cannot open as HDF5 (not a plugflow dump, or damaged)");
  return Handle(f, H5Fclose);
}

// Dataset `link` ("observables/x/value") of the dump, and its rows.
Handle open_dataset(hid_t file, const std::string& path, const std::string& link) {
  return hdf5::open_dataset(file, path, "/" + link, kWhy);
}
std::vector<hsize_t> dims_of(hid_t ds, const std::string& path, const std::string& link) {
  return hdf5::dims_of(ds, path, "/" + link);
}
void read_rows(hid_t ds, const std::string& path, const std::string& link, hsize_t first, hsize_t count,
               hid_t mem_type, void* out) {
  hdf5::read_rows(ds, path, "/" + link, first, count, mem_type, out);
}

}  // namespace

const std::vector<double>& ObservableTable::operator[](const std::string& name) const {
  const auto it = values.find(name);
  if (it == values.end()) throw InputError(path + ": observable " + name + " was not read");
  return it->second;
}

std::size_t GrainFrame::mobile() const {
  return static_cast<std::size_t>(std::count(frozen.begin(), frozen.end(), std::uint8_t{0}));
}

ObservableTable read_observables(const std::string& dump_path, const std::vector<std::string>& names) {
  QuietHdf5 quiet;
  Handle file = open_dump(dump_path);  // first: its message says what was expected
  const std::size_t rows = H5mdWriter::complete_entries(dump_path).observable_rows;
  ObservableTable out;
  out.path = dump_path;
  out.step.resize(rows);
  out.time.resize(rows);
  bool have_index = false;
  for (const std::string& name : names) {
    const std::string group = "observables/" + name;
    if (H5Lexists(file.get(), "observables", H5P_DEFAULT) <= 0 ||
        H5Lexists(file.get(), group.c_str(), H5P_DEFAULT) <= 0)
      throw InputError(dump_path + ": has no observable /" + group +
                       " (expected a field of Observables, e.g. kinetic_translational)");
    Handle value = open_dataset(file.get(), dump_path, group + "/value");
    std::vector<double>& column = out.values[name];
    column.resize(rows);
    read_rows(value.get(), dump_path, group + "/value", 0, rows, H5T_NATIVE_DOUBLE, column.data());
    if (!have_index) {
      Handle step = open_dataset(file.get(), dump_path, group + "/step");
      Handle time = open_dataset(file.get(), dump_path, group + "/time");
      read_rows(step.get(), dump_path, group + "/step", 0, rows, H5T_NATIVE_INT64, out.step.data());
      read_rows(time.get(), dump_path, group + "/time", 0, rows, H5T_NATIVE_DOUBLE, out.time.data());
      have_index = true;
    }
  }
  if (!have_index) {  // no field asked: still give step and time (angle_deg is always there)
    Handle step = open_dataset(file.get(), dump_path, "observables/angle_deg/step");
    Handle time = open_dataset(file.get(), dump_path, "observables/angle_deg/time");
    read_rows(step.get(), dump_path, "observables/angle_deg/step", 0, rows, H5T_NATIVE_INT64, out.step.data());
    read_rows(time.get(), dump_path, "observables/angle_deg/time", 0, rows, H5T_NATIVE_DOUBLE, out.time.data());
  }
  return out;
}

FrameIndex read_frame_index(const std::string& dump_path) {
  QuietHdf5 quiet;
  Handle file = open_dump(dump_path);  // first: its message says what was expected
  const std::size_t frames = H5mdWriter::complete_entries(dump_path).frames;
  FrameIndex out;
  out.step.resize(frames);
  out.time.resize(frames);
  Handle step = open_dataset(file.get(), dump_path, "particles/grains/position/step");
  Handle time = open_dataset(file.get(), dump_path, "particles/grains/position/time");
  read_rows(step.get(), dump_path, "particles/grains/position/step", 0, frames, H5T_NATIVE_INT64, out.step.data());
  read_rows(time.get(), dump_path, "particles/grains/position/time", 0, frames, H5T_NATIVE_DOUBLE, out.time.data());
  return out;
}

GrainFrame read_grain_frame(const std::string& dump_path, std::size_t frame, bool position, bool velocity) {
  QuietHdf5 quiet;
  const std::size_t frames = H5mdWriter::complete_entries(dump_path).frames;
  if (frame >= frames)
    throw InputError(dump_path + ": frame " + std::to_string(frame) + " asked, the dump has " +
                     std::to_string(frames) + " complete frames");
  Handle file = open_dump(dump_path);
  GrainFrame out;
  const auto read_element = [&](const std::string& element, hid_t type, auto& dest) {
    const std::string link = "particles/grains/" + element + "/value";
    Handle ds = open_dataset(file.get(), dump_path, link);
    dest.resize(row_width(dims_of(ds.get(), dump_path, link)));
    read_rows(ds.get(), dump_path, link, frame, 1, type, dest.data());
  };
  read_element("frozen", H5T_NATIVE_UINT8, out.frozen);
  if (position) read_element("position", H5T_NATIVE_DOUBLE, out.position);
  if (velocity) read_element("velocity", H5T_NATIVE_DOUBLE, out.velocity);
  Handle step = open_dataset(file.get(), dump_path, "particles/grains/frozen/step");
  Handle time = open_dataset(file.get(), dump_path, "particles/grains/frozen/time");
  read_rows(step.get(), dump_path, "particles/grains/frozen/step", frame, 1, H5T_NATIVE_INT64, &out.step);
  read_rows(time.get(), dump_path, "particles/grains/frozen/time", frame, 1, H5T_NATIVE_DOUBLE, &out.time);
  return out;
}

std::size_t mobile_grain_count(const std::string& dump_path) {
  const FrameIndex index = read_frame_index(dump_path);
  if (index.frames() == 0)
    throw InputError(dump_path + ": has no complete frame, so the number of mobile grains is unknown");
  return read_grain_frame(dump_path, 0, false, false).mobile();
}

}  // namespace plugflow::analysis

#include "analysis/observables_reader.hpp"

#include <hdf5.h>

#include <algorithm>
#include <filesystem>

#include "io/h5md_writer.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"

namespace plugflow::analysis {
namespace {

// HDF5's own error printing stays off while one is alive (we report our own).
using QuietHdf5 = hdf5::QuietErrors;

class Id {
 public:
  using Closer = herr_t (*)(hid_t);
  Id(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  ~Id() {
    if (id_ >= 0) closer_(id_);
  }
  Id(Id&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = H5I_INVALID_HID; }
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  Id& operator=(Id&&) = delete;
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  hid_t id_;
  Closer closer_;
};

Id open_dump(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such dump (expected the dump.h5 of a plugflow run)");
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);  // already open plain in this process
  if (f < 0) throw InputError(path + ": cannot open as HDF5 (not a plugflow dump, or damaged)");
  return Id(f, H5Fclose);
}

Id open_dataset(hid_t file, const std::string& path, const std::string& link) {
  // H5Lexists on every level, so a missing group is reported, not an HDF5 error.
  std::string prefix;
  std::size_t pos = 0;
  while (pos != std::string::npos) {
    pos = link.find('/', pos + 1);
    prefix = link.substr(0, pos);
    if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0)
      throw InputError(path + ": has no /" + link + " (not a plugflow dump, or one from another version)");
  }
  Id ds(H5Dopen2(file, link.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) throw InputError(path + ": cannot open /" + link);
  return ds;
}

std::vector<hsize_t> dims_of(hid_t ds) {
  Id space(H5Dget_space(ds), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

// Reads `count` entries of the leading dimension from `first`, each a block
// of the remaining dimensions, converted to mem_type.
void read_rows(hid_t ds, const std::string& path, const std::string& link, hsize_t first, hsize_t count,
               hid_t mem_type, void* out) {
  std::vector<hsize_t> dims = dims_of(ds);
  if (dims.empty() || first + count > dims[0])
    throw InputError(path + ": /" + link + " has fewer rows than its complete entries (" +
                     std::to_string(dims.empty() ? 0 : dims[0]) + " < " + std::to_string(first + count) + ")");
  if (count == 0) return;
  Id file_space(H5Dget_space(ds), H5Sclose);
  std::vector<hsize_t> start(dims.size(), 0), cnt = dims;
  start[0] = first;
  cnt[0] = count;
  H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, cnt.data(), nullptr);
  Id mem_space(H5Screate_simple(static_cast<int>(cnt.size()), cnt.data(), nullptr), H5Sclose);
  if (H5Dread(ds, mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, out) < 0)
    throw InputError(path + ": cannot read /" + link);
}

std::size_t row_width(const std::vector<hsize_t>& dims) {
  std::size_t w = 1;
  for (std::size_t k = 1; k < dims.size(); ++k) w *= dims[k];
  return w;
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
  Id file = open_dump(dump_path);  // first: its message says what was expected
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
    Id value = open_dataset(file.get(), dump_path, group + "/value");
    std::vector<double>& column = out.values[name];
    column.resize(rows);
    read_rows(value.get(), dump_path, group + "/value", 0, rows, H5T_NATIVE_DOUBLE, column.data());
    if (!have_index) {
      Id step = open_dataset(file.get(), dump_path, group + "/step");
      Id time = open_dataset(file.get(), dump_path, group + "/time");
      read_rows(step.get(), dump_path, group + "/step", 0, rows, H5T_NATIVE_INT64, out.step.data());
      read_rows(time.get(), dump_path, group + "/time", 0, rows, H5T_NATIVE_DOUBLE, out.time.data());
      have_index = true;
    }
  }
  if (!have_index) {  // no field asked: still give step and time (angle_deg is always there)
    Id step = open_dataset(file.get(), dump_path, "observables/angle_deg/step");
    Id time = open_dataset(file.get(), dump_path, "observables/angle_deg/time");
    read_rows(step.get(), dump_path, "observables/angle_deg/step", 0, rows, H5T_NATIVE_INT64, out.step.data());
    read_rows(time.get(), dump_path, "observables/angle_deg/time", 0, rows, H5T_NATIVE_DOUBLE, out.time.data());
  }
  return out;
}

FrameIndex read_frame_index(const std::string& dump_path) {
  QuietHdf5 quiet;
  Id file = open_dump(dump_path);  // first: its message says what was expected
  const std::size_t frames = H5mdWriter::complete_entries(dump_path).frames;
  FrameIndex out;
  out.step.resize(frames);
  out.time.resize(frames);
  Id step = open_dataset(file.get(), dump_path, "particles/grains/position/step");
  Id time = open_dataset(file.get(), dump_path, "particles/grains/position/time");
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
  Id file = open_dump(dump_path);
  GrainFrame out;
  const auto read_element = [&](const std::string& element, hid_t type, auto& dest) {
    const std::string link = "particles/grains/" + element + "/value";
    Id ds = open_dataset(file.get(), dump_path, link);
    dest.resize(row_width(dims_of(ds.get())));
    read_rows(ds.get(), dump_path, link, frame, 1, type, dest.data());
  };
  read_element("frozen", H5T_NATIVE_UINT8, out.frozen);
  if (position) read_element("position", H5T_NATIVE_DOUBLE, out.position);
  if (velocity) read_element("velocity", H5T_NATIVE_DOUBLE, out.velocity);
  Id step = open_dataset(file.get(), dump_path, "particles/grains/frozen/step");
  Id time = open_dataset(file.get(), dump_path, "particles/grains/frozen/time");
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

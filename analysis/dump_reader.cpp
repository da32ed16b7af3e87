// Streaming SWMR reader of dump.h5 (see dump_reader.hpp).
#include "analysis/dump_reader.hpp"

#include <hdf5.h>

#include <algorithm>
#include <filesystem>
#include <limits>
#include <utility>

#include "io/hdf5_read.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"

namespace plugflow::analysis {

namespace {

namespace fs = std::filesystem;

// HDF5's own error printing stays off while one is alive (we report our own).
using hdf5::QuietErrors;

using hdf5::Handle;
using hdf5::dims_of;
using hdf5::link_exists;
using hdf5::open_dataset;

struct Series {
  std::string name;  // e.g. "/particles/grains/position"
  Handle value, step, time;
  hsize_t width = 0;  // 0: [rows, N] (or [rows] for observables); else [rows, N, width]
};

hsize_t rows_of(hid_t dataset, const std::string& path, const std::string& name) {
  const std::vector<hsize_t> d = dims_of(dataset, path, name);
  if (d.empty()) throw InputError(path + ": " + name + " is a scalar, expected a time series");
  return d[0];
}

// Reads rows [0, rows) of a 1-d dataset.
template <class T>
std::vector<T> read_rows(hid_t dataset, hsize_t rows, hid_t mem_type, const std::string& path,
                         const std::string& name) {
  std::vector<T> out(rows);
  hdf5::read_rows(dataset, path, name, 0, rows, mem_type, out.data());
  return out;
}

// The readers' rule: longest prefix of rows that all series have, whose
// steps agree across series, are >= 0 and strictly increase.
std::size_t complete_prefix(const std::vector<Series*>& list, const std::string& path,
                            std::vector<std::int64_t>* steps_out) {
  if (list.empty()) return 0;
  hsize_t rows = std::numeric_limits<hsize_t>::max();
  for (const Series* s : list)
    rows = std::min({rows, rows_of(s->value.get(), path, s->name + "/value"),
                     rows_of(s->step.get(), path, s->name + "/step"),
                     rows_of(s->time.get(), path, s->name + "/time")});
  std::vector<std::vector<std::int64_t>> steps;
  for (const Series* s : list)
    steps.push_back(read_rows<std::int64_t>(s->step.get(), rows, H5T_NATIVE_INT64, path, s->name + "/step"));
  std::size_t keep = 0;
  for (; keep < rows; ++keep) {
    const std::int64_t step = steps[0][keep];
    if (step < 0 || (keep > 0 && step <= steps[0][keep - 1])) break;
    bool agree = true;
    for (const auto& column : steps) agree = agree && column[keep] == step;
    if (!agree) break;
  }
  if (steps_out != nullptr) steps_out->assign(steps[0].begin(), steps[0].begin() + static_cast<long>(keep));
  return keep;
}

herr_t collect_name(hid_t, const char* name, const H5L_info_t*, void* out) {
  static_cast<std::vector<std::string>*>(out)->emplace_back(name);
  return 0;
}

}  // namespace

struct DumpReader::Impl {
  std::string path;
  Handle file;
  std::size_t n = 0;
  double lx = 0.0, ly = 0.0;
  // position, velocity, id, frozen, virial
  Series position, velocity, id, frozen, virial;
  std::size_t frames = 0;
  std::vector<std::int64_t> steps;
  std::vector<double> times;
  // observables: names with value/step/time, and their complete rows
  std::vector<std::string> observable_names;
  std::size_t observable_rows = 0;
};

namespace {

void open_series(hid_t f, const std::string& path, Series& s, const std::string& name, const std::string& why) {
  s.name = name;
  s.value = open_dataset(f, path, name + "/value", why);
  s.step = open_dataset(f, path, name + "/step", why);
  s.time = open_dataset(f, path, name + "/time", why);
}

// Reads `width` (1 if 0) values per grain of frame k into out.
template <class T>
void read_frame_rows(const Series& s, std::size_t n, std::size_t k, hid_t mem_type, std::vector<T>& out,
                     const std::string& path) {
  const hsize_t w = s.width == 0 ? 1 : s.width;
  out.resize(n * w);
  Handle fspace(H5Dget_space(s.value.get()), H5Sclose);
  // The memory space has the file selection's rank and shape: then HDF5
  // maps whole chunks at once instead of iterating the selection element by
  // element (a different shape took about half of a profiles run).
  const int rank = s.width == 0 ? 2 : 3;
  const hsize_t start[3] = {k, 0, 0};
  const hsize_t count[3] = {1, n, w};
  Handle mspace(H5Screate_simple(rank, count, nullptr), H5Sclose);
  if (!fspace.valid() || !mspace.valid() ||
      H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start, nullptr, count, nullptr) < 0 ||
      H5Dread(s.value.get(), mem_type, mspace.get(), fspace.get(), H5P_DEFAULT, out.data()) < 0)
    throw InputError(path + ": cannot read frame " + std::to_string(k) + " of " + s.name + "/value: " +
                     hdf5::reason_or_unknown());
}

}  // namespace

DumpReader::DumpReader(const std::string& where) : impl_(std::make_unique<Impl>()) {
  Impl& r = *impl_;
  std::error_code ec;
  r.path = fs::is_directory(where, ec) ? (fs::path(where) / "dump.h5").string() : where;
  if (!fs::exists(r.path, ec))
    throw InputError(r.path + ": no such file (expected the run's dump.h5, written by plugflow run)");
  if (fs::is_directory(r.path, ec)) throw InputError(r.path + ": is a directory, expected the HDF5 dump file");
  QuietErrors quiet;
  if (H5Fis_hdf5(r.path.c_str()) <= 0)
    throw InputError(r.path + ": not an HDF5 file (expected an H5MD dump written by plugflow run)");
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
#if H5_VERSION_GE(1, 10, 7)
  // Lock where the file system can, carry on where it cannot.
  if (fapl.valid()) H5Pset_file_locking(fapl.get(), true, true);
#endif
  r.file = Handle(H5Fopen(r.path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl.get()), H5Fclose);
  // A dump from an older HDF5 file format cannot be opened SWMR: try plain.
  if (!r.file.valid()) r.file = Handle(H5Fopen(r.path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
  if (!r.file.valid()) throw InputError(r.path + ": cannot open the dump read-only: " + hdf5::reason_or_unknown());
  const hid_t f = r.file.get();
  const std::string why = "expected the per-grain time series of a plugflow dump (SPEC 5)";

  {
    Handle edges = open_dataset(f, r.path, "/particles/grains/box/edges", why);
    const std::vector<hsize_t> d = dims_of(edges.get(), r.path, "/particles/grains/box/edges");
    if (d.size() != 1 || d[0] != 3)
      throw InputError(r.path + ": /particles/grains/box/edges must hold 3 values (lx, ly, 0)");
    double e[3] = {0, 0, 0};
    if (H5Dread(edges.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, e) < 0)
      throw InputError(r.path + ": cannot read /particles/grains/box/edges: " + hdf5::reason_or_unknown());
    r.lx = e[0];
    r.ly = e[1];
    if (!(r.lx > 0) || !(r.ly > 0))
      throw InputError(r.path + ": /particles/grains/box/edges must give lx > 0 and ly > 0");
  }

  struct Want {
    Series* s;
    const char* name;
    hsize_t width;
  };
  const Want wants[] = {{&r.position, "position", 3}, {&r.velocity, "velocity", 3}, {&r.id, "id", 0},
                        {&r.frozen, "frozen", 0},     {&r.virial, "virial", 9}};
  bool first = true;
  for (const Want& w : wants) {
    const std::string name = std::string("/particles/grains/") + w.name;
    open_series(f, r.path, *w.s, name, why);
    w.s->width = w.width;
    const std::vector<hsize_t> d = dims_of(w.s->value.get(), r.path, name + "/value");
    const std::size_t want_rank = w.width > 0 ? 3 : 2;
    if (d.size() != want_rank || (w.width > 0 && d[2] != w.width))
      throw InputError(r.path + ": " + name + "/value has the wrong shape: expected [frames, grains" +
                       (w.width > 0 ? ", " + std::to_string(w.width) : std::string()) + "]");
    if (first) r.n = d[1];
    first = false;
    if (d[1] != r.n)
      throw InputError(r.path + ": " + name + "/value has " + std::to_string(d[1]) + " grains, position has " +
                       std::to_string(r.n));
  }
  if (r.n == 0) throw InputError(r.path + ": the dump holds no grains");
  r.frames = complete_prefix({&r.position, &r.velocity, &r.id, &r.frozen, &r.virial}, r.path, &r.steps);
  r.times = read_rows<double>(r.position.time.get(), r.frames, H5T_NATIVE_DOUBLE, r.path,
                              r.position.name + "/time");

  // Observables: every field that has value, step and time.
  if (link_exists(f, "/observables")) {
    Handle g(H5Gopen2(f, "/observables", H5P_DEFAULT), H5Gclose);
    std::vector<std::string> names;
    if (g.valid()) H5Literate(g.get(), H5_INDEX_NAME, H5_ITER_NATIVE, nullptr, collect_name, &names);
    std::vector<Series> series;
    for (const std::string& name : names) {
      const std::string base = "/observables/" + name;
      if (!link_exists(f, base + "/value") || !link_exists(f, base + "/step") || !link_exists(f, base + "/time"))
        continue;
      Series s;
      open_series(f, r.path, s, base, why);
      series.push_back(std::move(s));
      r.observable_names.push_back(name);
    }
    std::vector<Series*> list;
    for (Series& s : series) list.push_back(&s);
    r.observable_rows = complete_prefix(list, r.path, nullptr);
  }
}

DumpReader::~DumpReader() = default;
DumpReader::DumpReader(DumpReader&&) noexcept = default;
DumpReader& DumpReader::operator=(DumpReader&&) noexcept = default;

const std::string& DumpReader::path() const { return impl_->path; }
std::size_t DumpReader::n_grains() const { return impl_->n; }
double DumpReader::lx() const { return impl_->lx; }
double DumpReader::ly() const { return impl_->ly; }
Box DumpReader::box() const { return Box{impl_->lx, impl_->ly}; }
std::size_t DumpReader::frames() const { return impl_->frames; }
const std::vector<std::int64_t>& DumpReader::steps() const { return impl_->steps; }
const std::vector<double>& DumpReader::times() const { return impl_->times; }

void DumpReader::read_frame(std::size_t k, Frame& fr) const {
  const Impl& r = *impl_;
  if (k >= r.frames)
    throw InputError(r.path + ": frame " + std::to_string(k) + " asked for, the dump has " +
                     std::to_string(r.frames) + " complete frames");
  QuietErrors quiet;
  fr.step = r.steps[k];
  fr.time = r.times[k];
  read_frame_rows(r.position, r.n, k, H5T_NATIVE_DOUBLE, fr.position, r.path);
  read_frame_rows(r.velocity, r.n, k, H5T_NATIVE_DOUBLE, fr.velocity, r.path);
  read_frame_rows(r.id, r.n, k, H5T_NATIVE_INT64, fr.id, r.path);
  read_frame_rows(r.frozen, r.n, k, H5T_NATIVE_UINT8, fr.frozen, r.path);
  read_frame_rows(r.virial, r.n, k, H5T_NATIVE_DOUBLE, fr.virial, r.path);
}

bool DumpReader::has_observable(const std::string& name) const {
  const auto& v = impl_->observable_names;
  return std::find(v.begin(), v.end(), name) != v.end();
}

ObservableSeries DumpReader::observable(const std::string& name) const {
  const Impl& r = *impl_;
  const std::string base = "/observables/" + name;
  if (!has_observable(name))
    throw InputError(r.path + ": dump.h5 has no " + base + "/{value,step,time}: expected the observables " +
                     "time series of a plugflow dump (SPEC 5)");
  QuietErrors quiet;
  Series s;
  open_series(r.file.get(), r.path, s, base, "expected the observables time series of a plugflow dump");
  ObservableSeries out;
  const hsize_t rows = r.observable_rows;
  out.steps = read_rows<std::int64_t>(s.step.get(), rows, H5T_NATIVE_INT64, r.path, base + "/step");
  out.times = read_rows<double>(s.time.get(), rows, H5T_NATIVE_DOUBLE, r.path, base + "/time");
  out.values = read_rows<double>(s.value.get(), rows, H5T_NATIVE_DOUBLE, r.path, base + "/value");
  return out;
}

}  // namespace plugflow::analysis

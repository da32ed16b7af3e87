#include "io/h5md_writer.hpp"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iterator>
#include <limits>
#include <stdexcept>

#include "engine/simulation.hpp"
#include "io/build_info.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"

namespace plugflow {
using namespace hdf5;
namespace {

constexpr hsize_t kSeriesChunk = 1024;       // rows per chunk of step, time and observables
constexpr std::size_t kChunkBytes = 1 << 20; // target size of a per-grain chunk
constexpr std::size_t kPieceGrains = 8192;    // grains per write of an interleaved element (a 196 KB buffer)
constexpr hsize_t kMaxFramesPerChunk = 64;
constexpr std::size_t kObservableBatch = 256;  // buffered observables rows before a write
// Fill value of the step datasets. Shrinking a dataset (reopen) overwrites
// the cut rows of its last chunk with the fill value, in place, before the
// smaller extent reaches the disk; a kill in between leaves cut rows that
// read -1, which the readers' rule (steps >= 0, increasing) rejects.
constexpr std::int64_t kStepFill = -1;

// ---- time series

// One H5MD time-dependent element: value [rows, shape...], step [rows], time [rows].
struct Series {
  std::string name;  // full path of the element group, for messages
  Kind kind = Kind::f64;
  std::vector<hsize_t> shape;  // per-row shape of value
  Handle value, step, time;
};

// value_chunk_rows: rows per chunk of value, 0 for per-grain data (then as
// many frames as fit in kChunkBytes, so that the chunk index stays small:
// see the header on its limit).
Series create_series(hid_t parent, const char* name, Kind kind, std::vector<hsize_t> shape,
                     hsize_t value_chunk_rows, const std::string& path, const std::string& prefix) {
  Series s;
  s.name = prefix + "/" + name;
  s.kind = kind;
  s.shape = std::move(shape);
  Handle group = make_group(parent, name, path);
  if (value_chunk_rows == 0) {
    std::size_t row_bytes = bytes_of(kind);
    for (hsize_t d : s.shape) row_bytes *= d;
    value_chunk_rows = std::clamp<hsize_t>(kChunkBytes / row_bytes, 1, kMaxFramesPerChunk);
  }
  s.value = create_extensible(group.get(), "value", kind, s.shape, value_chunk_rows, nullptr, path, s.name);
  s.step = create_extensible(group.get(), "step", Kind::i64, {}, kSeriesChunk, &kStepFill, path, s.name);
  s.time = create_extensible(group.get(), "time", Kind::f64, {}, kSeriesChunk, nullptr, path, s.name);
  return s;
}

// ---- what is written

struct ElementSpec {
  const char* name;
  Kind kind;
  hsize_t width;  // values per grain; 0: one scalar per grain ([frames, N])
};

constexpr ElementSpec kElements[] = {
    {"position", Kind::f64, 3}, {"velocity", Kind::f64, 3}, {"omega", Kind::f64, 3}, {"id", Kind::i64, 0},
    {"image", Kind::i32, 3},    {"virial", Kind::f64, 9},   {"frozen", Kind::u8, 0},
};
enum ElementIndex { kPosition, kVelocity, kOmega, kId, kImage, kVirial, kFrozen };

struct ObservableField {
  const char* name;
  double Observables::*f64;
  std::int64_t Observables::*i64;
};

constexpr ObservableField kObservableFields[] = {
    {"angle_deg", &Observables::angle_deg, nullptr},
    {"kinetic_translational", &Observables::kinetic_translational, nullptr},
    {"kinetic_rotational", &Observables::kinetic_rotational, nullptr},
    {"potential_gravity", &Observables::potential_gravity, nullptr},
    {"energy_normal_spring", &Observables::energy_normal_spring, nullptr},
    {"energy_tangential_spring", &Observables::energy_tangential_spring, nullptr},
    {"energy_cohesion", &Observables::energy_cohesion, nullptr},
    {"contacts", nullptr, &Observables::contacts},
    {"neighbour_builds", nullptr, &Observables::neighbour_builds},
    {"max_overlap", &Observables::max_overlap, nullptr},
    {"work_gravity", &Observables::work_gravity, nullptr},
    {"work_normal_spring", &Observables::work_normal_spring, nullptr},
    {"work_tangential", &Observables::work_tangential, nullptr},
    {"work_cohesion", &Observables::work_cohesion, nullptr},
    {"dissipation_normal", &Observables::dissipation_normal, nullptr},
    {"dissipation_friction", &Observables::dissipation_friction, nullptr},
    {"budget_residual", &Observables::budget_residual, nullptr},
};
// step and time are the series' own step and time; every other field of
// Observables must be in the table above.
static_assert(sizeof(Observables) == (2 + std::size(kObservableFields)) * 8,
              "Observables changed: list the new field in kObservableFields (io/h5md_writer.cpp)");

}  // namespace

// ---------------------------------------------------------------- the writer

struct H5mdWriter::Impl {
  std::string path;
  Handle file;
  std::size_t n = 0;
  std::vector<Series> elements;     // kElements order
  std::vector<Series> observables;  // kObservableFields order
  std::size_t frames = 0;           // complete frames in the file
  std::size_t obs_rows = 0;         // complete observables rows in the file
  std::vector<Observables> pending;
  std::vector<double> frame_times;
  bool any_frame = false, any_obs = false;
  std::int64_t last_frame_step = 0, last_obs_step = 0;
  std::vector<double> f64;
  std::vector<std::int64_t> i64;
  std::vector<std::int32_t> i32;
  std::vector<double> virial_piece;  // a piece of a frame's virial (write_frame with VirialPieces), freed after it

  void flush_file() { checked(H5Fflush(file.get(), H5F_SCOPE_LOCAL), path, "cannot flush"); }

  // Phase 1 of an observables batch: every value and time column.
  void write_observable_values() {
    if (pending.empty()) return;
    const hsize_t rows = pending.size();
    f64.resize(rows);
    for (std::size_t r = 0; r < rows; ++r) f64[r] = pending[r].time;
    for (Series& s : observables)
      write_rows(s.time.get(), {}, obs_rows, rows, H5T_NATIVE_DOUBLE, f64.data(), path, s.name + "/time");
    for (std::size_t k = 0; k < observables.size(); ++k) {
      Series& s = observables[k];
      const ObservableField& field = kObservableFields[k];
      if (field.f64 != nullptr) {
        f64.resize(rows);
        for (std::size_t r = 0; r < rows; ++r) f64[r] = pending[r].*field.f64;
        write_rows(s.value.get(), {}, obs_rows, rows, H5T_NATIVE_DOUBLE, f64.data(), path, s.name + "/value");
      } else {
        i64.resize(rows);
        for (std::size_t r = 0; r < rows; ++r) i64[r] = pending[r].*field.i64;
        write_rows(s.value.get(), {}, obs_rows, rows, H5T_NATIVE_INT64, i64.data(), path, s.name + "/value");
      }
    }
  }

  // Phase 2: the step columns, which make the rows count as complete.
  void write_observable_steps() {
    if (pending.empty()) return;
    const hsize_t rows = pending.size();
    i64.resize(rows);
    for (std::size_t r = 0; r < rows; ++r) i64[r] = pending[r].step;
    for (Series& s : observables)
      write_rows(s.step.get(), {}, obs_rows, rows, H5T_NATIVE_INT64, i64.data(), path, s.name + "/step");
  }

  void commit_observables() {
    obs_rows += pending.size();
    pending.clear();
  }

  void write_pending_observables() {
    if (pending.empty()) return;
    write_observable_values();
    flush_file();
    write_observable_steps();
    flush_file();
    commit_observables();
  }

  // A frame at `step` is written (false: the frame is the last one again,
  // which is kept); a step before the last frame's is refused.
  bool frame_due(std::int64_t step) const {
    if (any_frame && step <= last_frame_step) {
      if (step == last_frame_step) return false;
      throw std::invalid_argument(path + ": frame at step " + std::to_string(step) + " after the frame at step " +
                                  std::to_string(last_frame_step));
    }
    return true;
  }

  void write_element(ElementIndex e, hid_t type, const void* data) {
    Series& s = elements[e];
    write_rows(s.value.get(), s.shape, frames, 1, type, data, path, s.name + "/value");
  }

  // virial: the whole array (9 per grain), or else pieces from `pieces`.
  void write_frame(std::int64_t step, double time, const GrainStore& g, const std::vector<double>* virial,
                   const H5mdWriter::VirialPieces* pieces) {
    const std::size_t expected[] = {g.x.size(),       g.y.size(),       g.z.size(),  g.vx.size(), g.vy.size(),
                                    g.vz.size(),      g.wx.size(),      g.wy.size(), g.wz.size(), g.image_x.size(),
                                    g.image_y.size(), g.frozen.size(), g.id.size()};
    for (std::size_t size : expected)
      if (size != n)
        throw std::invalid_argument(path + ": frame at step " + std::to_string(step) + " has " +
                                    std::to_string(size) + " grains, the dump " + std::to_string(n));
    if (virial && virial->size() != 9 * n)
      throw std::invalid_argument(path + ": frame at step " + std::to_string(step) + ": virial has " +
                                  std::to_string(virial->size()) + " values, expected 9 per grain (" +
                                  std::to_string(9 * n) + ")");

    // Phase 1: value and time of every element (and buffered observables).
    // The store's arrays, three to a row of (n, 3), go through a buffer
    // of kPieceGrains grains at a time (24 B per grain for the whole frame
    // at once, kept between frames: 3 MB at 125000 grains).
    // a, b, c: the three columns, as functions of the grain.
    const auto interleave = [&](ElementIndex e, auto a, auto b, auto c, auto& buffer, hid_t type) {
      Series& s = elements[e];
      set_rows(s.value.get(), s.shape, frames + 1, path, s.name + "/value");  // a row for this frame
      for (std::size_t first = 0; first < n; first += kPieceGrains) {
        const std::size_t count = std::min(kPieceGrains, n - first);
        buffer.resize(3 * count);
        for (std::size_t k = 0; k < count; ++k) {
          buffer[3 * k] = a(first + k);
          buffer[3 * k + 1] = b(first + k);
          buffer[3 * k + 2] = c(first + k);
        }
        write_row_part(s.value.get(), s.shape, frames, first, count, type, buffer.data(), path, s.name + "/value");
      }
    };
    const auto column = [](const auto& v) { return [&v](std::size_t i) { return v[i]; }; };
    const auto zero = [](std::size_t) { return std::int32_t{0}; };
    interleave(kPosition, column(g.x), column(g.y), column(g.z), f64, H5T_NATIVE_DOUBLE);
    interleave(kVelocity, column(g.vx), column(g.vy), column(g.vz), f64, H5T_NATIVE_DOUBLE);
    interleave(kOmega, column(g.wx), column(g.wy), column(g.wz), f64, H5T_NATIVE_DOUBLE);
    write_element(kId, H5T_NATIVE_INT64, g.id.data());
    interleave(kImage, column(g.image_x), column(g.image_y), zero, i32, H5T_NATIVE_INT32);
    if (virial) {
      write_element(kVirial, H5T_NATIVE_DOUBLE, virial->data());
    } else {
      Series& s = elements[kVirial];
      set_rows(s.value.get(), s.shape, frames + 1, path, s.name + "/value");
      for (std::size_t first = 0; first < n; first += kPieceGrains) {
        const std::size_t count = std::min(kPieceGrains, n - first);
        (*pieces)(first, count, virial_piece);
        if (virial_piece.size() != 9 * count)
          throw std::logic_error(path + ": frame at step " + std::to_string(step) + ": a virial piece of " +
                                 std::to_string(virial_piece.size()) + " values for " + std::to_string(count) +
                                 " grains");
        write_row_part(s.value.get(), s.shape, frames, first, count, H5T_NATIVE_DOUBLE, virial_piece.data(), path,
                       s.name + "/value");
      }
      std::vector<double>().swap(virial_piece);
    }
    write_element(kFrozen, H5T_NATIVE_UINT8, g.frozen.data());
    for (Series& s : elements)
      write_rows(s.time.get(), {}, frames, 1, H5T_NATIVE_DOUBLE, &time, path, s.name + "/time");
    write_observable_values();
    flush_file();

    // Phase 2: the steps. Only now does the frame count as complete.
    for (Series& s : elements)
      write_rows(s.step.get(), {}, frames, 1, H5T_NATIVE_INT64, &step, path, s.name + "/step");
    write_observable_steps();
    flush_file();

    commit_observables();
    ++frames;
    frame_times.push_back(time);
    any_frame = true;
    last_frame_step = step;
  }

  void close() {
    if (!file.valid()) return;
    write_pending_observables();
    for (auto* list : {&elements, &observables})
      for (Series& s : *list) {
        s.value.reset();
        s.step.reset();
        s.time.reset();
      }
    if (file.close() < 0) fail(path, "cannot close");
  }
};

namespace {

// Opens the element group at rel (relative to the file root) as s.
void open_series(Series& s, hid_t file, const std::string& rel, Kind kind, const std::string& path) {
  s.name = "/" + rel;
  s.kind = kind;
  if (H5Lexists(file, rel.c_str(), H5P_DEFAULT) <= 0)
    throw InputError(path + ": has no " + s.name + ": not a plugflow dump, or one from another version");
  const auto open = [&](const char* ds) {
    const std::string link = rel + "/" + ds;
    if (H5Lexists(file, link.c_str(), H5P_DEFAULT) <= 0)
      throw InputError(path + ": has no /" + link + ": not a plugflow dump, or one from another version");
    return checked(H5Dopen2(file, link.c_str(), H5P_DEFAULT), H5Dclose, path, "cannot open /" + link);
  };
  s.value = open("value");
  s.step = open("step");
  s.time = open("time");
}

// Opens every element of a dump, checking the shapes; returns N.
std::size_t open_elements(hid_t f, const std::string& path, std::vector<Series>& out) {
  std::size_t n = 0;
  for (const ElementSpec& e : kElements) {
    Series s;
    open_series(s, f, "particles/grains/" + std::string(e.name), e.kind, path);
    Handle space = checked(H5Dget_space(s.value.get()), H5Sclose, path, "cannot get dataspace of " + s.name);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    const int want_rank = e.width > 0 ? 3 : 2;
    std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
    if (rank != want_rank || (e.width > 0 && dims[2] != e.width))
      throw InputError(path + ": " + s.name + "/value has the wrong shape: not a plugflow dump");
    if (out.empty()) n = dims[1];
    if (dims[1] != n)
      throw InputError(path + ": " + s.name + "/value has " + std::to_string(dims[1]) + " grains, position " +
                       std::to_string(n));
    s.shape = {dims[1]};
    if (e.width > 0) s.shape.push_back(e.width);
    out.push_back(std::move(s));
  }
  return n;
}

void open_observables(hid_t f, const std::string& path, std::vector<Series>& out) {
  for (const ObservableField& field : kObservableFields) {
    Series s;
    open_series(s, f, "observables/" + std::string(field.name), field.f64 != nullptr ? Kind::f64 : Kind::i64,
                path);
    out.push_back(std::move(s));
  }
}

// The readers' rule (see the header): the longest prefix of the rows that
// every value, step and time dataset of the list has, in which the steps of
// all series agree, are >= 0 and strictly increase; here also <= last_step.
// *last_kept: the step of the last row kept (0 if none).
std::size_t complete_prefix(const std::vector<Series>& list, std::int64_t last_step, const std::string& path,
                            std::int64_t* last_kept) {
  std::size_t rows = std::numeric_limits<std::size_t>::max();
  for (const Series& s : list)
    rows = std::min<std::size_t>({rows, extent0(s.value.get(), path, s.name + "/value"),
                                  extent0(s.step.get(), path, s.name + "/step"),
                                  extent0(s.time.get(), path, s.name + "/time")});
  std::vector<std::vector<std::int64_t>> steps;
  for (const Series& s : list)
    steps.push_back(read_rows<std::int64_t>(s.step.get(), rows, H5T_NATIVE_INT64, path, s.name + "/step"));
  std::size_t keep = 0;
  for (; keep < rows; ++keep) {
    const std::int64_t step = steps[0][keep];
    if (step < 0 || step > last_step || (keep > 0 && step <= steps[0][keep - 1])) break;
    bool agree = true;
    for (const auto& column : steps) agree = agree && column[keep] == step;
    if (!agree) break;
  }
  *last_kept = keep > 0 ? steps[0][keep - 1] : 0;
  return keep;
}

}  // namespace

H5mdWriter::H5mdWriter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

H5mdWriter::H5mdWriter(const std::string& path, const Box& box, std::size_t n_grains)
    : impl_(std::make_unique<Impl>()) {
  if (n_grains == 0) throw std::invalid_argument(path + ": a dump needs at least one grain");
  QuietErrors quiet;
  Impl& w = *impl_;
  w.path = path;
  w.n = n_grains;
  // Built under a temporary name and renamed into place once SWMR writing
  // has started: a kill during creation leaves no half-made dump at path.
  const std::string building = path + ".new";
  struct RemoveUnlessDone {
    const std::string& file;
    bool done = false;
    ~RemoveUnlessDone() {
      std::error_code ec;
      if (!done) std::filesystem::remove(file, ec);
    }
  } cleanup{building};
  Handle fapl = file_access(path);
  Handle fcpl = file_creation(path);
  w.file = checked(H5Fcreate(building.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose, path,
                   "cannot create the dump");
  const hid_t f = w.file.get();

  {
    Handle h5md = make_group(f, "h5md", path);
    attr_ints(h5md.get(), "version", {1, 1}, false, path);
    Handle author = make_group(h5md.get(), "author", path);
    attr_strings(author.get(), "name", {"plugflow"}, true, path);
    Handle creator = make_group(h5md.get(), "creator", path);
    attr_strings(creator.get(), "name", {"plugflow"}, true, path);
    attr_strings(creator.get(), "version", {build_stamp()}, true, path);
  }

  Handle particles = make_group(f, "particles", path);
  Handle grains = make_group(particles.get(), "grains", path);
  {
    Handle box_group = make_group(grains.get(), "box", path);
    attr_ints(box_group.get(), "dimension", {3}, true, path);
    attr_strings(box_group.get(), "boundary", {"periodic", "periodic", "none"}, false, path);
    const double edges[3] = {box.lx, box.ly, 0.0};
    const hsize_t dims[1] = {3};
    Handle space = checked(H5Screate_simple(1, dims, nullptr), H5Sclose, path, "cannot create dataspace");
    Handle ds = checked(H5Dcreate2(box_group.get(), "edges", H5T_IEEE_F64LE, space.get(), H5P_DEFAULT,
                                   H5P_DEFAULT, H5P_DEFAULT),
                        H5Dclose, path, "cannot create box edges");
    checked(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, edges), path,
            "cannot write box edges");
  }
  for (const ElementSpec& e : kElements) {
    std::vector<hsize_t> shape{n_grains};
    if (e.width > 0) shape.push_back(e.width);
    w.elements.push_back(create_series(grains.get(), e.name, e.kind, shape, 0, path, "/particles/grains"));
  }
  {
    Handle& virial_value = w.elements[kVirial].value;
    attr_strings(virial_value.get(), "components", {"xx xy xz yx yy yz zx zy zz"}, true, path);
  }
  Handle observables = make_group(f, "observables", path);
  for (const ObservableField& field : kObservableFields)
    w.observables.push_back(create_series(observables.get(), field.name,
                                          field.f64 != nullptr ? Kind::f64 : Kind::i64, {}, kSeriesChunk,
                                          path, "/observables"));
  observables.reset();
  grains.reset();
  particles.reset();
  checked(H5Fstart_swmr_write(f), path, "cannot start SWMR writing");
  std::error_code ec;
  std::filesystem::rename(building, path, ec);
  if (ec) throw std::runtime_error(path + ": cannot create the dump: " + ec.message());
  cleanup.done = true;
}

H5mdWriter H5mdWriter::reopen(const std::string& path, std::int64_t last_step) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such dump to append to");
  QuietErrors quiet;
  auto impl = std::make_unique<Impl>();
  Impl& w = *impl;
  w.path = path;
  // Open in SWMR mode at once: a kill at any point of the resume leaves a
  // file flagged for SWMR writing, which SWMR readers open.
  Handle fapl = file_access(path);
  const unsigned mode = H5F_ACC_RDWR | H5F_ACC_SWMR_WRITE;
  hid_t f = H5Fopen(path.c_str(), mode, fapl.get());
  if (f >= 0) {
    w.file = Handle(f, H5Fclose);
  } else {
    // A writer that was killed leaves the "open for writing" flag set.
    allow_crashed(fapl.get(), path);
    f = H5Fopen(path.c_str(), mode, fapl.get());
    if (f < 0) throw InputError(describe(path, "cannot open the dump for appending"));
    w.file = Handle(f, H5Fclose);
    cover_allocated_space(f, path);
  }

  w.n = open_elements(f, path, w.elements);
  open_observables(f, path, w.observables);
  std::int64_t last = 0;
  w.frames = complete_prefix(w.elements, last_step, path, &last);
  w.frame_times = read_rows<double>(w.elements[kPosition].time.get(), w.frames, H5T_NATIVE_DOUBLE, path,
                                    "/particles/grains/position/time");
  w.any_frame = w.frames > 0;
  w.last_frame_step = last;
  w.obs_rows = complete_prefix(w.observables, last_step, path, &last);
  w.any_obs = w.obs_rows > 0;
  w.last_obs_step = last;

  // Cut in the reverse order of appending (steps first, then values and
  // times), so that a kill during the cut leaves a valid dump too.
  for (Series& s : w.elements) set_rows(s.step.get(), {}, w.frames, path, s.name + "/step");
  for (Series& s : w.observables) set_rows(s.step.get(), {}, w.obs_rows, path, s.name + "/step");
  w.flush_file();
  for (Series& s : w.elements) {
    set_rows(s.value.get(), s.shape, w.frames, path, s.name + "/value");
    set_rows(s.time.get(), {}, w.frames, path, s.name + "/time");
  }
  for (Series& s : w.observables) {
    set_rows(s.value.get(), {}, w.obs_rows, path, s.name + "/value");
    set_rows(s.time.get(), {}, w.obs_rows, path, s.name + "/time");
  }
  w.flush_file();
  return H5mdWriter(std::move(impl));
}

H5mdWriter::Entries H5mdWriter::complete_entries(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such dump");
  QuietErrors quiet;
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);  // already open plain here
  if (f < 0) throw InputError(describe(path, "cannot open the dump"));
  Handle file(f, H5Fclose);
  std::vector<Series> elements, observables;
  open_elements(f, path, elements);
  open_observables(f, path, observables);
  std::int64_t last = 0;
  Entries out;
  out.frames = complete_prefix(elements, std::numeric_limits<std::int64_t>::max(), path, &last);
  out.observable_rows = complete_prefix(observables, std::numeric_limits<std::int64_t>::max(), path, &last);
  return out;
}

void H5mdWriter::clear_crash_flags(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such file");
  QuietErrors quiet;
  Handle fapl = file_access(path);
  allow_crashed(fapl.get(), path);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl.get());
  if (f < 0) throw InputError(describe(path, "cannot open to clear its status flags"));
  Handle file(f, H5Fclose);
  cover_allocated_space(f, path);
  if (file.close() < 0) fail(path, "cannot clear the status flags");
}

H5mdWriter::~H5mdWriter() {
  if (!impl_) return;
  try {
    close();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "plugflow: %s\n", e.what());
  }
}

H5mdWriter::H5mdWriter(H5mdWriter&&) noexcept = default;

H5mdWriter& H5mdWriter::operator=(H5mdWriter&& other) noexcept {
  if (this != &other) {
    H5mdWriter old(std::move(*this));  // closes the current file, if any
    impl_ = std::move(other.impl_);
  }
  return *this;
}

namespace {
[[noreturn]] void closed_writer() { throw std::logic_error("H5mdWriter: used after close or move"); }
}  // namespace

void H5mdWriter::write_frame(std::int64_t step, double time, const GrainStore& grains,
                             const std::vector<double>& virial) {
  if (!impl_) closed_writer();
  Impl& w = *impl_;
  if (!w.frame_due(step)) return;
  QuietErrors quiet;
  w.write_frame(step, time, grains, &virial, nullptr);
}

void H5mdWriter::write_frame(std::int64_t step, double time, const GrainStore& grains, const VirialPieces& virial) {
  if (!impl_) closed_writer();
  Impl& w = *impl_;
  if (!w.frame_due(step)) return;
  QuietErrors quiet;
  w.write_frame(step, time, grains, nullptr, &virial);
}

void H5mdWriter::write_observables(const Observables& o) {
  if (!impl_) closed_writer();
  Impl& w = *impl_;
  if (w.any_obs && o.step <= w.last_obs_step) {
    if (o.step == w.last_obs_step) return;
    throw std::invalid_argument(w.path + ": observables at step " + std::to_string(o.step) +
                                " after the row at step " + std::to_string(w.last_obs_step));
  }
  w.pending.push_back(o);
  w.any_obs = true;
  w.last_obs_step = o.step;
  if (w.pending.size() >= kObservableBatch) {
    QuietErrors quiet;
    w.write_pending_observables();
  }
}

void H5mdWriter::flush() {
  if (!impl_) closed_writer();
  QuietErrors quiet;
  if (impl_->pending.empty())
    impl_->flush_file();
  else
    impl_->write_pending_observables();
}

void H5mdWriter::close() {
  if (!impl_) return;
  QuietErrors quiet;
  std::unique_ptr<Impl> impl = std::move(impl_);
  impl->close();
}

std::size_t H5mdWriter::frames() const { return impl_ ? impl_->frames : 0; }
std::size_t H5mdWriter::observable_rows() const { return impl_ ? impl_->obs_rows + impl_->pending.size() : 0; }
std::size_t H5mdWriter::n_grains() const { return impl_ ? impl_->n : 0; }

const std::vector<double>& H5mdWriter::frame_times() const {
  static const std::vector<double> none;
  return impl_ ? impl_->frame_times : none;
}

const std::string& H5mdWriter::path() const {
  static const std::string none;
  return impl_ ? impl_->path : none;
}

}  // namespace plugflow

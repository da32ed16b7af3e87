#include "io/contact_log_writer.hpp"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <stdexcept>

#include "io/build_info.hpp"
#include "io/hdf5_support.hpp"
#include "io/input_error.hpp"

namespace plugflow {
using namespace hdf5;
namespace {

constexpr hsize_t kChunkRows = 16384;     // rows per chunk (128 KiB of int64 or float64)
constexpr std::size_t kBatch = 65536;     // buffered rows before a committed batch
constexpr std::int64_t kEndStepFill = -1; // fill value of end_step (see the header's readers' rule)
constexpr const char* kGroup = "contacts";

// The datasets, in the order a batch writes them: end_step, which makes a
// row complete, last.
enum Column { kIdA, kIdB, kBeginStep, kBeginTime, kBeginHeight, kEndTime, kEndHeight, kEndStep, kColumns };
struct ColumnSpec {
  const char* name;
  Kind kind;
};
constexpr ColumnSpec kSpecs[kColumns] = {
    {"id_a", Kind::i64},       {"id_b", Kind::i64},     {"begin_step", Kind::i64}, {"begin_time", Kind::f64},
    {"begin_height", Kind::f64}, {"end_time", Kind::f64}, {"end_height", Kind::f64}, {"end_step", Kind::i64},
};

std::string column_name(int c) { return std::string("/") + kGroup + "/" + kSpecs[c].name; }

void attr_double(hid_t obj, const char* name, double v, const std::string& path) {
  Handle space = checked(H5Screate(H5S_SCALAR), H5Sclose, path, "cannot create dataspace");
  Handle attr = checked(H5Acreate2(obj, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
                        path, std::string("cannot create attribute ") + name);
  checked(H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, &v), path, std::string("cannot write attribute ") + name);
}

[[noreturn]] void not_a_log(const std::string& path, const std::string& what) {
  throw InputError(path + ": " + what + ": not a plugflow contact log, or one from another version");
}

Handle open_attr(hid_t obj, const char* name, const std::string& path) {
  if (H5Aexists(obj, name) <= 0) not_a_log(path, std::string("/") + kGroup + " has no attribute " + name);
  return checked(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, path, std::string("cannot open attribute ") + name);
}

double read_attr_double(hid_t obj, const char* name, const std::string& path) {
  Handle attr = open_attr(obj, name, path);
  Handle space = checked(H5Aget_space(attr.get()), H5Sclose, path, "cannot get dataspace of attribute");
  Handle type = checked(H5Aget_type(attr.get()), H5Tclose, path, "cannot get type of attribute");
  if (H5Sget_simple_extent_npoints(space.get()) != 1 || H5Tget_class(type.get()) != H5T_FLOAT)
    not_a_log(path, std::string("attribute ") + name + " is not one float");
  double v = 0;
  checked(H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &v), path, std::string("cannot read attribute ") + name);
  return v;
}

std::string read_attr_string(hid_t obj, const char* name, const std::string& path) {
  Handle attr = open_attr(obj, name, path);
  Handle space = checked(H5Aget_space(attr.get()), H5Sclose, path, "cannot get dataspace of attribute");
  Handle type = checked(H5Aget_type(attr.get()), H5Tclose, path, "cannot get type of attribute");
  if (H5Sget_simple_extent_npoints(space.get()) != 1 || H5Tget_class(type.get()) != H5T_STRING ||
      H5Tis_variable_str(type.get()) != 0)
    not_a_log(path, std::string("attribute ") + name + " is not one fixed-length string");
  const std::size_t width = H5Tget_size(type.get());
  std::string s(width, '\0');
  checked(H5Aread(attr.get(), type.get(), s.data()), path, std::string("cannot read attribute ") + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

// The group and its datasets, checked for shape and type.
struct OpenLog {
  Handle group;
  Handle ds[kColumns];
};

// H5I_GROUP, H5I_DATASET, ... of the object at name (H5I_BADID if none).
H5I_type_t object_type(hid_t loc, const char* name) {
  Handle obj(H5Oopen(loc, name, H5P_DEFAULT), H5Oclose);
  return obj.valid() ? H5Iget_type(obj.get()) : H5I_BADID;
}

OpenLog open_log(hid_t f, const std::string& path) {
  OpenLog log;
  if (H5Lexists(f, kGroup, H5P_DEFAULT) <= 0) not_a_log(path, std::string("has no /") + kGroup);
  if (object_type(f, kGroup) != H5I_GROUP) not_a_log(path, std::string("/") + kGroup + " is not a group");
  log.group = checked(H5Gopen2(f, kGroup, H5P_DEFAULT), H5Gclose, path, std::string("cannot open /") + kGroup);
  for (int c = 0; c < kColumns; ++c) {
    const std::string name = column_name(c);
    if (H5Lexists(log.group.get(), kSpecs[c].name, H5P_DEFAULT) <= 0) not_a_log(path, "has no " + name);
    if (object_type(log.group.get(), kSpecs[c].name) != H5I_DATASET) not_a_log(path, name + " is not a dataset");
    log.ds[c] = checked(H5Dopen2(log.group.get(), kSpecs[c].name, H5P_DEFAULT), H5Dclose, path, "cannot open " + name);
    Handle space = checked(H5Dget_space(log.ds[c].get()), H5Sclose, path, "cannot get dataspace of " + name);
    Handle type = checked(H5Dget_type(log.ds[c].get()), H5Tclose, path, "cannot get type of " + name);
    const H5T_class_t want = kSpecs[c].kind == Kind::f64 ? H5T_FLOAT : H5T_INTEGER;
    if (H5Sget_simple_extent_ndims(space.get()) != 1 || H5Tget_class(type.get()) != want ||
        H5Tget_size(type.get()) != 8)
      not_a_log(path, name + " has the wrong shape or type");
  }
  return log;
}

// The readers' rule (see the header), scanning end_step a chunk at a time.
std::size_t complete_rows(const OpenLog& log, const std::string& path) {
  hsize_t rows = std::numeric_limits<hsize_t>::max();
  for (int c = 0; c < kColumns; ++c) rows = std::min(rows, extent0(log.ds[c].get(), path, column_name(c)));
  for (hsize_t first = 0; first < rows; first += kChunkRows) {
    const hsize_t count = std::min<hsize_t>(kChunkRows, rows - first);
    const std::vector<std::int64_t> end = read_rows<std::int64_t>(log.ds[kEndStep].get(), first, count,
                                                                  H5T_NATIVE_INT64, path, column_name(kEndStep));
    for (hsize_t k = 0; k < count; ++k)
      if (end[k] < 0) return first + k;
  }
  return rows;
}

}  // namespace

struct ContactLogWriter::Impl {
  std::string path;
  Handle file;
  Handle ds[kColumns];
  double dt = 0;
  std::int64_t committed = 0;
  std::vector<ContactEnd> pending;
  std::vector<std::int64_t> i64;
  std::vector<double> f64;

  void flush_file() { checked(H5Fflush(file.get(), H5F_SCOPE_LOCAL), path, "cannot flush"); }

  void write_column(int c) {
    const std::size_t n = pending.size();
    const auto start = static_cast<hsize_t>(committed);
    if (kSpecs[c].kind == Kind::i64) {
      i64.resize(n);
      for (std::size_t r = 0; r < n; ++r) {
        const ContactEnd& e = pending[r];
        i64[r] = c == kIdA ? e.id_a : c == kIdB ? e.id_b : c == kBeginStep ? e.begin_step : e.end_step;
      }
      write_rows(ds[c].get(), {}, start, n, H5T_NATIVE_INT64, i64.data(), path, column_name(c));
    } else {
      f64.resize(n);
      for (std::size_t r = 0; r < n; ++r) {
        const ContactEnd& e = pending[r];
        switch (c) {
          case kBeginTime: f64[r] = static_cast<double>(e.begin_step) * dt; break;
          case kEndTime: f64[r] = static_cast<double>(e.end_step) * dt; break;
          case kBeginHeight: f64[r] = e.begin_height; break;
          default: f64[r] = e.end_height; break;
        }
      }
      write_rows(ds[c].get(), {}, start, n, H5T_NATIVE_DOUBLE, f64.data(), path, column_name(c));
    }
  }

  // One committed batch: every column but end_step, flush, end_step, flush.
  void write_pending() {
    if (pending.empty()) return;
    for (int c = 0; c < kColumns; ++c)
      if (c != kEndStep) write_column(c);
    flush_file();
    write_column(kEndStep);
    flush_file();
    committed += static_cast<std::int64_t>(pending.size());
    pending.clear();
  }

  void close() {
    if (!file.valid()) return;
    write_pending();
    for (Handle& h : ds) h.reset();
    if (file.close() < 0) fail(path, "cannot close");
  }
};

ContactLogWriter::ContactLogWriter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

ContactLogWriter::ContactLogWriter(const std::string& path, double dt, const std::string& definition, double zmin,
                                   double zmax)
    : impl_(std::make_unique<Impl>()) {
  if (!(dt > 0) || !std::isfinite(dt))
    throw InputError(path + ": contact log needs a finite time step dt > 0, got " + std::to_string(dt));
  if (definition != "overlap" && definition != "cohesive")
    throw InputError(path + ": contact definition must be \"overlap\" or \"cohesive\", got \"" + definition + "\"");
  if (std::isnan(zmin) || std::isnan(zmax) || zmin > zmax)
    throw InputError(path + ": contact log band needs zmin <= zmax, got " + std::to_string(zmin) + ", " +
                     std::to_string(zmax));
  QuietErrors quiet;
  Impl& w = *impl_;
  w.path = path;
  w.dt = dt;
  // Built under a temporary name and renamed into place once SWMR writing
  // has started: a kill during creation leaves no half-made log at path.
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
                   "cannot create the contact log");
  {
    Handle group = make_group(w.file.get(), kGroup, path);
    attr_double(group.get(), "dt", dt, path);
    attr_strings(group.get(), "definition", {definition}, true, path);
    attr_double(group.get(), "zmin", zmin, path);
    attr_double(group.get(), "zmax", zmax, path);
    attr_strings(group.get(), "creator", {build_stamp()}, true, path);
    for (int c = 0; c < kColumns; ++c)
      w.ds[c] = create_extensible(group.get(), kSpecs[c].name, kSpecs[c].kind, {}, kChunkRows,
                                  c == kEndStep ? &kEndStepFill : nullptr, path, std::string("/") + kGroup);
  }
  checked(H5Fstart_swmr_write(w.file.get()), path, "cannot start SWMR writing");
  std::error_code ec;
  std::filesystem::rename(building, path, ec);
  if (ec) throw std::runtime_error(path + ": cannot create the contact log: " + ec.message());
  cleanup.done = true;
}

ContactLogWriter ContactLogWriter::reopen(const std::string& path, std::int64_t rows) {
  if (rows < 0) throw InputError(path + ": cannot keep " + std::to_string(rows) + " contact log rows");
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such contact log to append to");
  QuietErrors quiet;
  auto impl = std::make_unique<Impl>();
  Impl& w = *impl;
  w.path = path;
  // SWMR mode at once: a kill at any point of the resume leaves a file that
  // SWMR readers open.
  Handle fapl = file_access(path);
  const unsigned mode = H5F_ACC_RDWR | H5F_ACC_SWMR_WRITE;
  hid_t f = H5Fopen(path.c_str(), mode, fapl.get());
  if (f >= 0) {
    w.file = Handle(f, H5Fclose);
  } else {
    // A writer that was killed leaves the "open for writing" flag set.
    allow_crashed(fapl.get(), path);
    f = H5Fopen(path.c_str(), mode, fapl.get());
    if (f < 0) throw InputError(describe(path, "cannot open the contact log for appending"));
    w.file = Handle(f, H5Fclose);
    cover_allocated_space(f, path);
  }
  OpenLog log = open_log(f, path);
  w.dt = read_attr_double(log.group.get(), "dt", path);
  const std::size_t complete = complete_rows(log, path);
  if (static_cast<std::uint64_t>(rows) > complete)
    throw InputError(path + ": holds " + std::to_string(complete) + " complete contact rows, the checkpoint " +
                     std::to_string(rows));
  for (int c = 0; c < kColumns; ++c) w.ds[c] = std::move(log.ds[c]);
  log.group.reset();
  w.committed = rows;
  // Cut in the reverse order of appending (end_step first), so that a kill
  // during the cut leaves a valid log too.
  const auto keep = static_cast<hsize_t>(rows);
  set_rows(w.ds[kEndStep].get(), {}, keep, path, column_name(kEndStep));
  w.flush_file();
  for (int c = 0; c < kColumns; ++c)
    if (c != kEndStep) set_rows(w.ds[c].get(), {}, keep, path, column_name(c));
  w.flush_file();
  return ContactLogWriter(std::move(impl));
}

ContactLogWriter::~ContactLogWriter() {
  if (!impl_) return;
  try {
    close();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "plugflow: %s\n", e.what());
  }
}

ContactLogWriter::ContactLogWriter(ContactLogWriter&&) noexcept = default;

ContactLogWriter& ContactLogWriter::operator=(ContactLogWriter&& other) noexcept {
  if (this != &other) {
    ContactLogWriter old(std::move(*this));  // closes the current file, if any
    impl_ = std::move(other.impl_);
  }
  return *this;
}

namespace {
[[noreturn]] void closed_writer() { throw std::logic_error("ContactLogWriter: used after close or move"); }
}  // namespace

void ContactLogWriter::append(const std::vector<ContactEnd>& ended) {
  if (!impl_) closed_writer();
  Impl& w = *impl_;
  for (const ContactEnd& e : ended)
    if (e.end_step < 0)
      throw std::invalid_argument(w.path + ": contact " + std::to_string(e.id_a) + "-" + std::to_string(e.id_b) +
                                  " ends at step " + std::to_string(e.end_step));
  w.pending.insert(w.pending.end(), ended.begin(), ended.end());
  if (w.pending.size() >= kBatch) {
    QuietErrors quiet;
    w.write_pending();
  }
}

void ContactLogWriter::flush() {
  if (!impl_) closed_writer();
  QuietErrors quiet;
  if (impl_->pending.empty())
    impl_->flush_file();
  else
    impl_->write_pending();
}

void ContactLogWriter::close() {
  if (!impl_) return;
  QuietErrors quiet;
  std::unique_ptr<Impl> impl = std::move(impl_);
  impl->close();
}

std::int64_t ContactLogWriter::rows() const {
  return impl_ ? impl_->committed + static_cast<std::int64_t>(impl_->pending.size()) : 0;
}
std::int64_t ContactLogWriter::committed_rows() const { return impl_ ? impl_->committed : 0; }
double ContactLogWriter::dt() const { return impl_ ? impl_->dt : 0; }

const std::string& ContactLogWriter::path() const {
  static const std::string none;
  return impl_ ? impl_->path : none;
}

void read_contact_log_chunks(const std::string& path, std::size_t chunk_rows,
                             const std::function<void(const ContactLogRows&)>& visit) {
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such contact log");
  if (chunk_rows == 0) throw std::invalid_argument("read_contact_log_chunks: chunk_rows must be positive");
  QuietErrors quiet;
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);  // already open plain here
  if (f < 0) throw InputError(describe(path, "cannot open the contact log"));
  Handle file(f, H5Fclose);
  const OpenLog log = open_log(f, path);
  ContactLogRows chunk;
  chunk.dt = read_attr_double(log.group.get(), "dt", path);
  chunk.definition = read_attr_string(log.group.get(), "definition", path);
  chunk.zmin = read_attr_double(log.group.get(), "zmin", path);
  chunk.zmax = read_attr_double(log.group.get(), "zmax", path);
  chunk.creator = read_attr_string(log.group.get(), "creator", path);
  const hsize_t rows = complete_rows(log, path);
  std::vector<std::int64_t>* ints[kColumns] = {&chunk.id_a, &chunk.id_b, &chunk.begin_step, nullptr,
                                               nullptr,     nullptr,     nullptr,           &chunk.end_step};
  std::vector<double>* reals[kColumns] = {nullptr,             nullptr,         nullptr,          &chunk.begin_time,
                                          &chunk.begin_height, &chunk.end_time, &chunk.end_height, nullptr};
  hsize_t first = 0;
  do {  // an empty log still reports its attributes once
    const hsize_t count = std::min<hsize_t>(chunk_rows, rows - first);
    for (int c = 0; c < kColumns; ++c) {
      if (ints[c] != nullptr)
        *ints[c] = read_rows<std::int64_t>(log.ds[c].get(), first, count, H5T_NATIVE_INT64, path, column_name(c));
      else
        *reals[c] = read_rows<double>(log.ds[c].get(), first, count, H5T_NATIVE_DOUBLE, path, column_name(c));
    }
    visit(chunk);
    first += count;
  } while (first < rows);
}

ContactLogRows read_contact_log(const std::string& path) {
  ContactLogRows out;
  bool first = true;
  read_contact_log_chunks(path, std::numeric_limits<std::size_t>::max(), [&](const ContactLogRows& chunk) {
    if (first) {
      out = chunk;
      first = false;
      return;
    }
    auto append = [](auto& to, const auto& from) { to.insert(to.end(), from.begin(), from.end()); };
    append(out.id_a, chunk.id_a);
    append(out.id_b, chunk.id_b);
    append(out.begin_step, chunk.begin_step);
    append(out.end_step, chunk.end_step);
    append(out.begin_time, chunk.begin_time);
    append(out.end_time, chunk.end_time);
    append(out.begin_height, chunk.begin_height);
    append(out.end_height, chunk.end_height);
  });
  return out;
}

}  // namespace plugflow

#pragma once
// HDF5 plumbing shared by the crash-safe writers (dump.h5: io/h5md_writer,
// contacts.h5: io/contact_log_writer). See io/h5md_writer.hpp for why each
// piece is there: SWMR write mode, paged file space, no chunk cache, and the
// repair of a file whose writer was killed (allow_crashed +
// cover_allocated_space).
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

namespace plugflow::hdf5 {

constexpr hsize_t kPageSize = 4096;  // file space page = the smallest OS page

// Owns one HDF5 identifier.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  Handle(Handle&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = H5I_INVALID_HID; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      closer_ = o.closer_;
      o.id_ = H5I_INVALID_HID;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  void reset() {
    if (id_ >= 0 && closer_ != nullptr) closer_(id_);
    id_ = H5I_INVALID_HID;
  }
  herr_t close() {
    herr_t r = 0;
    if (id_ >= 0 && closer_ != nullptr) r = closer_(id_);
    id_ = H5I_INVALID_HID;
    return r;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Closer closer_ = nullptr;
};

// Turns off HDF5's printing of its error stack while in scope: failures
// become exceptions that carry the innermost HDF5 message instead.
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// The innermost message on HDF5's error stack ("" if none).
std::string hdf5_reason();
// path + ": " + what, with the HDF5 reason appended when there is one.
std::string describe(const std::string& path, const std::string& what);
[[noreturn]] void fail(const std::string& path, const std::string& what);
Handle checked(hid_t id, Handle::Closer closer, const std::string& path, const std::string& what);
void checked(herr_t r, const std::string& path, const std::string& what);

enum class Kind { f64, i64, i32, u8 };
hid_t file_type(Kind k);
std::size_t bytes_of(Kind k);

// Paged file space (kPageSize pages): each metadata write is one
// single-page write(), which a SIGKILL cannot tear.
Handle file_creation(const std::string& path);
// 1.10 file format (for SWMR), no chunk cache, file locking where possible.
Handle file_access(const std::string& path);

// Attributes (written before SWMR starts; SWMR cannot add attributes).
void attr_ints(hid_t obj, const char* name, const std::vector<int>& v, bool scalar, const std::string& path);
// Fixed-length, null-terminated ASCII strings.
void attr_strings(hid_t obj, const char* name, const std::vector<std::string>& v, bool scalar,
                  const std::string& path);
Handle make_group(hid_t parent, const char* name, const std::string& path);

// A chunked dataset [0, shape...] extensible along its first dimension, in
// chunks of chunk_rows rows. fill: its int64 fill value, or nullptr: no fill
// value is ever written (rows past the written ones are garbage).
Handle create_extensible(hid_t group, const char* name, Kind kind, const std::vector<hsize_t>& shape,
                         hsize_t chunk_rows, const std::int64_t* fill, const std::string& path,
                         const std::string& element);

hsize_t extent0(hid_t ds, const std::string& path, const std::string& what);
// Sets the number of rows of ds to start + count and writes rows [start, start + count).
void write_rows(hid_t ds, const std::vector<hsize_t>& shape, hsize_t start, hsize_t count, hid_t type,
                const void* data, const std::string& path, const std::string& what);
void set_rows(hid_t ds, const std::vector<hsize_t>& shape, hsize_t rows, const std::string& path,
              const std::string& what);
// Of a dataset [rows, shape[0], shape[1:]...] with at least row + 1 rows:
// writes [row, first .. first + count, all of the rest] (a frame written a
// piece of the grains at a time).
void write_row_part(hid_t ds, const std::vector<hsize_t>& shape, hsize_t row, hsize_t first, hsize_t count,
                    hid_t type, const void* data, const std::string& path, const std::string& what);

// Rows [first, first + rows) of a 1-D or row-major dataset's first dimension
// (1-D datasets only: the element count is rows).
template <class T>
std::vector<T> read_rows(hid_t ds, hsize_t first, hsize_t rows, hid_t type, const std::string& path,
                         const std::string& what) {
  std::vector<T> out(rows);
  if (rows == 0) return out;
  Handle fspace = checked(H5Dget_space(ds), H5Sclose, path, "cannot get dataspace of " + what);
  const hsize_t start[1] = {first}, count[1] = {rows};
  checked(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start, nullptr, count, nullptr), path,
          "cannot select rows of " + what);
  Handle mspace = checked(H5Screate_simple(1, count, nullptr), H5Sclose, path, "cannot create dataspace");
  checked(H5Dread(ds, type, mspace.get(), fspace.get(), H5P_DEFAULT, out.data()), path, "cannot read " + what);
  return out;
}
template <class T>
std::vector<T> read_rows(hid_t ds, hsize_t rows, hid_t type, const std::string& path, const std::string& what) {
  return read_rows<T>(ds, 0, rows, type, path, what);
}

// Lets H5Fopen take a file whose writer was killed, as `h5clear -s -m` does:
// clears the "open for writing" flag and skips the end-of-file check.
void allow_crashed(hid_t fapl, const std::string& path);
// Raises the end of allocated space of a killed writer's file (opened with
// allow_crashed) over every chunk, so plain readers can read it and new
// allocations do not overlap old chunks.
void cover_allocated_space(hid_t f, const std::string& path);

}  // namespace plugflow::hdf5

#include "io/hdf5_support.hpp"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

namespace plugflow::hdf5 {
namespace {

herr_t keep_innermost(unsigned, const H5E_error2_t* err, void* out) {
  if (err->desc != nullptr && err->desc[0] != '\0') *static_cast<std::string*>(out) = err->desc;
  return 0;
}

}  // namespace

std::string hdf5_reason() {
  std::string reason;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, keep_innermost, &reason);
  return reason;
}

std::string describe(const std::string& path, const std::string& what) {
  const std::string why = hdf5_reason();
  return path + ": " + what + (why.empty() ? std::string() : " (HDF5: " + why + ")");
}

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(describe(path, what));
}

Handle checked(hid_t id, Handle::Closer closer, const std::string& path, const std::string& what) {
  if (id < 0) fail(path, what);
  return Handle(id, closer);
}

void checked(herr_t r, const std::string& path, const std::string& what) {
  if (r < 0) fail(path, what);
}

hid_t file_type(Kind k) {
  switch (k) {
    case Kind::f64: return H5T_IEEE_F64LE;
    case Kind::i64: return H5T_STD_I64LE;
    case Kind::i32: return H5T_STD_I32LE;
    case Kind::u8: return H5T_STD_U8LE;
  }
  return H5T_IEEE_F64LE;
}

std::size_t bytes_of(Kind k) {
  switch (k) {
    case Kind::f64: return 8;
    case Kind::i64: return 8;
    case Kind::i32: return 4;
    case Kind::u8: return 1;
  }
  return 8;
}

// Paged file space: every metadata block smaller than a page lies inside one
// 4 KiB page, so each metadata write is one single-page write(), which a
// SIGKILL cannot tear (the kernel checks for a fatal signal between pages).
Handle file_creation(const std::string& path) {
  Handle fcpl = checked(H5Pcreate(H5P_FILE_CREATE), H5Pclose, path, "cannot create file creation list");
  checked(H5Pset_file_space_strategy(fcpl.get(), H5F_FSPACE_STRATEGY_PAGE, false, 1), path,
          "cannot select paged file space");
  checked(H5Pset_file_space_page_size(fcpl.get(), kPageSize), path, "cannot set the file space page size");
  return fcpl;
}

Handle file_access(const std::string& path) {
  Handle fapl = checked(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, path, "cannot create file access list");
  // SWMR needs the 1.10 file format.
  checked(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_LATEST, H5F_LIBVER_LATEST), path,
          "cannot select the HDF5 1.10 file format");
  // No chunk cache (set here, since H5Fstart_swmr_write reopens every
  // dataset with the file's defaults): each H5Dwrite goes straight to the
  // file, a flush rewrites no chunk, and a frame costs one write per element.
  int mdc_elmts = 0;
  std::size_t slots = 0, bytes = 0;
  double w0 = 0;
  checked(H5Pget_cache(fapl.get(), &mdc_elmts, &slots, &bytes, &w0), path, "cannot read the cache settings");
  checked(H5Pset_cache(fapl.get(), mdc_elmts, slots, 0, w0), path, "cannot turn off the chunk cache");
#if H5_VERSION_GE(1, 10, 7)
  // Lock where the file system can, carry on where it cannot (some network
  // file systems have no flock).
  checked(H5Pset_file_locking(fapl.get(), true, true), path, "cannot set file locking");
#endif
  return fapl;
}

// ---- attributes (written before SWMR starts; SWMR cannot add attributes)

void attr_ints(hid_t obj, const char* name, const std::vector<int>& v, bool scalar,
               const std::string& path) {
  const hsize_t dims[1] = {v.size()};
  Handle space = checked(scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, dims, nullptr),
                         H5Sclose, path, "cannot create dataspace");
  Handle attr = checked(H5Acreate2(obj, name, H5T_STD_I32LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                        H5Aclose, path, std::string("cannot create attribute ") + name);
  checked(H5Awrite(attr.get(), H5T_NATIVE_INT, v.data()), path,
          std::string("cannot write attribute ") + name);
}

// Fixed-length, null-terminated ASCII strings (as H5MD recommends).
void attr_strings(hid_t obj, const char* name, const std::vector<std::string>& v, bool scalar,
                  const std::string& path) {
  std::size_t width = 1;
  for (const auto& s : v) width = std::max(width, s.size() + 1);
  std::string packed(width * v.size(), '\0');
  for (std::size_t i = 0; i < v.size(); ++i) packed.replace(i * width, v[i].size(), v[i]);
  Handle type = checked(H5Tcopy(H5T_C_S1), H5Tclose, path, "cannot create string type");
  checked(H5Tset_size(type.get(), width), path, "cannot size string type");
  checked(H5Tset_strpad(type.get(), H5T_STR_NULLTERM), path, "cannot pad string type");
  const hsize_t dims[1] = {v.size()};
  Handle space = checked(scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, dims, nullptr),
                         H5Sclose, path, "cannot create dataspace");
  Handle attr = checked(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                        H5Aclose, path, std::string("cannot create attribute ") + name);
  checked(H5Awrite(attr.get(), type.get(), packed.data()), path,
          std::string("cannot write attribute ") + name);
}

Handle make_group(hid_t parent, const char* name, const std::string& path) {
  return checked(H5Gcreate2(parent, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose, path,
                 std::string("cannot create group ") + name);
}

Handle create_extensible(hid_t group, const char* name, Kind kind, const std::vector<hsize_t>& shape,
                         hsize_t chunk_rows, const std::int64_t* fill, const std::string& path,
                         const std::string& element) {
  std::vector<hsize_t> dims{0}, maxdims{H5S_UNLIMITED}, chunk{chunk_rows};
  for (hsize_t s : shape) {
    dims.push_back(s);
    maxdims.push_back(s);
    chunk.push_back(s);
  }
  const int rank = static_cast<int>(dims.size());
  Handle space = checked(H5Screate_simple(rank, dims.data(), maxdims.data()), H5Sclose, path,
                         "cannot create dataspace");
  Handle dcpl = checked(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, path, "cannot create dataset properties");
  checked(H5Pset_chunk(dcpl.get(), rank, chunk.data()), path, "cannot set chunking");
  if (fill != nullptr)
    checked(H5Pset_fill_value(dcpl.get(), H5T_NATIVE_INT64, fill), path, "cannot set fill value");
  else
    checked(H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER), path, "cannot set fill time");
  return checked(H5Dcreate2(group, name, file_type(kind), space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
                 H5Dclose, path, "cannot create " + element + "/" + name);
}

hsize_t extent0(hid_t ds, const std::string& path, const std::string& what) {
  Handle space = checked(H5Dget_space(ds), H5Sclose, path, "cannot get dataspace of " + what);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 1) fail(path, "cannot get rank of " + what);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims[0];
}

// Sets the number of rows of ds to start + count and writes rows [start, start + count).
namespace {
// The block [offset, offset + counts) of ds, from contiguous memory.
void write_block(hid_t ds, const std::vector<hsize_t>& offset, const std::vector<hsize_t>& counts, hid_t type,
                 const void* data, const std::string& path, const std::string& what) {
  Handle fspace = checked(H5Dget_space(ds), H5Sclose, path, "cannot get dataspace of " + what);
  checked(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, offset.data(), nullptr, counts.data(), nullptr),
          path, "cannot select rows of " + what);
  Handle mspace = checked(H5Screate_simple(static_cast<int>(counts.size()), counts.data(), nullptr), H5Sclose,
                          path, "cannot create dataspace");
  checked(H5Dwrite(ds, type, mspace.get(), fspace.get(), H5P_DEFAULT, data), path, "cannot write " + what);
}
}  // namespace

void write_rows(hid_t ds, const std::vector<hsize_t>& shape, hsize_t start, hsize_t count,
                hid_t type, const void* data, const std::string& path, const std::string& what) {
  std::vector<hsize_t> dims{start + count}, offset{start}, counts{count};
  for (hsize_t s : shape) {
    dims.push_back(s);
    offset.push_back(0);
    counts.push_back(s);
  }
  checked(H5Dset_extent(ds, dims.data()), path, "cannot extend " + what);
  write_block(ds, offset, counts, type, data, path, what);
}

void write_row_part(hid_t ds, const std::vector<hsize_t>& shape, hsize_t row, hsize_t first, hsize_t count,
                    hid_t type, const void* data, const std::string& path, const std::string& what) {
  std::vector<hsize_t> offset{row, first}, counts{1, count};
  for (std::size_t d = 1; d < shape.size(); ++d) {
    offset.push_back(0);
    counts.push_back(shape[d]);
  }
  write_block(ds, offset, counts, type, data, path, what);
}

void set_rows(hid_t ds, const std::vector<hsize_t>& shape, hsize_t rows, const std::string& path,
              const std::string& what) {
  std::vector<hsize_t> dims{rows};
  dims.insert(dims.end(), shape.begin(), shape.end());
  checked(H5Dset_extent(ds, dims.data()), path, "cannot resize " + what);
}

// Lets H5Fopen take a dump whose writer was killed, as `h5clear -s -m` does
// (library properties without a public setter): clear the "open for
// writing" flag, and accept a file shorter than its recorded end of
// allocated space (a chunk allocated but not yet filled when it died).
void allow_crashed(hid_t fapl, const std::string& path) {
  hbool_t yes = true;
  checked(H5Pset(fapl, "clear_status_flags", &yes), path, "cannot ask to clear the status flags");
  checked(H5Pset(fapl, "skip_eof_check", &yes), path, "cannot ask to skip the end-of-file check");
}

namespace {

// After a kill, the end of allocated space recorded in the superblock (EOA)
// can lag behind chunks the writer had allocated, and the file can end
// before the unwritten tail of a chunk. Plain readers refuse to read past
// the EOA, and new allocations start there, so raise it over every chunk.
struct ChunkEnd {
  haddr_t end = 0;
  hsize_t largest = 0;
  std::string error;
  int fail(const char* name, const char* what) {
    error = std::string(name) + ": " + what + " (HDF5: " + hdf5_reason() + ")";
    return -1;
  }
};

herr_t visit_chunk_ends(hid_t file, const char* name, const H5O_info_t* info, void* data) {
  if (info->type != H5O_TYPE_DATASET) return 0;
  auto& out = *static_cast<ChunkEnd*>(data);
  Handle ds(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) return out.fail(name, "cannot open");
  Handle dcpl(H5Dget_create_plist(ds.get()), H5Pclose);
  if (!dcpl.valid()) return out.fail(name, "cannot get its properties");
  if (H5Pget_layout(dcpl.get()) != H5D_CHUNKED) return 0;
  const int rank = H5Pget_chunk(dcpl.get(), 0, nullptr);
  if (rank < 1) return out.fail(name, "cannot get its chunk shape");
  std::vector<hsize_t> chunk(static_cast<std::size_t>(rank)), offset(chunk.size(), 0);
  H5Pget_chunk(dcpl.get(), rank, chunk.data());
  Handle type(H5Dget_type(ds.get()), H5Tclose);
  hsize_t chunk_bytes = type.valid() ? H5Tget_size(type.get()) : 8;
  for (hsize_t c : chunk) chunk_bytes *= c;
  out.largest = std::max(out.largest, chunk_bytes);
  hsize_t count = 0;
  Handle space(H5Dget_space(ds.get()), H5Sclose);  // (1.10.8 refuses H5S_ALL here)
  if (!space.valid() || H5Dget_num_chunks(ds.get(), space.get(), &count) < 0)
    return out.fail(name, "cannot count its chunks");
  // Chunks lie along the first (unlimited) dimension only. The count covers
  // the extent; look on past it for chunks whose extent never reached disk.
  hsize_t misses = 0;
  for (hsize_t j = 0; j < count || misses < 8; ++j) {
    offset[0] = j * chunk[0];
    unsigned mask = 0;
    haddr_t addr = HADDR_UNDEF;
    hsize_t size = 0;
    if (H5Dget_chunk_info_by_coord(ds.get(), offset.data(), &mask, &addr, &size) < 0 || addr == HADDR_UNDEF) {
      ++misses;
      continue;
    }
    misses = 0;
    out.end = std::max<haddr_t>(out.end, addr + size);
  }
  return 0;
}

}  // namespace

void cover_allocated_space(hid_t f, const std::string& path) {
  // In SWMR mode the superblock's EOA may even lag metadata that was
  // written: first cover the whole file, so that the chunk indexes can be read.
  checked(H5Fincrement_filesize(f, 0), path, "cannot set the end of allocated space");
  ChunkEnd chunks;
  if (H5Ovisit2(f, H5_INDEX_NAME, H5_ITER_NATIVE, visit_chunk_ends, &chunks, H5O_INFO_BASIC) < 0)
    fail(path, "cannot list the chunks" + (chunks.error.empty() ? std::string() : " of " + chunks.error));
  haddr_t eoa = 0;
  checked(H5Fget_eoa(f, &eoa), path, "cannot get the end of allocated space");
  const auto eof = static_cast<haddr_t>(std::filesystem::file_size(path));
  // Every chunk found, and at least one chunk's length past the end of the
  // file (the one being written when the writer died), on a page boundary.
  haddr_t target = std::max<haddr_t>({chunks.end, eof + chunks.largest, eoa});
  target = (target + kPageSize - 1) / kPageSize * kPageSize;
  const haddr_t base = std::max(eoa, eof);
  checked(H5Fincrement_filesize(f, target > base ? target - base : 0), path,
          "cannot set the end of allocated space");
}

}  // namespace plugflow::hdf5

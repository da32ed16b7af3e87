#include "io/hdf5_read.hpp"

#include "io/input_error.hpp"

namespace plugflow::hdf5 {

std::string reason_or_unknown() {
  const std::string reason = hdf5_reason();
  return reason.empty() ? std::string("unknown HDF5 error") : reason;
}

bool link_exists(hid_t file, const std::string& name) {
  std::size_t pos = 0;
  while (true) {
    pos = name.find('/', pos + 1);
    const std::string part = name.substr(0, pos);
    if (H5Lexists(file, part.c_str(), H5P_DEFAULT) <= 0) return false;
    if (pos == std::string::npos) return true;
  }
}

Handle open_dataset(hid_t file, const std::string& path, const std::string& name, const std::string& why) {
  if (!link_exists(file, name)) throw InputError(path + ": dump.h5 has no " + name + ": " + why);
  Handle d(H5Dopen2(file, name.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d.valid()) throw InputError(path + ": cannot open " + name + ": " + reason_or_unknown());
  return d;
}

std::vector<hsize_t> dims_of(hid_t dataset, const std::string& path, const std::string& name) {
  Handle space(H5Dget_space(dataset), H5Sclose);
  if (!space.valid()) throw InputError(path + ": cannot read the shape of " + name + ": " + reason_or_unknown());
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) throw InputError(path + ": cannot read the shape of " + name + ": " + reason_or_unknown());
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

void read_rows(hid_t dataset, const std::string& path, const std::string& name, hsize_t first, hsize_t count,
               hid_t mem_type, void* out) {
  const std::vector<hsize_t> dims = dims_of(dataset, path, name);
  if (dims.empty() || first + count > dims[0])
    throw InputError(path + ": " + name + " has fewer rows than asked for (" +
                     std::to_string(dims.empty() ? 0 : dims[0]) + " < " + std::to_string(first + count) + ")");
  if (count == 0) return;
  std::vector<hsize_t> start(dims.size(), 0), extent = dims;
  start[0] = first;
  extent[0] = count;
  Handle file_space(H5Dget_space(dataset), H5Sclose);
  Handle mem_space(H5Screate_simple(static_cast<int>(extent.size()), extent.data(), nullptr), H5Sclose);
  if (!file_space.valid() || !mem_space.valid() ||
      H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, extent.data(), nullptr) < 0 ||
      H5Dread(dataset, mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, out) < 0)
    throw InputError(path + ": cannot read " + name + ": " + reason_or_unknown());
}

std::size_t row_width(const std::vector<hsize_t>& dims) {
  std::size_t w = 1;
  for (std::size_t k = 1; k < dims.size(); ++k) w *= static_cast<std::size_t>(dims[k]);
  return w;
}

}  // namespace plugflow::hdf5

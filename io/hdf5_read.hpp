#pragma once
// Checked reads from an HDF5 file, shared by the dump readers
// (analysis/dump_reader: the streaming reader; analysis/observables_reader:
// single tables and frames). Every failure is an InputError that names the
// file, the dataset and, where HDF5 gave one, its reason.
#include <hdf5.h>

#include <string>
#include <vector>

#include "io/hdf5_support.hpp"

namespace plugflow::hdf5 {

// The innermost HDF5 message, or "unknown HDF5 error".
std::string reason_or_unknown();

// Whether the link `name` ("/a/b/c") exists: every component is checked, as
// H5Lexists fails (rather than says no) on a missing parent.
bool link_exists(hid_t file, const std::string& name);

// Opens dataset `name` of `file` (`path` is the file, for messages);
// missing: "PATH: dump.h5 has no NAME: WHY".
Handle open_dataset(hid_t file, const std::string& path, const std::string& name, const std::string& why);

// The dataset's dimensions.
std::vector<hsize_t> dims_of(hid_t dataset, const std::string& path, const std::string& name);

// Reads `count` entries of the leading dimension from `first`, each a block
// of the remaining dimensions, converted to mem_type, into `out`.
void read_rows(hid_t dataset, const std::string& path, const std::string& name, hsize_t first, hsize_t count,
               hid_t mem_type, void* out);

// Entries per row: the product of the dimensions after the first.
std::size_t row_width(const std::vector<hsize_t>& dims);

}  // namespace plugflow::hdf5

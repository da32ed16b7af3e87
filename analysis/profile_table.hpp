#pragma once
// Reading DIR/analysis/profiles.csv (SPEC 5), the per-slab table that
// `plugflow-analyze profiles` writes: any number of leading comment lines
// starting with '#', one header row of comma-separated column names, then one
// row of numbers per slab ("nan"/"inf" allowed). The plug-width and rheology
// fits read only this file.
#include <cstddef>
#include <string>
#include <vector>

namespace plugflow::analysis {

struct ProfileTable {
  std::string source;               // file name, for messages
  std::vector<std::string> names;   // header, in file order
  std::vector<std::vector<double>> columns;  // columns[i] belongs to names[i]

  std::size_t rows() const { return columns.empty() ? 0 : columns.front().size(); }
  bool has(const std::string& name) const;
  // Throws InputError "<source>: no column `name` (columns: ...)".
  const std::vector<double>& column(const std::string& name) const;
  // The column if present, otherwise zeros (used for the optional _err twins).
  std::vector<double> column_or_zero(const std::string& name) const;
  // Throws InputError naming the first of `names` that is missing.
  void require(const std::vector<std::string>& names) const;
};

// Parses CSV text; `source` is used in messages. Throws InputError for an
// empty file, a row with the wrong number of fields, or a field that is not a
// number (naming the line and column).
ProfileTable parse_profile_table(const std::string& text, const std::string& source);

// Reads a CSV file; a missing or unreadable file is an InputError.
ProfileTable read_profile_table(const std::string& path);

// Reads RUN_DIR/analysis/profiles.csv; when it does not exist the InputError
// says "run `plugflow-analyze profiles RUN_DIR` first".
ProfileTable read_profiles(const std::string& run_dir);

}  // namespace plugflow::analysis

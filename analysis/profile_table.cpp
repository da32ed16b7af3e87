#include "analysis/profile_table.hpp"

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/input_error.hpp"

namespace plugflow::analysis {

namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::string field;
  std::istringstream in(line);
  while (std::getline(in, field, ',')) out.push_back(trim(field));
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

}  // namespace

bool ProfileTable::has(const std::string& name) const {
  for (const auto& n : names)
    if (n == name) return true;
  return false;
}

const std::vector<double>& ProfileTable::column(const std::string& name) const {
  for (std::size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return columns[i];
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  throw InputError(source + ": no column `" + name + "` (columns: " + list + ")");
}

std::vector<double> ProfileTable::column_or_zero(const std::string& name) const {
  if (has(name)) return column(name);
  return std::vector<double>(rows(), 0.0);
}

void ProfileTable::require(const std::vector<std::string>& wanted) const {
  for (const auto& n : wanted) (void)column(n);
}

ProfileTable parse_profile_table(const std::string& text, const std::string& source) {
  ProfileTable table;
  table.source = source;
  std::istringstream in(text);
  std::string line;
  std::size_t line_no = 0;
  bool have_header = false;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const auto fields = split(t);
    if (!have_header) {
      table.names = fields;
      for (const auto& n : table.names)
        if (n.empty()) throw InputError(source + ":" + std::to_string(line_no) + ": empty column name in the header");
      table.columns.assign(table.names.size(), {});
      have_header = true;
      continue;
    }
    if (fields.size() != table.names.size())
      throw InputError(source + ":" + std::to_string(line_no) + ": expected " + std::to_string(table.names.size()) +
                       " fields as in the header, found " + std::to_string(fields.size()));
    for (std::size_t i = 0; i < fields.size(); ++i) {
      const char* begin = fields[i].c_str();
      char* end = nullptr;
      errno = 0;
      const double v = std::strtod(begin, &end);
      if (fields[i].empty() || end == begin || *end != '\0')
        throw InputError(source + ":" + std::to_string(line_no) + ": column `" + table.names[i] +
                         "`: expected a number, found `" + fields[i] + "`");
      table.columns[i].push_back(v);
    }
  }
  if (!have_header) throw InputError(source + ": no header row (expected a line of column names such as z,phi,...)");
  return table;
}

ProfileTable read_profile_table(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path + ": cannot open the file");
  std::ostringstream text;
  text << in.rdbuf();
  return parse_profile_table(text.str(), path);
}

ProfileTable read_profiles(const std::string& run_dir) {
  const std::string path = (std::filesystem::path(run_dir) / "analysis" / "profiles.csv").string();
  if (!std::filesystem::exists(path))
    throw InputError(path + ": no such file; run `plugflow-analyze profiles " + run_dir + "` first");
  return read_profile_table(path);
}

}  // namespace plugflow::analysis

#include "io/lammps_data.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string_view>
#include <unordered_map>
#include <utility>

#if defined(__unix__)
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#endif

#include "engine/neighbour_list.hpp"
#include "io/input_error.hpp"

namespace plugflow {

namespace {

constexpr double kMyPi = 3.14159265358979323846;  // LAMMPS MathConst::MY_PI
constexpr double kMinBoxLength = 2.2;              // d; the minimum image convention needs more

// Grouped exactly as LAMMPS 29Sep2021 evaluates 4.0*MY_PI/3.0 * r*r*r; mass = volume * density.
double sphere_volume(double r) { return 4.0 * kMyPi / 3.0 * r * r * r; }

std::string g17(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

[[noreturn]] void fail(const std::string& path, long line, const std::string& what) {
  if (line > 0) throw InputError(path + ", line " + std::to_string(line) + ": " + what);
  throw InputError(path + ": " + what);
}

std::string_view trim(std::string_view s) {
  const auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; };
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

// The line without its comment, trimmed.
std::string_view content_of(std::string_view line) {
  const auto hash = line.find('#');
  return trim(hash == std::string_view::npos ? line : line.substr(0, hash));
}

// The whitespace-separated words of s, into `out` (kept by the caller from
// line to line: no allocation per line).
void tokens_into(std::string_view s, std::vector<std::string_view>& out) {
  out.clear();
  std::size_t k = 0;
  while (k < s.size()) {
    while (k < s.size() && (s[k] == ' ' || s[k] == '\t')) ++k;
    const std::size_t start = k;
    while (k < s.size() && s[k] != ' ' && s[k] != '\t') ++k;
    if (k > start) out.push_back(s.substr(start, k - start));
  }
}

std::vector<std::string_view> tokens_of(std::string_view s) {
  std::vector<std::string_view> out;
  tokens_into(s, out);
  return out;
}

std::string join(const std::vector<std::string_view>& tokens, std::size_t from) {
  std::string out;
  for (std::size_t k = from; k < tokens.size(); ++k) {
    if (!out.empty()) out += ' ';
    out += tokens[k];
  }
  return out;
}

bool starts_with_letter(std::string_view s) {
  return !s.empty() && ((s[0] >= 'a' && s[0] <= 'z') || (s[0] >= 'A' && s[0] <= 'Z'));
}

bool looks_numeric(std::string_view t) {
  return !t.empty() && ((t[0] >= '0' && t[0] <= '9') || t[0] == '-' || t[0] == '+' || t[0] == '.');
}

bool parse_double(std::string_view t, double& out) {
  if (t.size() > 1 && t[0] == '+' && t[1] != '-') t.remove_prefix(1);
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), out);
  return ec == std::errc() && end == t.data() + t.size() && std::isfinite(out);
}

bool parse_int(std::string_view t, std::int64_t& out) {
  if (t.size() > 1 && t[0] == '+' && t[1] != '-') t.remove_prefix(1);
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), out);
  return ec == std::errc() && end == t.data() + t.size();
}

// Section keywords of LAMMPS read_data. A line starting with a letter ends
// any section we skip; inside Atoms and Velocities only these end it, so a
// stray word there is reported as a bad line instead of silently opening a
// section.
bool is_section_keyword(const std::string& k) {
  static const std::array<const char*, 25> keywords = {
      "Atoms", "Velocities", "Masses", "Ellipsoids", "Lines", "Triangles", "Bodies", "Bonds",
      "Angles", "Dihedrals", "Impropers", "Pair Coeffs", "PairIJ Coeffs", "Bond Coeffs",
      "Angle Coeffs", "Dihedral Coeffs", "Improper Coeffs", "BondBond Coeffs", "BondAngle Coeffs",
      "MiddleBondTorsion Coeffs", "EndBondTorsion Coeffs", "AngleTorsion Coeffs",
      "AngleAngleTorsion Coeffs", "BondBond13 Coeffs", "AngleAngle Coeffs"};
  return std::find(keywords.begin(), keywords.end(), k) != keywords.end();
}

// First word of the comment on a section line ("Atoms # sphere" -> "sphere").
std::string style_hint(std::string_view line) {
  const auto hash = line.find('#');
  if (hash == std::string_view::npos) return {};
  const auto words = tokens_of(trim(line.substr(hash + 1)));
  return words.empty() ? std::string{} : std::string(words[0]);
}

bool is_other_atom_style(const std::string& hint) {
  static const std::array<const char*, 16> styles = {
      "atomic", "charge", "bond", "angle", "molecular", "full", "ellipsoid", "dipole",
      "hybrid", "body", "line", "tri", "peri", "spin", "template", "electron"};
  return std::find(styles.begin(), styles.end(), hint) != styles.end();
}

// Wraps coord into [lo, hi) as LAMMPS's Domain::remap does (so that a grain
// outside the box lands where LAMMPS puts it), then returns coord - lo in
// [0, hi - lo) with the wraps counted in image. False if image overflows.
bool remap(double coord, double lo, double hi, std::int64_t& image, double& out) {
  const double length = hi - lo;
  constexpr double kLimit = 2147483647.0;
  const double jump = std::floor((coord - lo) / length);
  if (!(std::abs(jump) < kLimit)) return false;
  if (std::abs(jump) > 1024.0) {  // far outside: one jump instead of a long loop
    coord -= jump * length;
    image += static_cast<std::int64_t>(jump);
  }
  while (coord < lo) {
    coord += length;
    --image;
  }
  while (coord >= hi) {
    coord -= length;
    ++image;
  }
  coord = std::max(coord, lo);
  out = coord - lo;
  image += Box::wrap(out, length);  // coord - lo can round up to length when lo != 0
  return std::abs(image) <= static_cast<std::int64_t>(kLimit);
}

// The file's bytes: mapped where it is a regular file, its pages all in one
// call (MAP_POPULATE), else read into a string (a pipe, say). Read into a
// string of its size, the file's text was first zeroed and faulted in page
// by page: 17 to 23 ms of a 4.4 MB file on a VM where a page fault costs 10
// to 13 us (bench/README.md, session 18).
class FileText {
 public:
  explicit FileText(std::string text) : owned_(std::move(text)) {}
  FileText(const char* mapped, std::size_t size) : mapped_(mapped), size_(size) {}
  FileText(FileText&& other) noexcept
      : owned_(std::move(other.owned_)), mapped_(std::exchange(other.mapped_, nullptr)), size_(other.size_) {}
  FileText& operator=(FileText&&) = delete;
  ~FileText() { release(); }
  std::string_view view() const { return mapped_ ? std::string_view(mapped_, size_) : std::string_view(owned_); }
  void release() {
#if defined(__unix__)
    if (mapped_) munmap(const_cast<char*>(mapped_), size_);
#endif
    mapped_ = nullptr;
    size_ = 0;
    std::string().swap(owned_);
  }

 private:
  std::string owned_;
  const char* mapped_ = nullptr;
  std::size_t size_ = 0;
};

struct AtomLine {
  std::int64_t id;
  std::int64_t type;
  double diameter, density, x, y, z;
  std::int64_t ix, iy;
  long line;
};

class Reader {
 public:
  // Takes the file's text: it is freed, with its line index, once every
  // section is parsed and before the grains are made (the import's peak
  // on a large file: bench/README.md, session 15).
  Reader(const std::string& path, FileText text) : path_(path), text_(std::move(text)) {
    const std::string_view all = text_.view();
    lines_.reserve(static_cast<std::size_t>(std::count(all.begin(), all.end(), '\n')) + 1);
    std::size_t start = 0;
    while (start <= all.size()) {
      const auto end = all.find('\n', start);
      if (end == std::string::npos) {
        if (start < all.size()) lines_.push_back(all.substr(start));
        break;
      }
      lines_.push_back(all.substr(start, end - start));
      start = end + 1;
    }
  }

  LammpsData read(const std::vector<std::int32_t>& frozen_types, double overlap_tolerance);

 private:
  [[noreturn]] void fail_at(std::size_t k, const std::string& what) const {
    fail(path_, static_cast<long>(k) + 1, what);
  }
  void read_header();
  std::size_t read_atoms(std::size_t k);
  std::size_t read_velocities(std::size_t k);
  void make_grains(const std::vector<std::int32_t>& frozen_types, LammpsData& data);
  std::size_t skip_section(std::size_t k) const;
  std::string section_at(std::size_t k) const;
  void check_overlaps(const LammpsData& data, double overlap_tolerance) const;

  std::string path_;
  FileText text_;
  std::vector<std::string_view> lines_;  // into text_
  std::size_t cursor_ = 0;

  std::int64_t natoms_ = -1, ntypes_ = -1;
  long atoms_header_line_ = 0;
  bool have_x_ = false, have_y_ = false;
  long x_line_ = 0, y_line_ = 0;
  double xlo_ = 0, xhi_ = 0, ylo_ = 0, yhi_ = 0, zlo_ = -0.5, zhi_ = 0.5;

  bool have_atoms_ = false;
  long atoms_section_line_ = 0;
  std::vector<AtomLine> atoms_;
  std::vector<std::array<double, 6>> velocities_;  // per atom, if the file has a Velocities section
  std::size_t columns_ = 0;
  std::unordered_map<std::int64_t, std::size_t> index_of_id_;
};

void Reader::read_header() {
  if (lines_.empty()) fail(path_, 0, "empty file; expected a LAMMPS data file (title line, header, Atoms section)");
  std::size_t k = 1;  // line 1 is the title
  for (; k < lines_.size(); ++k) {
    const auto content = content_of(lines_[k]);
    if (content.empty()) continue;
    if (starts_with_letter(content)) break;  // first section
    const auto tokens = tokens_of(content);
    std::size_t nvalues = 0;
    while (nvalues < tokens.size() && looks_numeric(tokens[nvalues])) ++nvalues;
    const std::string keyword = join(tokens, nvalues);
    if (nvalues == 0 || keyword.empty())
      fail_at(k, "unrecognised header line '" + std::string(content) +
                     "'; expected values followed by a keyword such as 'atoms' or 'xlo xhi'");

    auto need_count = [&](const char* usage) {
      std::int64_t n = 0;
      if (nvalues != 1 || !parse_int(tokens[0], n) || n < 0)
        fail_at(k, std::string("expected '") + usage + "' with a non-negative integer N");
      return n;
    };
    auto need_bounds = [&](const char* usage, double& lo, double& hi) {
      if (nvalues != 2 || !parse_double(tokens[0], lo) || !parse_double(tokens[1], hi))
        fail_at(k, std::string("expected '") + usage + "' with two finite numbers");
      if (!(hi > lo)) fail_at(k, std::string("expected '") + usage + "' with hi > lo, got " + g17(lo) + " " + g17(hi));
    };

    if (keyword == "atoms") {
      natoms_ = need_count("N atoms");
      atoms_header_line_ = static_cast<long>(k) + 1;
    } else if (keyword == "atom types") {
      ntypes_ = need_count("N atom types");
    } else if (keyword == "xlo xhi") {
      need_bounds("XLO XHI xlo xhi", xlo_, xhi_);
      have_x_ = true;
      x_line_ = static_cast<long>(k) + 1;
    } else if (keyword == "ylo yhi") {
      need_bounds("YLO YHI ylo yhi", ylo_, yhi_);
      have_y_ = true;
      y_line_ = static_cast<long>(k) + 1;
    } else if (keyword == "zlo zhi") {
      need_bounds("ZLO ZHI zlo zhi", zlo_, zhi_);
    } else if (keyword == "xy xz yz") {
      double tilt[3];
      if (nvalues != 3 || !parse_double(tokens[0], tilt[0]) || !parse_double(tokens[1], tilt[1]) ||
          !parse_double(tokens[2], tilt[2]))
        fail_at(k, "expected 'XY XZ YZ xy xz yz' with three numbers");
      if (tilt[0] != 0.0 || tilt[1] != 0.0 || tilt[2] != 0.0)
        fail_at(k, "tilted (triclinic) box " + g17(tilt[0]) + " " + g17(tilt[1]) + " " + g17(tilt[2]) +
                       " is not supported; expected xy = xz = yz = 0 (orthogonal box, periodic in x and y)");
    }
    // Other header keywords (bonds, bond types, ellipsoids, extra ... per atom, ...) are not needed.
  }
  cursor_ = k;

  if (natoms_ < 0) fail(path_, 0, "header has no 'N atoms' line; expected e.g. '100 atoms' before the first section");
  if (!have_x_) fail(path_, 0, "header has no 'xlo xhi' line; expected 'XLO XHI xlo xhi' (periodic length in x)");
  if (!have_y_) fail(path_, 0, "header has no 'ylo yhi' line; expected 'YLO YHI ylo yhi' (periodic length in y)");
  const double lx = xhi_ - xlo_, ly = yhi_ - ylo_;
  if (lx < kMinBoxLength || ly < kMinBoxLength)
    fail(path_, lx < kMinBoxLength ? x_line_ : y_line_, "box " + g17(lx) + " x " + g17(ly) + " too small for the minimum image convention; expected xhi - xlo and yhi - ylo >= " +
                       g17(kMinBoxLength) + " d");
}

std::string Reader::section_at(std::size_t k) const {
  return join(tokens_of(content_of(lines_[k])), 0);
}

std::size_t Reader::skip_section(std::size_t k) const {
  for (++k; k < lines_.size(); ++k)
    if (starts_with_letter(content_of(lines_[k]))) break;
  return k;
}

std::size_t Reader::read_atoms(std::size_t k) {
  if (have_atoms_) fail_at(k, "second Atoms section; expected one (the first is at line " + std::to_string(atoms_section_line_) + ")");
  const std::string hint = style_hint(lines_[k]);
  if (is_other_atom_style(hint))
    fail_at(k, "Atoms section is for atom_style '" + hint + "'; expected atom_style sphere (id type diameter density x y z [ix iy iz])");
  have_atoms_ = true;
  atoms_section_line_ = static_cast<long>(k) + 1;
  atoms_.reserve(static_cast<std::size_t>(std::min<std::int64_t>(natoms_, 1 << 24)));
  index_of_id_.reserve(atoms_.capacity());

  static const char* const names[] = {"id", "type", "diameter", "density", "x", "y", "z", "ix", "iy", "iz"};
  std::vector<std::string_view> tokens;
  for (++k; k < lines_.size(); ++k) {
    const auto content = content_of(lines_[k]);
    if (content.empty()) continue;
    // Once every atom is read any word ends the section (a section we do not know).
    if (starts_with_letter(content) &&
        (is_section_keyword(section_at(k)) || static_cast<std::int64_t>(atoms_.size()) == natoms_))
      break;
    tokens_into(content, tokens);
    if (static_cast<std::int64_t>(atoms_.size()) == natoms_)
      fail_at(k, "more Atoms lines than the " + std::to_string(natoms_) + " atoms declared at line " +
                     std::to_string(atoms_header_line_));
    if (tokens.size() != 7 && tokens.size() != 10)
      fail_at(k, "Atoms line has " + std::to_string(tokens.size()) +
                     " columns; expected 7 (id type diameter density x y z) or 10 (... ix iy iz)");
    // LAMMPS decides from the first line whether image flags are present: it
    // rejects a shorter line later and silently ignores the flags of longer ones.
    if (!atoms_.empty() && tokens.size() != columns_)
      fail_at(k, "Atoms line has " + std::to_string(tokens.size()) + " columns but the first one (line " +
                     std::to_string(atoms_.front().line) + ") has " + std::to_string(columns_) +
                     "; expected the same on every line, with or without ix iy iz");
    columns_ = tokens.size();
    AtomLine a{};
    a.line = static_cast<long>(k) + 1;
    std::int64_t* ints[] = {&a.id, &a.type, nullptr, nullptr, nullptr, nullptr, nullptr, &a.ix, &a.iy, nullptr};
    double* reals[] = {nullptr, nullptr, &a.diameter, &a.density, &a.x, &a.y, &a.z, nullptr, nullptr, nullptr};
    for (std::size_t c = 0; c < tokens.size(); ++c) {
      std::int64_t iz = 0;
      std::int64_t* as_int = c == 9 ? &iz : ints[c];
      const bool ok = as_int ? parse_int(tokens[c], *as_int) : parse_double(tokens[c], *reals[c]);
      if (!ok)
        fail_at(k, std::string("Atoms column ") + std::to_string(c + 1) + " (" + names[c] + ") is '" +
                       std::string(tokens[c]) + "'; expected " + (as_int ? "an integer" : "a finite number"));
    }
    if (a.id <= 0) fail_at(k, "atom id " + std::to_string(a.id) + "; expected a positive integer");
    if (a.type <= 0 || a.type > std::numeric_limits<std::int32_t>::max() || (ntypes_ >= 0 && a.type > ntypes_))
      fail_at(k, "atom " + std::to_string(a.id) + " has type " + std::to_string(a.type) + "; expected 1.." +
                     (ntypes_ >= 0 ? std::to_string(ntypes_) + " (N atom types)" : std::string("2147483647")));
    if (!(a.diameter > 0.0))
      fail_at(k, "atom " + std::to_string(a.id) + " has diameter " + g17(a.diameter) + "; expected > 0");
    if (!(a.density > 0.0))
      fail_at(k, "atom " + std::to_string(a.id) + " has density " + g17(a.density) + "; expected > 0");
    const auto [it, inserted] = index_of_id_.emplace(a.id, atoms_.size());
    if (!inserted)
      fail_at(k, "duplicate atom id " + std::to_string(a.id) + " (first at line " +
                     std::to_string(atoms_[it->second].line) + "); expected unique ids");
    atoms_.push_back(a);
  }
  if (static_cast<std::int64_t>(atoms_.size()) != natoms_)
    fail(path_, atoms_section_line_,
         "Atoms section has " + std::to_string(atoms_.size()) + " lines; expected " + std::to_string(natoms_) +
             " as declared by 'atoms' at line " + std::to_string(atoms_header_line_));
  return k;
}

std::size_t Reader::read_velocities(std::size_t k) {
  if (!have_atoms_) fail_at(k, "Velocities section before the Atoms section; expected Atoms first");
  const long section_line = static_cast<long>(k) + 1;
  std::vector<long> line_of(atoms_.size(), 0);
  std::size_t count = 0;
  velocities_.assign(atoms_.size(), {});
  std::vector<std::string_view> tokens;
  for (++k; k < lines_.size(); ++k) {
    const auto content = content_of(lines_[k]);
    if (content.empty()) continue;
    if (starts_with_letter(content) && (is_section_keyword(section_at(k)) || count == atoms_.size())) break;
    tokens_into(content, tokens);
    if (tokens.size() != 7)
      fail_at(k, "Velocities line has " + std::to_string(tokens.size()) +
                     " columns; expected 7 (id vx vy vz wx wy wz, atom_style sphere)");
    std::int64_t id = 0;
    if (!parse_int(tokens[0], id))
      fail_at(k, "Velocities column 1 (id) is '" + std::string(tokens[0]) + "'; expected an integer");
    double v[6];
    static const char* const names[] = {"vx", "vy", "vz", "wx", "wy", "wz"};
    for (int c = 0; c < 6; ++c)
      if (!parse_double(tokens[c + 1], v[c]))
        fail_at(k, "Velocities column " + std::to_string(c + 2) + " (" + names[c] + ") is '" +
                       std::string(tokens[c + 1]) + "'; expected a finite number");
    const auto it = index_of_id_.find(id);
    if (it == index_of_id_.end())
      fail_at(k, "Velocities line for atom id " + std::to_string(id) + ", which is not in the Atoms section");
    const std::size_t i = it->second;
    if (line_of[i] != 0)
      fail_at(k, "second Velocities line for atom id " + std::to_string(id) + " (first at line " +
                     std::to_string(line_of[i]) + ")");
    line_of[i] = static_cast<long>(k) + 1;
    ++count;
    std::copy(v, v + 6, velocities_[i].begin());
  }
  if (count != atoms_.size()) {
    const auto missing = std::find(line_of.begin(), line_of.end(), 0L) - line_of.begin();
    fail(path_, section_line,
         "Velocities section has " + std::to_string(count) + " lines; expected one per atom (" +
             std::to_string(atoms_.size()) + "), none for atom id " + std::to_string(atoms_[missing].id));
  }
  return k;
}

void Reader::check_overlaps(const LammpsData& data, double overlap_tolerance) const {
  const GrainStore& g = data.grains;
  const std::size_t n = g.size();
  if (n < 2) return;
  const double max_diameter = 2.0 * *std::max_element(g.radius.begin(), g.radius.end());
  CellGrid grid;
  grid.build(g, data.box, max_diameter);  // overlapping pairs lie in adjacent cells
  std::vector<std::size_t> cell_of_grain(n);
  for (std::size_t i = 0; i < n; ++i) cell_of_grain[i] = static_cast<std::size_t>(grid.cell_of(g.x[i], g.y[i], g.z[i]));

  // In file order: report the first line that overlaps an earlier one.
  for (std::size_t i = 1; i < n; ++i) {
    const int c = static_cast<int>(cell_of_grain[i]);
    int cells[27];
    const int ncells = grid.neighbour_cells(c % grid.nx, (c / grid.nx) % grid.ny, c / (grid.nx * grid.ny), cells);
    std::size_t worst = n;
    double worst_overlap = 0.0;
    for (int q = 0; q < ncells; ++q) {
      for (std::uint32_t s = grid.cell_start[cells[q]]; s < grid.cell_start[cells[q] + 1]; ++s) {
        const std::size_t j = grid.grain_of_slot[s];
        if (j >= i) continue;
        const double dx = data.box.image_x(g.x[i] - g.x[j]);
        const double dy = data.box.image_y(g.y[i] - g.y[j]);
        const double dz = g.z[i] - g.z[j];
        const double overlap = g.radius[i] + g.radius[j] - std::sqrt(dx * dx + dy * dy + dz * dz);
        const double allowed = overlap_tolerance * 2.0 * std::min(g.radius[i], g.radius[j]);
        if (overlap > allowed && j < worst) {
          worst = j;
          worst_overlap = overlap;
        }
      }
    }
    if (worst < n)
      fail(path_, atoms_[i].line,
           "atoms " + std::to_string(g.id[worst]) + " (line " + std::to_string(atoms_[worst].line) + ") and " +
               std::to_string(g.id[i]) + " overlap by " + g17(worst_overlap) + " d; expected at most " +
               g17(overlap_tolerance) + " x the smaller diameter (periodic in x and y)");
  }
}

void Reader::make_grains(const std::vector<std::int32_t>& frozen_types, LammpsData& data) {
  if (atoms_.empty()) return;
  GrainStore& g = data.grains;
  double max_diameter = 0.0;
  for (const AtomLine& a : atoms_) max_diameter = std::max(max_diameter, a.diameter);
  const double min_length = kMinBoxLength * std::max(1.0, max_diameter);
  if (data.box.lx < min_length || data.box.ly < min_length)
    fail(path_, data.box.lx < min_length ? x_line_ : y_line_, "box " + g17(data.box.lx) + " x " + g17(data.box.ly) +
                       " too small for the minimum image convention with grains of diameter " + g17(max_diameter) +
                       "; expected xhi - xlo and yhi - ylo >= " + g17(min_length));
  g.reserve(g.size() + atoms_.size());
  for (std::size_t k = 0; k < atoms_.size(); ++k) {
    const AtomLine& a = atoms_[k];
    const double r = a.diameter / 2.0;
    const double mass = sphere_volume(r) * a.density;
    const bool frozen = std::find(frozen_types.begin(), frozen_types.end(), a.type) != frozen_types.end();
    std::int64_t ix = a.ix, iy = a.iy;
    double px = 0.0, py = 0.0;
    if (!remap(a.x, xlo_, xhi_, ix, px) || !remap(a.y, ylo_, yhi_, iy, py))
      fail(path_, a.line, "atom " + std::to_string(a.id) + " at x = " + g17(a.x) + ", y = " + g17(a.y) +
                              " with image flags " + std::to_string(a.ix) + " " + std::to_string(a.iy) +
                              "; expected image flags within +-2^31 once wrapped into the box");
    const std::size_t i = g.add(a.id, px, py, a.z, r, mass, frozen, static_cast<std::int32_t>(a.type));
    g.image_x[i] = static_cast<std::int32_t>(ix);
    g.image_y[i] = static_cast<std::int32_t>(iy);
    if (!velocities_.empty()) {
      const std::array<double, 6>& v = velocities_[k];
      g.vx[i] = v[0]; g.vy[i] = v[1]; g.vz[i] = v[2];
      g.wx[i] = v[3]; g.wy[i] = v[4]; g.wz[i] = v[5];
    }
  }
  std::vector<std::array<double, 6>>().swap(velocities_);
}

LammpsData Reader::read(const std::vector<std::int32_t>& frozen_types, double overlap_tolerance) {
  for (const std::int32_t t : frozen_types)
    if (t <= 0) fail(path_, 0, "frozen_types entry " + std::to_string(t) + "; expected positive atom types");
  if (!(overlap_tolerance >= 0.0)) fail(path_, 0, "overlap tolerance " + g17(overlap_tolerance) + "; expected >= 0");

  read_header();
  LammpsData data;
  data.xlo = xlo_;
  data.ylo = ylo_;
  data.zlo = zlo_;
  data.zhi = zhi_;
  data.box.lx = xhi_ - xlo_;
  data.box.ly = yhi_ - ylo_;

  bool have_velocities = false;
  std::size_t k = cursor_;
  while (k < lines_.size()) {
    const auto content = content_of(lines_[k]);
    if (content.empty()) {
      ++k;
      continue;
    }
    const std::string keyword = section_at(k);
    if (keyword == "Atoms") {
      k = read_atoms(k);
    } else if (keyword == "Velocities") {
      if (have_velocities) fail_at(k, "second Velocities section; expected at most one");
      have_velocities = true;
      k = read_velocities(k);
    } else {
      k = skip_section(k);
    }
  }
  std::vector<std::string_view>().swap(lines_);  // every section is parsed: the text goes before the grains come
  text_.release();
  std::unordered_map<std::int64_t, std::size_t>().swap(index_of_id_);
  make_grains(frozen_types, data);
  if (!have_atoms_ && natoms_ > 0)
    fail(path_, atoms_header_line_, "header declares " + std::to_string(natoms_) + " atoms but the file has no Atoms section");
  check_overlaps(data, overlap_tolerance);
  return data;
}

// Density whose LAMMPS mass, volume * density, is the stored mass bitwise if
// any double does that; otherwise the closest found.
double density_for(double mass, double r) {
  const double volume = sphere_volume(r);
  const double guess = mass / volume;
  double best = guess, best_error = std::abs(volume * guess - mass);
  double down = guess, up = guess;
  for (int step = 0; step < 8 && best_error != 0.0; ++step) {
    for (const double candidate : {down, up}) {
      const double error = std::abs(volume * candidate - mass);
      if (error < best_error) {
        best = candidate;
        best_error = error;
      }
    }
    down = std::nextafter(down, 0.0);
    up = std::nextafter(up, std::numeric_limits<double>::infinity());
  }
  return best;
}

}  // namespace

LammpsData read_lammps_data(const std::string& path, const std::vector<std::int32_t>& frozen_types,
                            double overlap_tolerance) {
#if defined(__unix__)
  // (stat first: opening a pipe would wait for its writer, and closing it
  // again would lose what it sent.)
  struct stat named {};
  if (stat(path.c_str(), &named) == 0 && S_ISREG(named.st_mode)) {
    const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
    struct stat st {};
    if (fd >= 0 && fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) {
      const auto size = static_cast<std::size_t>(st.st_size);
      void* p = mmap(nullptr, size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
      close(fd);
      if (p != MAP_FAILED) {
        Reader reader(path, FileText(static_cast<const char*>(p), size));
        return reader.read(frozen_types, overlap_tolerance);
      }
    } else if (fd >= 0) {
      close(fd);
    }
  }
#endif
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, 0, "cannot open file; expected a readable LAMMPS data file");
  // The file read once into a string of its size (a stream buffer and its
  // copy would hold it twice: 2 x 220 B per grain at the peak).
  std::string text;
  std::error_code size_error;
  const auto size = std::filesystem::file_size(path, size_error);
  if (!size_error) {
    text.resize(static_cast<std::size_t>(size));
    in.read(text.data(), static_cast<std::streamsize>(size));
    text.resize(static_cast<std::size_t>(in.gcount()));
  }
  if (size_error || in.bad()) {  // not a regular file (a pipe, say): read it as a stream
    in.clear();
    in.seekg(0);
    std::ostringstream buffer;
    buffer << in.rdbuf();
    text = buffer.str();
  }
  if (in.bad()) fail(path, 0, "read error; expected a readable LAMMPS data file");
  Reader reader(path, FileText(std::move(text)));
  return reader.read(frozen_types, overlap_tolerance);
}

void write_lammps_data(const std::string& path, const GrainStore& grains, const Box& box, double zlo,
                       double zhi, double xlo, double ylo) {
  const std::size_t n = grains.size();
  std::int32_t max_type = 1;
  for (std::size_t i = 0; i < n; ++i) {
    if (grains.type[i] <= 0 || !(grains.radius[i] > 0.0) || !(grains.mass[i] > 0.0))
      fail(path, 0, "cannot write grain id " + std::to_string(grains.id[i]) +
                        "; expected type >= 1, radius > 0 and mass > 0 (LAMMPS rejects others)");
    max_type = std::max(max_type, grains.type[i]);
  }
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) fail(path, 0, "cannot open for writing");

  std::string out;
  out.reserve(256 + n * 260);
  out += "LAMMPS data file written by plugflow (atom_style sphere)\n\n";
  out += std::to_string(n) + " atoms\n" + std::to_string(max_type) + " atom types\n\n";
  out += g17(xlo) + " " + g17(xlo + box.lx) + " xlo xhi\n";
  out += g17(ylo) + " " + g17(ylo + box.ly) + " ylo yhi\n";
  out += g17(zlo) + " " + g17(zhi) + " zlo zhi\n";
  if (n > 0) {
    out += "\nAtoms # sphere\n\n";
    for (std::size_t i = 0; i < n; ++i) {
      const double r = grains.radius[i];
      out += std::to_string(grains.id[i]) + " " + std::to_string(grains.type[i]) + " " + g17(2.0 * r) + " " +
             g17(density_for(grains.mass[i], r)) + " " + g17(grains.x[i] + xlo) + " " + g17(grains.y[i] + ylo) +
             " " + g17(grains.z[i]) + " " + std::to_string(grains.image_x[i]) + " " +
             std::to_string(grains.image_y[i]) + " 0\n";
    }
    out += "\nVelocities\n\n";
    for (std::size_t i = 0; i < n; ++i) {
      out += std::to_string(grains.id[i]) + " " + g17(grains.vx[i]) + " " + g17(grains.vy[i]) + " " +
             g17(grains.vz[i]) + " " + g17(grains.wx[i]) + " " + g17(grains.wy[i]) + " " + g17(grains.wz[i]) +
             "\n";
    }
  }
  const bool written = std::fwrite(out.data(), 1, out.size(), f) == out.size();
  if (std::fclose(f) != 0 || !written) fail(path, 0, "write error (disk full?)");
}

}  // namespace plugflow

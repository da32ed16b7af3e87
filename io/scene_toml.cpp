// Scene files: TOML -> Scene (with defaults and validation) and back.
#include "io/scene_toml.hpp"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <variant>

#include <toml++/toml.h>

#include "io/input_error.hpp"

namespace plugflow {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- key list

using Ref = std::variant<double*, std::int64_t*, std::uint64_t*, int*, bool*, std::string*,
                         std::vector<std::int32_t>*>;

struct KeyDef {
  std::string_view table;
  std::string_view key;
  Ref (*ref)(Scene&);
};

// The one list of keys: reading, unknown-key detection, "defaulted" and
// writing all walk it, in this order.
const std::vector<KeyDef>& key_defs() {
  static const std::vector<KeyDef> defs = {
      {"box", "lx", [](Scene& s) -> Ref { return &s.lx; }},
      {"box", "ly", [](Scene& s) -> Ref { return &s.ly; }},
      {"base", "thickness", [](Scene& s) -> Ref { return &s.base_thickness; }},
      {"base", "seed", [](Scene& s) -> Ref { return &s.base_seed; }},
      {"pile", "count", [](Scene& s) -> Ref { return &s.pile_count; }},
      {"pile", "seed", [](Scene& s) -> Ref { return &s.pile_seed; }},
      {"pile", "settle_time", [](Scene& s) -> Ref { return &s.pile_settle_time; }},
      {"pile", "settle_energy", [](Scene& s) -> Ref { return &s.pile_settle_energy; }},
      {"initial", "lammps_data", [](Scene& s) -> Ref { return &s.lammps_data; }},
      {"initial", "frozen_types", [](Scene& s) -> Ref { return &s.frozen_types; }},
      {"gravity", "angle_deg", [](Scene& s) -> Ref { return &s.angle_deg; }},
      {"gravity", "g", [](Scene& s) -> Ref { return &s.g; }},
      {"contact", "kn", [](Scene& s) -> Ref { return &s.contact.kn; }},
      {"contact", "kt", [](Scene& s) -> Ref { return &s.contact.kt; }},
      {"contact", "gamma_n", [](Scene& s) -> Ref { return &s.contact.gamma_n; }},
      {"contact", "gamma_t", [](Scene& s) -> Ref { return &s.contact.gamma_t; }},
      {"contact", "mu", [](Scene& s) -> Ref { return &s.contact.mu; }},
      {"cohesion", "A", [](Scene& s) -> Ref { return &s.contact.cohesion_A; }},
      {"cohesion", "ell", [](Scene& s) -> Ref { return &s.contact.cohesion_ell; }},
      {"cohesion", "cutoff", [](Scene& s) -> Ref { return &s.contact.cohesion_cutoff; }},
      {"neighbour", "skin", [](Scene& s) -> Ref { return &s.skin; }},
      {"neighbour", "sort_every", [](Scene& s) -> Ref { return &s.sort_every; }},
      {"neighbour", "follow_flow", [](Scene& s) -> Ref { return &s.follow_flow; }},
      {"neighbour", "skin_auto", [](Scene& s) -> Ref { return &s.skin_auto; }},
      {"run", "dt", [](Scene& s) -> Ref { return &s.dt; }},
      {"run", "steps", [](Scene& s) -> Ref { return &s.steps; }},
      {"run", "threads", [](Scene& s) -> Ref { return &s.threads; }},
      {"run", "until_steady", [](Scene& s) -> Ref { return &s.until_steady; }},
      {"run", "sample_time", [](Scene& s) -> Ref { return &s.sample_time; }},
      {"steady", "window", [](Scene& s) -> Ref { return &s.steady_window; }},
      {"steady", "sigmas", [](Scene& s) -> Ref { return &s.steady_sigmas; }},
      {"steady", "tolerance", [](Scene& s) -> Ref { return &s.steady_tolerance; }},
      {"steady", "rest_energy", [](Scene& s) -> Ref { return &s.steady_rest_energy; }},
      {"steady", "blocks", [](Scene& s) -> Ref { return &s.steady_blocks; }},
      {"steady", "min_windows", [](Scene& s) -> Ref { return &s.steady_min_windows; }},
      {"steady", "accel_ratio", [](Scene& s) -> Ref { return &s.steady_accel_ratio; }},
      {"output", "dump_every", [](Scene& s) -> Ref { return &s.dump_every; }},
      {"output", "thermo_every", [](Scene& s) -> Ref { return &s.thermo_every; }},
      {"output", "checkpoint_every", [](Scene& s) -> Ref { return &s.checkpoint_every; }},
      {"output", "checkpoint_minutes", [](Scene& s) -> Ref { return &s.checkpoint_minutes; }},
      {"output", "keep_checkpoints", [](Scene& s) -> Ref { return &s.keep_checkpoints; }},
      {"contacts", "log", [](Scene& s) -> Ref { return &s.contacts_log; }},
      {"contacts", "definition", [](Scene& s) -> Ref { return &s.contacts_definition; }},
      {"contacts", "zmin", [](Scene& s) -> Ref { return &s.contacts_zmin; }},
      {"contacts", "zmax", [](Scene& s) -> Ref { return &s.contacts_zmax; }},
  };
  return defs;
}

std::vector<std::string_view> table_names() {
  std::vector<std::string_view> out;
  for (const auto& d : key_defs())
    if (std::find(out.begin(), out.end(), d.table) == out.end()) out.push_back(d.table);
  return out;
}

std::string full_name(std::string_view table, std::string_view key) {
  std::string s(table);
  if (!s.empty()) s += '.';
  s += key;
  return s;
}

// ---------------------------------------------------------------- formatting

std::string format_double(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  // Shortest digits that round-trip; plain notation for ordinary magnitudes
  // (0.0001, 200000.0), exponent notation outside them (1e-300, 1e+300).
  char buf[512];
  const double a = std::fabs(v);
  const bool plain = a == 0.0 || (a >= 1e-5 && a < 1e16);
  auto res = std::to_chars(buf, buf + sizeof buf, v,
                           plain ? std::chars_format::fixed : std::chars_format::scientific);
  std::string s(buf, res.ptr);
  const auto e = s.find('e');
  if (e == std::string::npos) {
    if (s.find('.') == std::string::npos) s += ".0";  // keep it a TOML float
  } else {
    // "1e-05" -> "1e-5"
    std::size_t d = e + 1;
    if (d < s.size() && (s[d] == '+' || s[d] == '-')) ++d;
    while (d + 1 < s.size() && s[d] == '0') s.erase(d, 1);
  }
  return s;
}

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      case '\r': out += "\\r"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (c < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(c));
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  out += '"';
  return out;
}

std::string format_ref(const Ref& r) {
  return std::visit(
      [](auto* p) -> std::string {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, double>) {
          return format_double(*p);
        } else if constexpr (std::is_same_v<T, std::uint64_t>) {
          if (*p > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
            throw std::out_of_range("scene_to_toml: seed " + std::to_string(*p) +
                                    " does not fit a TOML integer (at most 2^63 - 1)");
          return std::to_string(*p);
        } else if constexpr (std::is_same_v<T, bool>) {
          return *p ? "true" : "false";
        } else if constexpr (std::is_same_v<T, std::string>) {
          return quote(*p);
        } else if constexpr (std::is_same_v<T, std::vector<std::int32_t>>) {
          std::string s = "[";
          for (std::size_t i = 0; i < p->size(); ++i) {
            if (i) s += ", ";
            s += std::to_string((*p)[i]);
          }
          return s + "]";
        } else {
          return std::to_string(*p);
        }
      },
      r);
}

std::string type_name(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "an array";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    default: return "nothing";
  }
}

// "a string (\"abc\")" etc., for "got ..." in messages.
std::string describe(const toml::node& n) {
  std::string t = type_name(n);
  if (auto s = n.as_string()) return t + " (" + quote(s->get()) + ")";
  if (auto i = n.as_integer()) return t + " (" + std::to_string(i->get()) + ")";
  if (auto f = n.as_floating_point()) return t + " (" + format_double(f->get()) + ")";
  if (auto b = n.as_boolean()) return t + " (" + (b->get() ? "true" : "false") + ")";
  return t;
}

std::string line_suffix(const toml::source_region& src) {
  if (src.begin.line == 0) return "";
  return " (line " + std::to_string(src.begin.line) + ")";
}

// ---------------------------------------------------------------- suggestions

std::string suggest_key(std::string_view table, std::string_view key) {
  const auto& defs = key_defs();
  // The same key name in another table (e.g. `contact.A` -> `cohesion.A`).
  for (const auto& d : defs)
    if (d.key == key && d.table != table) return full_name(d.table, d.key);
  const bool top_level = table.empty();
  const std::string want = full_name(table, key);
  std::size_t best = std::numeric_limits<std::size_t>::max();
  std::string best_name;
  for (const auto& d : defs) {
    std::size_t dist = top_level ? edit_distance(std::string(key), std::string(d.key))
                                 : edit_distance(want, full_name(d.table, d.key));
    if (dist < best) {
      best = dist;
      best_name = full_name(d.table, d.key);
    }
  }
  return best_name;
}

std::string suggest_table(std::string_view table) {
  std::size_t best = std::numeric_limits<std::size_t>::max();
  std::string best_name;
  for (auto t : table_names()) {
    std::size_t dist = edit_distance(std::string(table), std::string(t));
    if (dist < best) {
      best = dist;
      best_name = std::string(t);
    }
  }
  return best_name;
}

// ---------------------------------------------------------------- reader

class Reader {
 public:
  Reader(const std::string& source_name, const std::string& base_dir)
      : file_(source_name), base_dir_(base_dir) {}

  SceneReadResult run(const std::string& text) {
    toml::table root;
    try {
      root = toml::parse(text, file_);
    } catch (const toml::parse_error& e) {
      const auto& b = e.source().begin;
      throw InputError(file_ + ":" + std::to_string(b.line) + ":" + std::to_string(b.column) +
                       ": TOML syntax error: " + std::string(e.description()));
    }
    check_unknown(root);

    SceneReadResult result;
    Scene& s = result.scene;
    s.source = file_;
    std::vector<bool> given(key_defs().size(), false);
    for (std::size_t i = 0; i < key_defs().size(); ++i) {
      const KeyDef& d = key_defs()[i];
      const toml::node* n = find(root, d.table, d.key);
      if (!n) continue;
      given[i] = true;
      regions_[full_name(d.table, d.key)] = n->source();
      read_value(full_name(d.table, d.key), *n, d.ref(s));
    }
    // Special default: kt follows the kn actually given.
    if (!is_given(given, "contact", "kt")) s.contact.kt = s.contact.kn * 2.0 / 7.0;

    resolve_paths(s);
    validate(s);

    for (std::size_t i = 0; i < key_defs().size(); ++i) {
      if (given[i]) continue;
      const KeyDef& d = key_defs()[i];
      result.defaulted.push_back(full_name(d.table, d.key) + " = " + format_ref(d.ref(s)));
    }
    return result;
  }

 private:
  std::string file_;
  std::string base_dir_;
  std::map<std::string, toml::source_region> regions_;

  static bool is_given(const std::vector<bool>& given, std::string_view t, std::string_view k) {
    for (std::size_t i = 0; i < key_defs().size(); ++i)
      if (key_defs()[i].table == t && key_defs()[i].key == k) return given[i];
    return false;
  }

  static const toml::node* find(const toml::table& root, std::string_view table,
                                std::string_view key) {
    const toml::table* t = root[table].as_table();
    if (!t) return nullptr;
    return t->get(key);
  }

  std::string where(const std::string& key) const {
    auto it = regions_.find(key);
    return it == regions_.end() ? std::string() : line_suffix(it->second);
  }

  [[noreturn]] void fail_key(const std::string& key, const std::string& what) const {
    throw InputError(file_ + ": key `" + key + "`: " + what + where(key));
  }

  // Unknown tables and keys, all reported at once (in file order).
  void check_unknown(const toml::table& root) const {
    std::vector<std::pair<std::uint32_t, std::string>> errors;
    const auto tables = table_names();
    for (auto&& [k, v] : root) {
      const std::string name(k.str());
      const auto line = k.source().begin.line;
      const bool known_table = std::find(tables.begin(), tables.end(), name) != tables.end();
      if (known_table) {
        if (!v.is_table()) {
          errors.emplace_back(line, file_ + ": `" + name + "` must be a table ([" + name +
                                        "]), got " + describe(v) + line_suffix(k.source()));
          continue;
        }
        for (auto&& [k2, v2] : *v.as_table()) {
          const std::string key(k2.str());
          bool known = false;
          for (const auto& d : key_defs())
            if (d.table == name && d.key == key) known = true;
          if (!known)
            errors.emplace_back(k2.source().begin.line,
                                file_ + ": unknown key `" + name + "." + key + "`; did you mean `" +
                                    suggest_key(name, key) + "`?" + line_suffix(k2.source()));
        }
      } else if (v.is_table() || v.is_array_of_tables()) {
        errors.emplace_back(line, file_ + ": unknown table `[" + name + "]`; did you mean `[" +
                                      suggest_table(name) + "]`?" + line_suffix(k.source()));
      } else {
        errors.emplace_back(line, file_ + ": unknown key `" + name + "`; did you mean `" +
                                      suggest_key("", name) + "`?" + line_suffix(k.source()));
      }
    }
    if (errors.empty()) return;
    std::stable_sort(errors.begin(), errors.end(),
                     [](const auto& a, const auto& b) { return a.first < b.first; });
    std::string msg;
    for (const auto& e : errors) {
      if (!msg.empty()) msg += '\n';
      msg += e.second;
    }
    throw InputError(msg);
  }

  double get_double(const std::string& key, const toml::node& n) const {
    double v;
    if (auto f = n.as_floating_point())
      v = f->get();
    else if (auto i = n.as_integer())
      v = static_cast<double>(i->get());
    else
      fail_key(key, "expected a number, got " + describe(n));
    if (!std::isfinite(v)) fail_key(key, "expected a finite number, got " + format_double(v));
    return v;
  }

  // An integer in [lo, hi]; a float is accepted when it has no fractional part.
  std::int64_t get_int(const std::string& key, const toml::node& n, std::int64_t lo,
                       std::int64_t hi) const {
    std::int64_t v;
    if (auto i = n.as_integer()) {
      v = i->get();
    } else if (auto f = n.as_floating_point()) {
      const double x = f->get();
      // 2^63 is exactly representable; anything at or beyond it does not fit.
      if (!std::isfinite(x) || x != std::floor(x) || x >= 9223372036854775808.0 ||
          x < -9223372036854775808.0)
        fail_key(key, "expected an integer, got " + describe(n));
      v = static_cast<std::int64_t>(x);
    } else {
      fail_key(key, "expected an integer, got " + describe(n));
    }
    if (v < lo || v > hi)
      fail_key(key, "expected an integer between " + std::to_string(lo) + " and " +
                        std::to_string(hi) + ", got " + std::to_string(v));
    return v;
  }

  void read_value(const std::string& key, const toml::node& n, Ref ref) const {
    constexpr auto i64max = std::numeric_limits<std::int64_t>::max();
    constexpr auto i64min = std::numeric_limits<std::int64_t>::min();
    std::visit(
        [&](auto* p) {
          using T = std::remove_pointer_t<decltype(p)>;
          if constexpr (std::is_same_v<T, double>) {
            *p = get_double(key, n);
          } else if constexpr (std::is_same_v<T, std::int64_t>) {
            *p = get_int(key, n, i64min, i64max);
          } else if constexpr (std::is_same_v<T, std::uint64_t>) {
            *p = static_cast<std::uint64_t>(get_int(key, n, 0, i64max));
          } else if constexpr (std::is_same_v<T, int>) {
            *p = static_cast<int>(get_int(key, n, std::numeric_limits<int>::min(),
                                          std::numeric_limits<int>::max()));
          } else if constexpr (std::is_same_v<T, bool>) {
            auto b = n.as_boolean();
            if (!b) fail_key(key, "expected true or false, got " + describe(n));
            *p = b->get();
          } else if constexpr (std::is_same_v<T, std::string>) {
            auto s = n.as_string();
            if (!s) fail_key(key, "expected a string, got " + describe(n));
            *p = s->get();
          } else {  // std::vector<std::int32_t>
            auto a = n.as_array();
            if (!a) fail_key(key, "expected an array of integers, got " + describe(n));
            p->clear();
            for (std::size_t i = 0; i < a->size(); ++i) {
              const toml::node& e = *a->get(i);
              if (!e.is_integer())
                fail_key(key, "expected an array of integers, but element " +
                                  std::to_string(i + 1) + " is " + describe(e));
              const std::int64_t v = e.as_integer()->get();
              if (v < 1 || v > std::numeric_limits<std::int32_t>::max())
                fail_key(key, "expected LAMMPS atom types (integers >= 1), but element " +
                                  std::to_string(i + 1) + " is " + std::to_string(v));
              p->push_back(static_cast<std::int32_t>(v));
            }
          }
        },
        ref);
  }

  void resolve_paths(Scene& s) const {
    if (s.lammps_data.empty()) return;
    fs::path p(s.lammps_data);
    if (p.is_relative()) {
      fs::path base = base_dir_.empty() ? fs::current_path() : fs::path(base_dir_);
      p = base / p;
    }
    std::error_code ec;
    fs::path abs = fs::absolute(p, ec);
    if (ec) abs = p;
    abs = abs.lexically_normal();
    s.lammps_data = abs.string();
  }

  // ---- validation

  void require(bool ok, const std::string& key, const std::string& expected, double got) const {
    if (!ok) fail_key(key, "expected " + expected + ", got " + format_double(got));
  }
  void require(bool ok, const std::string& key, const std::string& expected,
               std::int64_t got) const {
    if (!ok) fail_key(key, "expected " + expected + ", got " + std::to_string(got));
  }
  void positive(const std::string& key, double v) const { require(v > 0, key, "a number > 0", v); }
  void nonneg(const std::string& key, double v) const { require(v >= 0, key, "a number >= 0", v); }

  void validate(const Scene& s) const {
    // Finite numbers are enforced on reading; defaults are finite.
    positive("box.lx", s.lx);
    positive("box.ly", s.ly);
    positive("base.thickness", s.base_thickness);
    require(s.pile_count >= 0 && s.pile_count <= 1000000000, "pile.count",
            "an integer between 0 and 1000000000", s.pile_count);
    nonneg("pile.settle_time", s.pile_settle_time);
    nonneg("pile.settle_energy", s.pile_settle_energy);
    require(s.angle_deg >= 0 && s.angle_deg < 90, "gravity.angle_deg",
            "an angle in degrees in [0, 90)", s.angle_deg);
    nonneg("gravity.g", s.g);
    positive("contact.kn", s.contact.kn);
    positive("contact.kt", s.contact.kt);
    nonneg("contact.gamma_n", s.contact.gamma_n);
    nonneg("contact.gamma_t", s.contact.gamma_t);
    nonneg("contact.mu", s.contact.mu);
    nonneg("cohesion.A", s.contact.cohesion_A);
    if (s.contact.cohesion_A > 0)
      require(s.contact.cohesion_ell > 0, "cohesion.ell", "a number > 0 (cohesion.A > 0)",
              s.contact.cohesion_ell);
    else
      nonneg("cohesion.ell", s.contact.cohesion_ell);
    positive("cohesion.cutoff", s.contact.cohesion_cutoff);
    positive("neighbour.skin", s.skin);
    require(s.sort_every >= 0, "neighbour.sort_every", "an integer >= 0 (0 = never)",
            std::int64_t{s.sort_every});
    positive("run.dt", s.dt);
    require(s.steps >= 0, "run.steps", "an integer >= 0", s.steps);
    require(s.threads >= 0, "run.threads", "an integer >= 0 (0 = OpenMP's default)",
            std::int64_t{s.threads});
    positive("run.sample_time", s.sample_time);
    positive("steady.window", s.steady_window);
    positive("steady.sigmas", s.steady_sigmas);
    nonneg("steady.tolerance", s.steady_tolerance);
    nonneg("steady.rest_energy", s.steady_rest_energy);
    require(s.steady_blocks >= 3, "steady.blocks", "an integer >= 3", std::int64_t{s.steady_blocks});
    require(s.steady_min_windows >= 1, "steady.min_windows", "a number >= 1", s.steady_min_windows);
    nonneg("steady.accel_ratio", s.steady_accel_ratio);
    require(s.dump_every >= 0, "output.dump_every", "an integer >= 0 (0 = never)", s.dump_every);
    require(s.thermo_every > 0, "output.thermo_every", "an integer > 0", s.thermo_every);
    require(s.checkpoint_every >= 0, "output.checkpoint_every", "an integer >= 0 (0 = never)",
            s.checkpoint_every);
    require(s.checkpoint_minutes >= 0, "output.checkpoint_minutes",
            "a number of minutes >= 0 (0 = never)", s.checkpoint_minutes);
    require(s.keep_checkpoints >= 1, "output.keep_checkpoints", "an integer >= 1",
            std::int64_t{s.keep_checkpoints});
    if (s.contacts_definition != "overlap" && s.contacts_definition != "cohesive")
      fail_key("contacts.definition",
               "expected \"overlap\" or \"cohesive\", got " + quote(s.contacts_definition));
    if (!(s.contacts_zmin < s.contacts_zmax))
      fail_key("contacts.zmin", "expected contacts.zmin < contacts.zmax, got zmin = " +
                                    format_double(s.contacts_zmin) +
                                    ", zmax = " + format_double(s.contacts_zmax));

    // Grains: exactly one source.
    const bool file = !s.lammps_data.empty();
    if (file && s.pile_count > 0)
      throw InputError(file_ + ": keys `pile.count` and `initial.lammps_data` both give the "
                               "scene's grains; set only one" + where("pile.count"));
    if (!file && s.pile_count == 0)
      throw InputError(file_ +
                       ": the scene has no grains: set pile.count or initial.lammps_data");
    if (!file && !s.frozen_types.empty())
      fail_key("initial.frozen_types",
               "only used with initial.lammps_data, which is not set; expected no frozen_types");
    if (file) {
      std::error_code ec;
      const fs::path p(s.lammps_data);
      const bool exists = fs::exists(p, ec);
      if (!exists) fail_key("initial.lammps_data", "no such file `" + s.lammps_data + "`");
      if (!fs::is_regular_file(p, ec))
        fail_key("initial.lammps_data", "`" + s.lammps_data + "` is not a regular file");
      std::ifstream in(p, std::ios::binary);
      if (!in)
        fail_key("initial.lammps_data",
                 "cannot read `" + s.lammps_data + "`: " + std::strerror(errno));
    } else {
      // Minimum image: the box must hold twice the longest interaction
      // range (diameter 1 + cohesion reach + skin). With a LAMMPS file the
      // box comes from the file and its reader checks.
      const double need = 2.0 * (1.0 + s.contact.cohesion_reach() + s.skin);
      for (const auto& [key, len] : {std::pair{"box.lx", s.lx}, std::pair{"box.ly", s.ly}}) {
        if (len < need)
          fail_key(key, "the box must be at least 2 * (1 + cohesion reach " +
                            format_double(s.contact.cohesion_reach()) + " + neighbour.skin " +
                            format_double(s.skin) + ") = " + format_double(need) +
                            " for the minimum image convention, got " + format_double(len));
      }
    }
  }
};

}  // namespace

std::size_t edit_distance(const std::string& a, const std::string& b) {
  const std::size_t n = a.size(), m = b.size();
  std::vector<std::vector<std::size_t>> d(n + 1, std::vector<std::size_t>(m + 1));
  for (std::size_t i = 0; i <= n; ++i) d[i][0] = i;
  for (std::size_t j = 0; j <= m; ++j) d[0][j] = j;
  for (std::size_t i = 1; i <= n; ++i) {
    for (std::size_t j = 1; j <= m; ++j) {
      const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1])
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  }
  return d[n][m];
}

SceneReadResult parse_scene(const std::string& text, const std::string& source_name,
                            const std::string& base_dir) {
  return Reader(source_name, base_dir).run(text);
}

SceneReadResult read_scene(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the scene file: " + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path + ": cannot read the scene file");
  fs::path dir = fs::path(path).parent_path();
  if (dir.empty()) dir = ".";
  return parse_scene(ss.str(), path, dir.string());
}

std::string scene_to_toml(const Scene& scene) {
  Scene& s = const_cast<Scene&>(scene);  // KeyDef::ref is only read through here
  std::string out = "# plugflow scene, every key written (initial.lammps_data = \"\" means none)\n";
  std::string_view table;
  for (const auto& d : key_defs()) {
    if (d.table != table) {
      table = d.table;
      out += "\n[" + std::string(table) + "]\n";
    }
    out += std::string(d.key) + " = " + format_ref(d.ref(s)) + "\n";
  }
  return out;
}

}  // namespace plugflow

// Scene files: parsing, defaults, validation messages, round trip.
#include <doctest/doctest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace fs = std::filesystem;
using plugflow::InputError;
using plugflow::parse_scene;
using plugflow::read_scene;
using plugflow::Scene;
using plugflow::scene_to_toml;

namespace {

// One scratch folder per test process, removed at exit.
struct TempDir {
  fs::path path;
  TempDir() {
    std::random_device rd;
    path = fs::temp_directory_path() / ("plugflow_scene_test_" + std::to_string(rd()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

const fs::path& tmp() {
  static TempDir dir;
  return dir.path;
}

fs::path write_file(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

const char* kLammps =
    "LAMMPS data file\n\n2 atoms\n2 atom types\n\n0 10 xlo xhi\n0 10 ylo yhi\n0 10 zlo zhi\n\n"
    "Atoms # sphere\n\n1 1 1.0 1.9098593171027443 1 1 0\n2 2 1.0 1.9098593171027443 3 1 1\n";

bool has(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

void check_same(const Scene& a, const Scene& b) {
  CHECK(a.source == b.source);
  CHECK(a.lx == b.lx);
  CHECK(a.ly == b.ly);
  CHECK(a.base_thickness == b.base_thickness);
  CHECK(a.base_seed == b.base_seed);
  CHECK(a.pile_count == b.pile_count);
  CHECK(a.pile_seed == b.pile_seed);
  CHECK(a.pile_settle_time == b.pile_settle_time);
  CHECK(a.pile_settle_energy == b.pile_settle_energy);
  CHECK(a.lammps_data == b.lammps_data);
  CHECK(a.frozen_types == b.frozen_types);
  CHECK(a.angle_deg == b.angle_deg);
  CHECK(a.g == b.g);
  CHECK(a.contact.kn == b.contact.kn);
  CHECK(a.contact.kt == b.contact.kt);
  CHECK(a.contact.gamma_n == b.contact.gamma_n);
  CHECK(a.contact.gamma_t == b.contact.gamma_t);
  CHECK(a.contact.mu == b.contact.mu);
  CHECK(a.contact.cohesion_A == b.contact.cohesion_A);
  CHECK(a.contact.cohesion_ell == b.contact.cohesion_ell);
  CHECK(a.contact.cohesion_cutoff == b.contact.cohesion_cutoff);
  CHECK(a.skin == b.skin);
  CHECK(a.sort_every == b.sort_every);
  CHECK(a.follow_flow == b.follow_flow);
  CHECK(a.skin_auto == b.skin_auto);
  CHECK(a.dt == b.dt);
  CHECK(a.steps == b.steps);
  CHECK(a.threads == b.threads);
  CHECK(a.until_steady == b.until_steady);
  CHECK(a.dump_every == b.dump_every);
  CHECK(a.thermo_every == b.thermo_every);
  CHECK(a.checkpoint_every == b.checkpoint_every);
  CHECK(a.checkpoint_minutes == b.checkpoint_minutes);
  CHECK(a.keep_checkpoints == b.keep_checkpoints);
  CHECK(a.contacts_log == b.contacts_log);
  CHECK(a.contacts_definition == b.contacts_definition);
  CHECK(a.contacts_zmin == b.contacts_zmin);
  CHECK(a.contacts_zmax == b.contacts_zmax);
}

// The message of the InputError that parsing `text` as "bad.toml" throws.
std::string error_of(const std::string& text, const std::string& base_dir = "") {
  try {
    parse_scene(text, "bad.toml", base_dir.empty() ? tmp().string() : base_dir);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

const char* kFull = R"(
[box]
lx = 20.5
ly = 8
[base]
thickness = 1.5
seed = 11
[pile]
count = 1234
seed = 12
settle_time = 20.0
settle_energy = 1e-5
[gravity]
angle_deg = 24.5
g = 0.5
[contact]
kn = 100000
kt = 30000.0
gamma_n = 40.0
gamma_t = 20.0
mu = 0.3
[cohesion]
A = 0.5
ell = 0.02
cutoff = 2.0
[neighbour]
skin = 0.2
sort_every = 5
follow_flow = false
skin_auto = false
[run]
dt = 5e-5
steps = 1e6
threads = 4
until_steady = true
[output]
dump_every = 500
thermo_every = 50
checkpoint_every = 0
checkpoint_minutes = 10.5
keep_checkpoints = 2
[contacts]
log = true
definition = "cohesive"
zmin = 70
zmax = 100.0
)";

}  // namespace

TEST_CASE("scene: a full scene parses into the right fields") {
  auto r = parse_scene(kFull, "full.toml", tmp().string());
  const Scene& s = r.scene;
  CHECK(s.source == "full.toml");
  CHECK(s.lx == 20.5);
  CHECK(s.ly == 8.0);
  CHECK(s.base_thickness == 1.5);
  CHECK(s.base_seed == 11);
  CHECK(s.pile_count == 1234);
  CHECK(s.pile_seed == 12);
  CHECK(s.pile_settle_time == 20.0);
  CHECK(s.pile_settle_energy == 1e-5);
  CHECK(s.lammps_data.empty());
  CHECK(s.frozen_types.empty());
  CHECK(s.angle_deg == 24.5);
  CHECK(s.g == 0.5);
  CHECK(s.contact.kn == 1e5);
  CHECK(s.contact.kt == 3e4);
  CHECK(s.contact.gamma_n == 40.0);
  CHECK(s.contact.gamma_t == 20.0);
  CHECK(s.contact.mu == 0.3);
  CHECK(s.contact.cohesion_A == 0.5);
  CHECK(s.contact.cohesion_ell == 0.02);
  CHECK(s.contact.cohesion_cutoff == 2.0);
  CHECK(s.skin == 0.2);
  CHECK(s.sort_every == 5);
  CHECK(s.follow_flow == false);
  CHECK(s.skin_auto == false);
  CHECK(s.dt == 5e-5);
  CHECK(s.steps == 1000000);
  CHECK(s.threads == 4);
  CHECK(s.until_steady == true);
  CHECK(s.dump_every == 500);
  CHECK(s.thermo_every == 50);
  CHECK(s.checkpoint_every == 0);
  CHECK(s.checkpoint_minutes == 10.5);
  CHECK(s.keep_checkpoints == 2);
  CHECK(s.contacts_log == true);
  CHECK(s.contacts_definition == "cohesive");
  CHECK(s.contacts_zmin == 70.0);
  CHECK(s.contacts_zmax == 100.0);
  // Only the [initial] keys, run.sample_time and [steady] were left out.
  CHECK(r.defaulted.size() == 10);
  CHECK(has(r.defaulted, "initial.lammps_data = \"\""));
  CHECK(has(r.defaulted, "initial.frozen_types = []"));
}

TEST_CASE("scene: defaults are filled in and listed") {
  auto r = parse_scene("[pile]\ncount = 100\n", "min.toml", "");
  Scene expect;
  expect.source = "min.toml";
  expect.pile_count = 100;
  check_same(r.scene, expect);
  CHECK(r.scene.contact.kt == plugflow::ContactParams{}.kt);
  CHECK(r.defaulted.size() == 44);  // every key but pile.count
  CHECK(has(r.defaulted, "neighbour.follow_flow = true"));
  CHECK(has(r.defaulted, "neighbour.skin_auto = true"));
  CHECK(has(r.defaulted, "run.sample_time = 20.0"));
  CHECK(has(r.defaulted, "steady.window = 20.0"));
  CHECK(has(r.defaulted, "steady.blocks = 10"));
  CHECK(has(r.defaulted, "run.dt = 0.0001"));
  CHECK(has(r.defaulted, "box.lx = 40.0"));
  CHECK(has(r.defaulted, "contact.kn = 200000.0"));
  CHECK(has(r.defaulted, "contacts.definition = \"overlap\""));
  CHECK(has(r.defaulted, "run.until_steady = false"));
  CHECK(has(r.defaulted, "output.dump_every = 10000"));
  CHECK_FALSE(std::any_of(r.defaulted.begin(), r.defaulted.end(),
                          [](const std::string& s) { return s.rfind("pile.count", 0) == 0; }));
  // Top-level dotted keys and inline tables are the same tables.
  auto r2 = parse_scene("pile.count = 7\nrun = { dt = 2e-4 }\n", "dotted.toml", "");
  CHECK(r2.scene.pile_count == 7);
  CHECK(r2.scene.dt == 2e-4);
}

TEST_CASE("scene: contact.kt defaults to 2/7 of the given kn") {
  auto r = parse_scene("[pile]\ncount = 1\n[contact]\nkn = 70000\n", "kt.toml", "");
  CHECK(r.scene.contact.kn == 7e4);
  CHECK(r.scene.contact.kt == doctest::Approx(2e4).epsilon(1e-15));
  CHECK(has(r.defaulted, "contact.kt = " + std::string("20000.0")));
  auto r2 = parse_scene("[pile]\ncount = 1\n[contact]\nkn = 70000\nkt = 1234.5\n", "kt.toml", "");
  CHECK(r2.scene.contact.kt == 1234.5);
}

TEST_CASE("scene: scene_to_toml round trips to an identical Scene") {
  SUBCASE("pile scene with awkward numbers") {
    Scene s;
    s.source = "rt.toml";
    s.lx = 1.0 / 3.0 + 40;
    s.ly = 10.1;
    s.base_thickness = 0.1 + 0.2;
    s.base_seed = 9223372036854775807ull;
    s.pile_count = 42000;
    s.pile_seed = 0;
    s.pile_settle_time = 12.25;
    s.pile_settle_energy = 1e-300;
    s.angle_deg = 23.000000000000004;
    s.g = 0.0;
    s.contact.kn = 2e5 + 1e-10;
    s.contact.kt = 57142.857142857145;
    s.contact.gamma_n = 49.999999999999993;
    s.contact.gamma_t = 5e-324;
    s.contact.mu = 0.7;
    s.contact.cohesion_A = 1.0;
    s.contact.cohesion_ell = 0.0101;
    s.contact.cohesion_cutoff = 1.5;
    s.skin = 0.15;
    s.sort_every = 0;
    s.follow_flow = false;
    s.skin_auto = false;
    s.dt = 1e-4;
    s.steps = 123456789012;
    s.threads = 3;
    s.until_steady = true;
    s.dump_every = 0;
    s.thermo_every = 7;
    s.checkpoint_every = 1;
    s.checkpoint_minutes = 0.5;
    s.keep_checkpoints = 9;
    s.contacts_log = true;
    s.contacts_definition = "cohesive";
    s.contacts_zmin = -1e300;
    s.contacts_zmax = 1.7976931348623157e308;
    const std::string text = scene_to_toml(s);
    auto r = parse_scene(text, "rt.toml", "");
    check_same(r.scene, s);
    CHECK(r.defaulted.empty());  // every key written
    CHECK(scene_to_toml(r.scene) == text);
  }
  SUBCASE("default scene") {
    Scene s;
    s.source = "d.toml";
    s.pile_count = 1;
    auto r = parse_scene(scene_to_toml(s), "d.toml", "");
    check_same(r.scene, s);
  }
  SUBCASE("LAMMPS scene with a path that needs escaping") {
    const fs::path data = write_file(tmp() / "odd \"name\" \\ dir" / "grains.data", kLammps);
    Scene s;
    s.source = "l.toml";
    s.lammps_data = fs::absolute(data).lexically_normal().string();
    s.frozen_types = {2, 5};
    const std::string text = scene_to_toml(s);
    auto r = parse_scene(text, "l.toml", "/nonexistent-base");
    check_same(r.scene, s);
  }
  SUBCASE("seed beyond a TOML integer") {
    Scene s;
    s.pile_seed = ~0ull;
    CHECK_THROWS_AS(scene_to_toml(s), std::out_of_range);
  }
}

TEST_CASE("scene: bad values throw InputError naming the file and the key") {
  struct Case {
    const char* toml;
    const char* key;
    const char* expected;
  };
  const Case cases[] = {
      {"[contact]\nkn = -1\n", "contact.kn", "> 0"},
      {"[contact]\nkn = 0\n", "contact.kn", "> 0"},
      {"[contact]\nkt = 0.0\n", "contact.kt", "> 0"},
      {"[contact]\nkn = \"big\"\n", "contact.kn", "expected a number"},
      {"[contact]\nkn = nan\n", "contact.kn", "finite"},
      {"[contact]\nkn = inf\n", "contact.kn", "finite"},
      {"[contact]\ngamma_n = -0.5\n", "contact.gamma_n", ">= 0"},
      {"[contact]\ngamma_t = -1\n", "contact.gamma_t", ">= 0"},
      {"[contact]\nmu = -0.1\n", "contact.mu", ">= 0"},
      {"[cohesion]\nA = -1\n", "cohesion.A", ">= 0"},
      {"[cohesion]\nA = 1\nell = 0\n", "cohesion.ell", "> 0"},
      {"[cohesion]\ncutoff = 0\n", "cohesion.cutoff", "> 0"},
      {"[neighbour]\nskin = 0\n", "neighbour.skin", "> 0"},
      {"[neighbour]\nsort_every = -1\n", "neighbour.sort_every", ">= 0"},
      {"[run]\ndt = 0\n", "run.dt", "> 0"},
      {"[run]\ndt = -inf\n", "run.dt", "finite"},
      {"[run]\nsteps = -1\n", "run.steps", ">= 0"},
      {"[run]\nsteps = 10.5\n", "run.steps", "expected an integer"},
      {"[run]\nsteps = \"10\"\n", "run.steps", "expected an integer"},
      {"[run]\nthreads = -2\n", "run.threads", ">= 0"},
      {"[run]\nthreads = 1e10\n", "run.threads", "between"},
      {"[run]\nuntil_steady = 1\n", "run.until_steady", "true or false"},
      {"[box]\nlx = 0\n", "box.lx", "> 0"},
      {"[box]\nly = -3\n", "box.ly", "> 0"},
      {"[box]\nlx = 2.1\n", "box.lx", "minimum image"},
      {"[box]\nly = 2.2\n[cohesion]\nA = 1\nell = 0.05\ncutoff = 2\n", "box.ly", "2.4"},
      {"[base]\nthickness = 0\n", "base.thickness", "> 0"},
      {"[base]\nseed = -1\n", "base.seed", "between 0"},
      {"[pile]\ncount = 10\nseed = 1.5\n", "pile.seed", "expected an integer"},
      {"[pile]\ncount = 10\nsettle_time = -1\n", "pile.settle_time", ">= 0"},
      {"[gravity]\ng = -1\n", "gravity.g", ">= 0"},
      {"[gravity]\nangle_deg = 90\n", "gravity.angle_deg", "[0, 90)"},
      {"[gravity]\nangle_deg = -1\n", "gravity.angle_deg", "[0, 90)"},
      {"[output]\nthermo_every = 0\n", "output.thermo_every", "> 0"},
      {"[output]\ndump_every = -1\n", "output.dump_every", ">= 0"},
      {"[output]\ncheckpoint_every = -1\n", "output.checkpoint_every", ">= 0"},
      {"[output]\ncheckpoint_minutes = -1\n", "output.checkpoint_minutes", ">= 0"},
      {"[output]\nkeep_checkpoints = 0\n", "output.keep_checkpoints", ">= 1"},
      {"[contacts]\ndefinition = \"touching\"\n", "contacts.definition", "\"overlap\" or \"cohesive\""},
      {"[contacts]\nlog = \"yes\"\n", "contacts.log", "true or false"},
      {"[contacts]\nzmin = 5\nzmax = 5\n", "contacts.zmin", "zmin < "},
      {"[initial]\nfrozen_types = [1]\n", "initial.frozen_types", "lammps_data"},
      {"[initial]\nlammps_data = 3\n", "initial.lammps_data", "expected a string"},
      {"contact = 3\n", "contact", "must be a table"},
  };
  for (const auto& c : cases) {
    CAPTURE(c.toml);
    std::string text = c.toml;
    if (text.find("[pile]") == std::string::npos) text += "\n[pile]\ncount = 10\n";
    const std::string msg = error_of(text);
    CAPTURE(msg);
    CHECK(msg.find("bad.toml") != std::string::npos);
    CHECK(msg.find(std::string("`") + c.key + "`") != std::string::npos);
    CHECK(msg.find(c.expected) != std::string::npos);
  }
  // Pile counts are separate: they are the grains themselves.
  CHECK_THROWS_WITH_AS(parse_scene("[pile]\ncount = -1\n", "bad.toml", ""),
                       doctest::Contains("bad.toml: key `pile.count`"), InputError);
  CHECK_THROWS_WITH_AS(parse_scene("[pile]\ncount = 1000000001\n", "bad.toml", ""),
                       doctest::Contains("1000000000"), InputError);
  CHECK_THROWS_WITH_AS(parse_scene("[pile]\ncount = 10\n[initial]\nfrozen_types = [1, \"x\"]\n",
                                   "bad.toml", ""),
                       doctest::Contains("element 2"), InputError);
  // Messages point at the line of the key.
  CHECK(error_of("[pile]\ncount = 10\n\n[contact]\nkn = -1\n").find("(line 5)") !=
        std::string::npos);
}

TEST_CASE("scene: the grains come from exactly one place") {
  const fs::path data = write_file(tmp() / "one" / "g.data", kLammps);
  CHECK_THROWS_WITH_AS(
      parse_scene("[box]\nlx = 20\n", "bad.toml", ""),
      doctest::Contains("bad.toml: the scene has no grains: set pile.count or initial.lammps_data"),
      InputError);
  const std::string both = error_of("[pile]\ncount = 5\n[initial]\nlammps_data = \"" +
                                    data.string() + "\"\n");
  CHECK(both.find("bad.toml") != std::string::npos);
  CHECK(both.find("`pile.count`") != std::string::npos);
  CHECK(both.find("`initial.lammps_data`") != std::string::npos);
  // With a file, the box check is the LAMMPS reader's job.
  auto r = parse_scene("[box]\nlx = 1\n[initial]\nlammps_data = \"" + data.string() +
                           "\"\nfrozen_types = [1]\n",
                       "ok.toml", "");
  CHECK(r.scene.lammps_data == data.string());
  CHECK(r.scene.frozen_types == std::vector<std::int32_t>{1});
  CHECK(r.scene.imports_grains());
}

TEST_CASE("scene: unknown keys and tables suggest the nearest valid one") {
  const char* pile = "[pile]\ncount = 10\n";
  CHECK_THROWS_WITH_AS(
      parse_scene(std::string(pile) + "[contact]\ngama_n = 3\n", "scene.toml", ""),
      doctest::Contains("scene.toml: unknown key `contact.gama_n`; did you mean `contact.gamma_n`?"),
      InputError);
  CHECK(error_of(std::string(pile) + "[contcat]\nkn = 1\n")
            .find("bad.toml: unknown table `[contcat]`; did you mean `[contact]`?") !=
        std::string::npos);
  CHECK(error_of(std::string(pile) + "[neighbor]\nskin = 0.2\n").find("`[neighbour]`") !=
        std::string::npos);
  CHECK(error_of("dt = 1e-4\n" + std::string(pile))
            .find("unknown key `dt`; did you mean `run.dt`?") != std::string::npos);
  CHECK(error_of(std::string(pile) + "[contact]\nA = 1\n")
            .find("unknown key `contact.A`; did you mean `cohesion.A`?") != std::string::npos);
  CHECK(error_of(std::string(pile) + "[run]\nsetps = 10\n").find("did you mean `run.steps`?") !=
        std::string::npos);
  CHECK(error_of(std::string(pile) + "[pile]\n").find("bad.toml:3:") != std::string::npos);  // redefined table
  // Several unknown keys are all reported, in file order.
  const std::string many = error_of(std::string(pile) + "[run]\nstep = 1\n[box]\nlz = 3\n");
  CHECK(many.find("`run.step`") < many.find("`box.lz`"));
  CHECK(plugflow::edit_distance("gama_n", "gamma_n") == 1);
  CHECK(plugflow::edit_distance("setps", "steps") == 1);
  CHECK(plugflow::edit_distance("", "abc") == 3);
}

TEST_CASE("scene: syntax errors give file, line and column") {
  const std::string msg = error_of("[pile]\ncount = 10\n[run]\ndt = = 3\n");
  CAPTURE(msg);
  CHECK(msg.find("bad.toml:4:") != std::string::npos);
  const std::string msg2 = error_of("[pile\ncount = 10\n");
  CHECK(msg2.find("bad.toml:1:") != std::string::npos);
}

TEST_CASE("scene: files on disk and relative lammps_data") {
  const fs::path dir = tmp() / "runs" / "case1";
  const fs::path data = write_file(tmp() / "runs" / "data" / "grains.data", kLammps);
  const fs::path scene = write_file(
      dir / "scene.toml", "[initial]\nlammps_data = \"../data/grains.data\"\nfrozen_types = [2]\n");
  auto r = read_scene(scene.string());
  CHECK(r.scene.source == scene.string());
  CHECK(fs::path(r.scene.lammps_data).is_absolute());
  CHECK(fs::equivalent(r.scene.lammps_data, data));
  CHECK(r.scene.lammps_data == fs::absolute(data).lexically_normal().string());
  CHECK(r.scene.frozen_types == std::vector<std::int32_t>{2});

  // Missing file: the message names the key and the resolved path.
  const fs::path bad = write_file(dir / "missing.toml", "[initial]\nlammps_data = \"nope.data\"\n");
  try {
    read_scene(bad.string());
    FAIL("no error");
  } catch (const InputError& e) {
    const std::string msg = e.what();
    CAPTURE(msg);
    CHECK(msg.find(bad.string()) != std::string::npos);
    CHECK(msg.find("`initial.lammps_data`") != std::string::npos);
    CHECK(msg.find((fs::absolute(dir) / "nope.data").lexically_normal().string()) !=
          std::string::npos);
  }
  // A folder is not a data file.
  CHECK_THROWS_WITH_AS(parse_scene("[initial]\nlammps_data = \"runs\"\n", "bad.toml", tmp().string()),
                       doctest::Contains("not a regular file"), InputError);
  // A missing scene file.
  CHECK_THROWS_WITH_AS(read_scene((tmp() / "absent.toml").string()),
                       doctest::Contains("absent.toml"), InputError);
  // Round trip through disk of a written scene.
  const fs::path written = write_file(dir / "written.toml", scene_to_toml(r.scene));
  auto r2 = read_scene(written.string());
  r2.scene.source = r.scene.source;
  check_same(r2.scene, r.scene);
}

TEST_CASE("scene: doubles of every magnitude round trip exactly") {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> mant(1.0, 10.0);
  std::uniform_int_distribution<int> expo(-320, 307);
  Scene s;
  s.source = "num.toml";
  s.pile_count = 1;
  for (int i = 0; i < 300; ++i) {
    const double z = mant(rng) * std::pow(10.0, expo(rng));
    s.contacts_zmax = z > 0 ? z : 1.0;
    s.contacts_zmin = -std::nextafter(s.contacts_zmax, 0.0);
    s.pile_settle_energy = std::bit_cast<double>(rng() & 0x7fefffffffffffffull);  // any finite >= 0
    const auto r = parse_scene(scene_to_toml(s), "num.toml", "");
    REQUIRE(r.scene.contacts_zmax == s.contacts_zmax);
    REQUIRE(r.scene.contacts_zmin == s.contacts_zmin);
    REQUIRE(r.scene.pile_settle_energy == s.pile_settle_energy);
  }
}

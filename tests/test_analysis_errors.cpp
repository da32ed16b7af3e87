// plugflow-analyze on bad input, as a user meets it (SPEC 5): exit status 2
// and a message that names the file and says what was wanted. Cases already
// covered elsewhere are not repeated here: profiles with a missing dump.h5,
// a dump without /particles/grains/virial, --from beyond the last frame and
// a missing scene.toml (test_analysis_profiles.cpp); rheology without
// profiles.csv (test_analysis_fits.cpp).
//
// Each case starts from a small valid run folder written here (scene.toml
// and a dump of a two-layer lattice with 10 frames and observables, tilted
// from t = 1) and breaks one thing.
#include <doctest/doctest.h>
#include <hdf5.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "cli_runner.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "io/h5md_writer.hpp"
#include "io/scene_toml.hpp"

namespace fs = std::filesystem;
using plugflow::testing::CommandResult;
using plugflow::testing::run_analyze;
using plugflow::testing::ScratchDir;

namespace {

// scene.toml + dump.h5: 4 x 4 x 2 mobile grains on a frozen layer, frames at
// t = 0..9 (steps 0..900), gravity tilted to 20 degrees from t = 1.
void write_valid_run(const fs::path& dir) {
  plugflow::Scene scene;
  scene.lx = scene.ly = 4.0;
  scene.pile_count = 32;
  scene.angle_deg = 20.0;
  std::ofstream(dir / "scene.toml") << plugflow::scene_to_toml(scene);
  plugflow::GrainStore g;
  std::int64_t id = 1;
  for (int k = -1; k < 2; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i) g.add(id++, i + 0.5, j + 0.5, k + 0.5, 0.5, 1.0, k < 0);
  plugflow::H5mdWriter w((dir / "dump.h5").string(), plugflow::Box{4.0, 4.0}, g.size());
  const std::vector<double> virial(9 * g.size(), 0.0);
  for (int f = 0; f < 10; ++f) {
    for (std::size_t i = 0; i < g.size(); ++i) g.vx[i] = g.frozen[i] ? 0.0 : 0.1 * g.z[i];
    plugflow::Observables o;
    o.step = 100 * f;
    o.time = f;
    o.angle_deg = f >= 1 ? 20.0 : 0.0;
    o.kinetic_translational = 1.0;
    w.write_frame(o.step, o.time, g, virial);
    w.write_observables(o);
  }
  w.close();
}

// A valid run, with analysis/profiles.csv written by the profiles command.
void write_analysed_run(const fs::path& dir) {
  write_valid_run(dir);
  const CommandResult r = run_analyze("profiles " + dir.string() + " --from 1 --to 9");
  REQUIRE_MESSAGE(r.status == 0, r.output);
  REQUIRE(fs::exists(dir / "analysis" / "profiles.csv"));
}

void delete_link(const fs::path& file, const char* link) {
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  REQUIRE(f >= 0);
  REQUIRE(H5Ldelete(f, link, H5P_DEFAULT) >= 0);
  H5Fclose(f);
}

bool says(const CommandResult& r, const std::string& what) { return r.stderr_text.find(what) != std::string::npos; }

// Exit status 2 and every one of `needles` in the message on stderr.
void expect_bad_input(const std::string& args, const std::vector<std::string>& needles) {
  const CommandResult r = run_analyze(args);
  INFO("plugflow-analyze " << args << "\n" << r.output);
  CHECK(r.status == 2);
  for (const std::string& n : needles) {
    CAPTURE(n);
    CHECK(says(r, n));
  }
}

}  // namespace

TEST_CASE("analysis errors: a run folder that does not exist") {
  ScratchDir dir;
  const std::string missing = (dir.path / "no_such_run").string();
  for (const char* cmd : {"profiles", "steady", "plug", "rheology", "contacts", "phase"}) {
    CAPTURE(cmd);
    expect_bad_input(std::string(cmd) + " " + missing, {missing});
  }
}

TEST_CASE("analysis errors: no dump.h5 for steady and phase") {
  ScratchDir dir;
  write_valid_run(dir.path);
  fs::remove(dir.path / "dump.h5");
  const std::string dump = (dir.path / "dump.h5").string();
  expect_bad_input("steady " + dir.path.string(), {dump, "expected"});
  expect_bad_input("phase " + dir.path.string(), {dump, "expected"});
}

TEST_CASE("analysis errors: a dump.h5 that is not HDF5 (garbage bytes)") {
  ScratchDir dir;
  write_valid_run(dir.path);
  {
    std::ofstream out(dir.path / "dump.h5", std::ios::binary | std::ios::trunc);
    for (int i = 0; i < 4096; ++i) out.put(static_cast<char>((i * 131 + 7) % 251));
  }
  const std::string dump = (dir.path / "dump.h5").string();
  expect_bad_input("profiles " + dir.path.string() + " --from 1", {dump});
  expect_bad_input("steady " + dir.path.string(), {dump});
  expect_bad_input("phase " + dir.path.string(), {dump});
}

TEST_CASE("analysis errors: a truncated dump.h5") {
  // The first half of a valid dump: the superblock is there, the end of
  // the file (object headers, chunks) is not.
  ScratchDir dir;
  write_valid_run(dir.path);
  const fs::path dump = dir.path / "dump.h5";
  fs::resize_file(dump, fs::file_size(dump) / 2);
  expect_bad_input("profiles " + dir.path.string() + " --from 1", {dump.string()});
  expect_bad_input("steady " + dir.path.string(), {dump.string()});
}

TEST_CASE("analysis errors: a dump without the fields a command needs") {
  ScratchDir dir;
  write_valid_run(dir.path);
  const fs::path dump = dir.path / "dump.h5";
  SUBCASE("profiles: no velocities") {
    delete_link(dump, "/particles/grains/velocity");
    expect_bad_input("profiles " + dir.path.string() + " --from 1", {dump.string(), "/particles/grains/velocity"});
  }
  SUBCASE("profiles: no positions") {
    delete_link(dump, "/particles/grains/position");
    expect_bad_input("profiles " + dir.path.string() + " --from 1", {dump.string(), "/particles/grains/position"});
  }
  SUBCASE("steady: no kinetic energy series") {
    delete_link(dump, "/observables/kinetic_translational");
    expect_bad_input("steady " + dir.path.string(), {dump.string(), "kinetic_translational"});
  }
}

TEST_CASE("analysis errors: a window that holds no frames") {
  ScratchDir dir;
  write_valid_run(dir.path);
  const std::string d = dir.path.string(), dump = (dir.path / "dump.h5").string();
  // frames are at t = 0..9: a window before the first, one between two frames, one backwards
  expect_bad_input("profiles " + d + " --from -5 --to -1", {dump, "no frames in the window", "0 to 9"});
  expect_bad_input("profiles " + d + " --from 3.2 --to 3.8", {dump, "no frames in the window"});
  expect_bad_input("profiles " + d + " --from 6 --to 4", {dump, "no frames in the window"});
  CHECK_FALSE(fs::exists(dir.path / "analysis" / "profiles.csv"));
}

TEST_CASE("analysis errors: plug and rheology without analysis/profiles.csv") {
  ScratchDir dir;
  write_valid_run(dir.path);
  const std::string csv = (dir.path / "analysis" / "profiles.csv").string();
  for (const char* cmd : {"plug", "rheology"}) {
    CAPTURE(cmd);
    expect_bad_input(std::string(cmd) + " " + dir.path.string(), {csv, "plugflow-analyze profiles"});
  }
}

TEST_CASE("analysis errors: plug and rheology on a profiles.csv that is not a table") {
  ScratchDir dir;
  write_valid_run(dir.path);
  fs::create_directories(dir.path / "analysis");
  const std::string csv = (dir.path / "analysis" / "profiles.csv").string();
  std::ofstream(csv) << "# a comment\nz,phi,gdot\n0.5,0.6,0.1\n1.5,oops,0.1\n";
  for (const char* cmd : {"plug", "rheology"}) {
    CAPTURE(cmd);
    expect_bad_input(std::string(cmd) + " " + dir.path.string(), {csv + ":4", "phi"});
  }
}

TEST_CASE("analysis errors: contacts without contacts.h5") {
  // The run did not set contacts.log, so it wrote no contact log.
  ScratchDir dir;
  write_valid_run(dir.path);
  expect_bad_input("contacts " + dir.path.string(), {"contacts.h5"});
}

TEST_CASE("analysis errors: no scene.toml for plug, rheology and phase") {
  ScratchDir dir;
  write_analysed_run(dir.path);
  fs::remove(dir.path / "scene.toml");
  const std::string scene = (dir.path / "scene.toml").string();
  for (const char* cmd : {"plug", "rheology", "phase"}) {
    CAPTURE(cmd);
    expect_bad_input(std::string(cmd) + " " + dir.path.string(), {scene});
  }
}

TEST_CASE("analysis errors: a scene.toml that does not parse names its line") {
  ScratchDir dir;
  write_valid_run(dir.path);
  std::ofstream(dir.path / "scene.toml") << "[gravity]\nangle_deg = = 20\n";
  const std::string scene = (dir.path / "scene.toml").string();
  expect_bad_input("profiles " + dir.path.string() + " --from 1", {scene + ":2"});
}

// Bad input and numerical failure as a user meets them: exit status and a
// message that names the file, key or line and what was expected (SPEC 5).
#include <doctest/doctest.h>

#include <filesystem>
#include <string>

#include "cli_runner.hpp"

using namespace plugflow::testing;

namespace {
const std::string kPile = "[box]\nlx = 6.0\nly = 6.0\n[pile]\ncount = 50\n[run]\nsteps = 10\n";
std::string data_dir() { return std::string(PLUGFLOW_TEST_DATA) + "/lammps"; }
}  // namespace

TEST_CASE("cli: malformed TOML names the file and the line") {
  ScratchDir dir;
  const std::string scene = dir.file("broken.toml", "[box]\nlx = 6.0\nly = = 3\n");
  const CommandResult r = run_plugflow("check " + scene);
  CHECK(r.status == 2);
  CHECK(r.output.find("broken.toml:3") != std::string::npos);
}

TEST_CASE("cli: an unknown key suggests the nearest valid one") {
  ScratchDir dir;
  const std::string scene = dir.file("typo.toml", kPile + "[contact]\ngama_n = 40.0\n");
  const CommandResult r = run_plugflow("run " + scene + " -o " + (dir.path / "out").string());
  CHECK(r.status == 2);
  CHECK(r.output.find("typo.toml") != std::string::npos);
  CHECK(r.output.find("contact.gama_n") != std::string::npos);
  CHECK(r.output.find("contact.gamma_n") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(dir.path / "out" / "dump.h5"));
}

TEST_CASE("cli: a scene without grains says which keys to set") {
  ScratchDir dir;
  const CommandResult r = run_plugflow("check " + dir.file("empty.toml", "[run]\nsteps = 10\n"));
  CHECK(r.status == 2);
  CHECK(r.output.find("pile.count") != std::string::npos);
  CHECK(r.output.find("initial.lammps_data") != std::string::npos);
}

TEST_CASE("cli: non-positive stiffness and time step are refused") {
  ScratchDir dir;
  for (const std::string& bad : {std::string("[contact]\nkn = -5.0\n"), std::string("[contact]\nkn = 0\n")}) {
    const CommandResult r = run_plugflow("check " + dir.file("kn.toml", kPile + bad));
    CHECK(r.status == 2);
    CHECK(r.output.find("contact.kn") != std::string::npos);
  }
  const std::string dt_scene = "[box]\nlx = 6.0\nly = 6.0\n[pile]\ncount = 50\n[run]\nsteps = 10\ndt = 0.0\n";
  const CommandResult r = run_plugflow("check " + dir.file("dt.toml", dt_scene));
  CHECK(r.status == 2);
  CHECK(r.output.find("run.dt") != std::string::npos);
}

TEST_CASE("cli: a box too small for the grains (the pile does not fit) is refused") {
  ScratchDir dir;
  const CommandResult r = run_plugflow("check " + dir.file("small.toml", "[box]\nlx = 1.5\nly = 6.0\n[pile]\ncount = 50\n"));
  CHECK(r.status == 2);
  CHECK(r.output.find("box.lx") != std::string::npos);
}

TEST_CASE("cli: zero mass (density) in an imported file names the file and line") {
  ScratchDir dir;
  const std::string data = dir.file("zero.lmp",
                                    "x\n\n2 atoms\n1 atom types\n0 10 xlo xhi\n0 10 ylo yhi\n-5 50 zlo zhi\n\nAtoms # sphere\n\n"
                                    "1 1 1.0 1.9098593171027440 2 2 2\n2 1 1.0 0 5 5 5\n");
  const std::string scene = dir.file("zero.toml", "[initial]\nlammps_data = \"zero.lmp\"\n[run]\nsteps = 10\n");
  const CommandResult r = run_plugflow("check " + scene);
  CHECK(r.status == 2);
  CHECK(r.output.find("zero.lmp") != std::string::npos);
  CHECK(r.output.find("line 12") != std::string::npos);  // the line of the bad atom
}

TEST_CASE("cli: overlapping grains in an imported file are refused") {
  ScratchDir dir;
  dir.file("overlap.lmp",
           "x\n\n2 atoms\n1 atom types\n0 10 xlo xhi\n0 10 ylo yhi\n-5 50 zlo zhi\n\nAtoms # sphere\n\n"
           "1 1 1.0 1.9098593171027440 2 2 2\n2 1 1.0 1.9098593171027440 2.5 2 2\n");
  const std::string scene = dir.file("overlap.toml", "[initial]\nlammps_data = \"overlap.lmp\"\n[run]\nsteps = 10\n");
  const CommandResult r = run_plugflow("run " + scene + " -o " + (dir.path / "out").string());
  CHECK(r.status == 2);
  CHECK(r.output.find("overlap.lmp") != std::string::npos);
  CHECK(r.output.find("overlap") != std::string::npos);
}

TEST_CASE("cli: a time step above the stability limit is refused with the limit, unless --force") {
  ScratchDir dir;
  const std::string scene = dir.file(
      "fast.toml", "[initial]\nlammps_data = \"" + data_dir() + "/pair_head_on/data.lmp\"\n[gravity]\ng = 0\n[run]\nsteps = 20\ndt = 0.0015\n");
  const CommandResult refused = run_plugflow("run " + scene + " -o " + (dir.path / "a").string());
  CHECK(refused.status == 2);
  CHECK(refused.output.find("run.dt") != std::string::npos);
  CHECK(refused.output.find("stability limit 0.000912") != std::string::npos);
  // 1.6 x the limit still runs with --force; at 2.2 x this pair's collision
  // creates energy and the energy-jump check stops it (test_energy_jump.cpp).
  const CommandResult forced = run_plugflow("run " + scene + " -o " + (dir.path / "b").string() + " --force");
  CHECK_MESSAGE(forced.status == 0, forced.output);
}

TEST_CASE("cli: a run that blows up stops with status 3 and says when and why") {
  // The settled pile of the LAMMPS reference case with a step 5 times the
  // stability limit: its stiff contacts amplify every step until the overlap
  // runs away or the numbers overflow.
  ScratchDir dir;
  const std::string scene = dir.file("blowup.toml", "[initial]\nlammps_data = \"" + data_dir() +
                                                        "/pile_periodic/data.lmp\"\nfrozen_types = [2]\n[run]\nsteps = 20000\ndt = 0.0045\n");
  const CommandResult r = run_plugflow("run " + scene + " -o " + (dir.path / "out").string() + " --force");
  CHECK(r.status == 3);
  CHECK(r.output.find("numerical failure") != std::string::npos);
  CHECK(r.output.find("at step") != std::string::npos);
  CHECK(r.output.find("dt = 0.0045") != std::string::npos);
}

TEST_CASE("cli: a blow-up while the rough base settles says so, and names the limit `plugflow check` predicts") {
  // A generated cohesive chute at 5.7 x its stability limit: the rough
  // base, which settles first under a law of its own (frictionless, no
  // cohesion, so a limit 4% higher), runs away within a few dozen steps.
  // The message must name that phase and the scene's limit, the one check
  // prints (check rounds it to 4 digits, the message to 6: compared to
  // 1e-3).
  ScratchDir dir;
  const std::string scene =
      dir.file("base_blowup.toml",
               "[box]\nlx = 4.0\nly = 4.0\n[pile]\ncount = 40\n[cohesion]\nA = 0.8\nell = 0.01\n[run]\nsteps = 100\n"
               "dt = 0.005\n");
  auto number_after = [](const std::string& text, const std::string& key) {
    const std::size_t at = text.find(key);
    REQUIRE_MESSAGE(at != std::string::npos, text);
    return std::stod(text.substr(at + key.size()));
  };
  const CommandResult check = run_plugflow("check " + scene + " --force");
  REQUIRE_MESSAGE(check.status == 0, check.output);
  const double predicted = number_after(check.output, "stability limit ");
  const CommandResult r = run_plugflow("run " + scene + " -o " + (dir.path / "out").string() + " --force");
  CHECK(r.status == 3);
  CHECK_MESSAGE(r.output.find("while the rough base settled") != std::string::npos, r.output);
  CHECK(r.output.find("dt = 0.005") != std::string::npos);
  CHECK(number_after(r.output, "stability limit ") == doctest::Approx(predicted).epsilon(1e-3));
}

TEST_CASE("cli: a non-empty output directory is not overwritten unless asked") {
  ScratchDir dir;
  const std::string scene = dir.file(
      "ok.toml", "[initial]\nlammps_data = \"" + data_dir() + "/pair_head_on/data.lmp\"\n[gravity]\ng = 0\n[run]\nsteps = 20\n");
  std::filesystem::create_directories(dir.path / "out");
  dir.file("out/keep.txt", "precious");
  const CommandResult r = run_plugflow("run " + scene + " -o " + (dir.path / "out").string());
  CHECK(r.status == 2);
  CHECK(r.output.find("not empty") != std::string::npos);
  CHECK(std::filesystem::exists(dir.path / "out" / "keep.txt"));
  const CommandResult again = run_plugflow("run " + scene + " -o " + (dir.path / "out").string() + " --overwrite");
  CHECK(again.status == 0);
  CHECK(std::filesystem::exists(dir.path / "out" / "dump.h5"));
  CHECK(std::filesystem::exists(dir.path / "out" / "log.txt"));
  CHECK(std::filesystem::exists(dir.path / "out" / "scene.toml"));
}

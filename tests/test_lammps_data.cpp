// LAMMPS data files (io/lammps_data): reading, checks, and write -> read round trips.
#include <doctest/doctest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <sys/stat.h>

#include "io/input_error.hpp"
#include "io/lammps_data.hpp"

namespace fs = std::filesystem;
using plugflow::GrainStore;
using plugflow::InputError;
using plugflow::LammpsData;
using plugflow::read_lammps_data;
using plugflow::write_lammps_data;

namespace {

constexpr double kPi = 3.14159265358979323846;

struct TempDir {
  fs::path path;
  TempDir() {
    std::random_device rd;
    path = fs::temp_directory_path() / ("plugflow_lammps_data_" + std::to_string(rd()) + std::to_string(rd()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string write(const std::string& name, const std::string& text) const {
    const auto p = (path / name).string();
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
};

// The message of the InputError that reading throws ("" and a failed check if none).
std::string error_of(const std::string& file, const std::vector<std::int32_t>& frozen = {}) {
  try {
    read_lammps_data(file, frozen);
  } catch (const InputError& e) {
    return e.what();
  }
  FAIL_CHECK("no InputError for " << file);
  return {};
}

std::string header(const std::string& natoms, const std::string& extra = "") {
  return "LAMMPS data file for a test\n\n" + natoms + " atoms\n2 atom types\n" + extra +
         "0.0 10.0 xlo xhi\n0.0 10.0 ylo yhi\n-5.0 50.0 zlo zhi\n\n";
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

// Every field the data file carries, bitwise.
void check_same_grains(const GrainStore& a, const GrainStore& b) {
  REQUIRE(a.size() == b.size());
  std::size_t mismatches = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const bool same = same_bits(a.x[i], b.x[i]) && same_bits(a.y[i], b.y[i]) && same_bits(a.z[i], b.z[i]) &&
                      same_bits(a.vx[i], b.vx[i]) && same_bits(a.vy[i], b.vy[i]) && same_bits(a.vz[i], b.vz[i]) &&
                      same_bits(a.wx[i], b.wx[i]) && same_bits(a.wy[i], b.wy[i]) && same_bits(a.wz[i], b.wz[i]) &&
                      same_bits(a.radius[i], b.radius[i]) && same_bits(a.mass[i], b.mass[i]) &&
                      a.id[i] == b.id[i] && a.type[i] == b.type[i] && a.frozen[i] == b.frozen[i] &&
                      a.image_x[i] == b.image_x[i] && a.image_y[i] == b.image_y[i];
    if (!same && mismatches++ < 5) {
      INFO("grain " << i << " id " << a.id[i]);
      CHECK(same);
    }
  }
  CHECK(mismatches == 0);
}

std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST_CASE("lammps data: reads atoms, velocities, spins, images and frozen types") {
  TempDir dir;
  const std::string file = dir.write(
      "atoms.lmp",
      "LAMMPS data file: 5 atoms 3 atom types (title line is never parsed)\n"
      "\n"
      "# a comment line\n"
      "5 atoms   # trailing comment\n"
      "3 atom types\n"
      "2 bonds\n"
      "\n"
      "0.0 10.0 xlo xhi\n"
      "0.0 12.5 ylo yhi\n"
      "-5.0 50.0 zlo zhi\n"
      "0.0 0.0 0.0 xy xz yz\n"
      "\n"
      "Masses\n"
      "\n"
      "1 1.0\n"
      "2 1.0\n"
      "3 1.0\n"
      "\n"
      "Atoms # sphere\n"
      "\n"
      "3 2 1.0 1.909859317102744 2.5 3.5 -0.25 0 0 0\n"
      "1 1 1.0 1.909859317102744 4.480925 5.0 5.0 0 0 0\n"
      "7 1 0.5 2.0 12.25 -1.0 7.0 1 -2 5   # x and y outside the box: wrapped\n"
      "\n"
      "2 3 1.2 3.0 0.0 0.0 60.0 0 0 0\n"
      "9 1 1.0 1.909859317102744 7.0 7.0 2.0 0 0 0\n"
      "\n"
      "Bonds\n"
      "\n"
      "1 1 1 2\n"
      "2 1 2 3\n"
      "\n"
      "Velocities\n"
      "\n"
      "9 0 0 0 0 0 0\n"
      "1 0.5 -0.25 0.125 1.5 -2.5 3.5\n"
      "3 -1e-3 2e-3 -3e-3 4 5 6\n"
      "7 0 0 0 0 0 0\n"
      "2 0 0 0 0 0 0\n");
  const LammpsData data = read_lammps_data(file, {2, 3, 5});
  const GrainStore& g = data.grains;
  REQUIRE(g.size() == 5);
  CHECK(data.box.lx == 10.0);
  CHECK(data.box.ly == 12.5);
  CHECK(data.xlo == 0.0);
  CHECK(data.ylo == 0.0);
  CHECK(data.zlo == -5.0);
  CHECK(data.zhi == 50.0);

  // File order is kept.
  CHECK(g.id == std::vector<std::int64_t>{3, 1, 7, 2, 9});
  CHECK(g.type == std::vector<std::int32_t>{2, 1, 1, 3, 1});
  CHECK(g.frozen == std::vector<std::uint8_t>{1, 0, 0, 1, 0});

  // Grain id 1: positions bitwise as written, velocities and spins.
  CHECK(same_bits(g.x[1], 4.480925));
  CHECK(same_bits(g.y[1], 5.0));
  CHECK(same_bits(g.z[1], 5.0));
  CHECK(g.vx[1] == 0.5);
  CHECK(g.vy[1] == -0.25);
  CHECK(g.vz[1] == 0.125);
  CHECK(g.wx[1] == 1.5);
  CHECK(g.wy[1] == -2.5);
  CHECK(g.wz[1] == 3.5);
  CHECK(g.vx[0] == -1e-3);
  CHECK(g.wz[0] == 6.0);
  CHECK(g.x_built[1] == g.x[1]);

  // Radius, and mass as LAMMPS computes it: 4.0*MY_PI/3.0 * r*r*r * density.
  CHECK(g.radius[1] == 0.5);
  CHECK(std::abs(g.mass[1] - 1.0) <= 1e-15);
  CHECK(same_bits(g.mass[1], 4.0 * kPi / 3.0 * 0.5 * 0.5 * 0.5 * 1.909859317102744));
  CHECK(same_bits(g.mass[1], 0.9999999999999999));  // what LAMMPS 29Sep2021 prints
  CHECK(g.radius[3] == 0.6);
  CHECK(same_bits(g.mass[3], 4.0 * kPi / 3.0 * 0.6 * 0.6 * 0.6 * 3.0));
  CHECK(same_bits(g.mass[2], 4.0 * kPi / 3.0 * 0.25 * 0.25 * 0.25 * 2.0));

  // z is open and kept (z = 60 above zhi, z = -0.25 below the base); x, y wrapped with image flags.
  CHECK(g.z[3] == 60.0);
  CHECK(g.z[0] == -0.25);
  CHECK(g.x[2] == 2.25);
  CHECK(g.image_x[2] == 1 + 1);
  CHECK(g.y[2] == 11.5);
  CHECK(g.image_y[2] == -2 - 1);
  CHECK(g.image_x[0] == 0);
  CHECK(g.image_y[0] == 0);
  CHECK(g.x[3] == 0.0);
  for (std::size_t i = 0; i < g.size(); ++i) {
    CHECK(g.x[i] >= 0.0);
    CHECK(g.x[i] < data.box.lx);
    CHECK(g.y[i] >= 0.0);
    CHECK(g.y[i] < data.box.ly);
  }
}

TEST_CASE("lammps data: no Velocities section leaves grains at rest; shifted box origin") {
  TempDir dir;
  const std::string file = dir.write("shifted.lmp",
                                     "title\n2 atoms\n-5 5 xlo xhi\n-2.5 2.5 ylo yhi\n\n"
                                     "Atoms\n\n"
                                     "1 1 1 1.909859317102744 -4.75 2.25 0.5 0 0 0\n"
                                     "2 1 1 1.909859317102744 5.5 -2.5 3.0 0 4 0\n");
  const LammpsData data = read_lammps_data(file, {});
  const GrainStore& g = data.grains;
  REQUIRE(g.size() == 2);
  CHECK(data.xlo == -5.0);
  CHECK(data.ylo == -2.5);
  CHECK(data.zlo == -0.5);  // LAMMPS's default when the header has no zlo zhi
  CHECK(data.zhi == 0.5);
  CHECK(data.box.lx == 10.0);
  CHECK(data.box.ly == 5.0);
  CHECK(g.x[0] == 0.25);  // x - xlo
  CHECK(g.y[0] == 4.75);
  CHECK(g.x[1] == 0.5);  // 5.5 - (-5) = 10.5 wraps to 0.5
  CHECK(g.image_x[1] == 1);
  CHECK(g.y[1] == 0.0);
  CHECK(g.image_y[1] == 4);
  CHECK(g.z[1] == 3.0);
  for (std::size_t i = 0; i < 2; ++i) {
    CHECK(g.vx[i] == 0.0);
    CHECK(g.wz[i] == 0.0);
    CHECK(g.frozen[i] == 0);
  }

  // Written back with the origin: the same coordinates as the file.
  const std::string out = (dir.path / "shifted_out.lmp").string();
  write_lammps_data(out, g, data.box, data.zlo, data.zhi, data.xlo, data.ylo);
  const LammpsData again = read_lammps_data(out, {});
  CHECK(again.xlo == -5.0);
  CHECK(again.ylo == -2.5);
  check_same_grains(g, again.grains);
}

TEST_CASE("lammps data: reads the LAMMPS reference cases") {
  const std::string base = std::string(PLUGFLOW_TEST_DATA) + "/lammps/";
  const LammpsData pair = read_lammps_data(base + "pair_head_on/data.lmp", {2});
  REQUIRE(pair.grains.size() == 2);
  CHECK(pair.grains.vx[0] == 0.5);
  CHECK(pair.grains.vx[1] == -0.5);
  CHECK(pair.grains.x[0] == 4.480925);
  CHECK(pair.box.lx == 10.0);

  const LammpsData roll = read_lammps_data(base + "base_roll/data.lmp", {2});
  CHECK(roll.grains.size() == 101);
  CHECK(roll.grains.mobile_count() == 1);
  CHECK(roll.zlo == -5.0);
  CHECK(roll.zhi == 50.0);

  const LammpsData pile = read_lammps_data(base + "pile_periodic/data.lmp", {2});
  CHECK(pile.grains.size() == 76);
  CHECK(pile.box.lx == 4.5);
  for (std::size_t i = 0; i < pile.grains.size(); ++i) CHECK(std::abs(pile.grains.mass[i] - 1.0) <= 1e-15);
}

TEST_CASE("lammps data: write -> read round trip is bitwise") {
  TempDir dir;
  // A jittered lattice of polydisperse grains with a frozen base, random
  // velocities and spins, image flags, a negative zero; masses from a density
  // (as read from a file) or m = 1 for d = 1 (as the scene builder makes them).
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const plugflow::Box box{9.0, 6.0};
  GrainStore g;
  std::int64_t next_id = 1000;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 7; ++i) {
        const double r = k == 3 ? 0.5 : 0.45 + 0.05 * u(rng);
        const double density = (k % 2 == 0) ? 6.0 / kPi : 1.0 + 0.5 * (u(rng) + 1.0);
        const double mass = k == 3 ? 1.0 : 4.0 * kPi / 3.0 * r * r * r * density;
        const bool base = k == 0;
        const std::size_t n = g.add(next_id, 0.65 + 1.2 * i + 0.05 * u(rng), 0.6 + 1.2 * j + 0.05 * u(rng),
                                    (base ? -0.1 : 1.2 * k) + 0.05 * u(rng), r, mass, base, base ? 2 : 1);
        next_id += 3;
        if (base) continue;
        g.vx[n] = u(rng); g.vy[n] = 1e-7 * u(rng); g.vz[n] = -u(rng);
        g.wx[n] = 10 * u(rng); g.wy[n] = u(rng) * 1e-300; g.wz[n] = -0.0;
        g.image_x[n] = static_cast<std::int32_t>(std::floor(5 * u(rng)));
        g.image_y[n] = -3;
      }
  const std::string first = (dir.path / "first.lmp").string();
  write_lammps_data(first, g, box, -5.0, 50.0);
  const LammpsData back = read_lammps_data(first, {2});
  CHECK(back.box.lx == box.lx);
  CHECK(back.box.ly == box.ly);
  CHECK(back.zlo == -5.0);
  CHECK(back.zhi == 50.0);
  check_same_grains(g, back.grains);

  // Writing what was read gives the same file byte for byte.
  const std::string second = (dir.path / "second.lmp").string();
  write_lammps_data(second, back.grains, back.box, back.zlo, back.zhi, back.xlo, back.ylo);
  CHECK(slurp(first) == slurp(second));

  // A file written by another code survives read -> write -> read.
  const LammpsData ref = read_lammps_data(std::string(PLUGFLOW_TEST_DATA) + "/lammps/base_roll/data.lmp", {2});
  const std::string third = (dir.path / "third.lmp").string();
  write_lammps_data(third, ref.grains, ref.box, ref.zlo, ref.zhi);
  check_same_grains(ref.grains, read_lammps_data(third, {2}).grains);
}

TEST_CASE("lammps data: a pipe reads as the regular file it carries") {
  // A regular file is mapped (read_lammps_data); anything else is read as a
  // stream. Both must give the same grains, bit for bit.
  TempDir dir;
  const std::string file = std::string(PLUGFLOW_TEST_DATA) + "/lammps/base_roll/data.lmp";
  const LammpsData mapped = read_lammps_data(file, {2});
  const std::string fifo = (dir.path / "data.fifo").string();
  REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
  const std::string text = slurp(file);
  std::thread writer([&] { std::ofstream(fifo, std::ios::binary) << text; });
  const LammpsData streamed = read_lammps_data(fifo, {2});
  writer.join();
  CHECK(streamed.box.lx == mapped.box.lx);
  CHECK(streamed.box.ly == mapped.box.ly);
  CHECK(streamed.zlo == mapped.zlo);
  check_same_grains(mapped.grains, streamed.grains);
}

TEST_CASE("lammps data: a mass no density reproduces comes back within one ulp") {
  // LAMMPS derives mass from density, and about one mass in ten has no
  // double density with volume * density == mass; the writer picks the closest.
  TempDir dir;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.5, 2.0);
  GrainStore g;
  for (int i = 0; i < 64; ++i) g.add(i + 1, 0.5 + 1.1 * (i % 8), 0.5 + 1.1 * (i / 8), 0.0, 0.3 + 0.002 * i, u(rng), false);
  const std::string file = (dir.path / "masses.lmp").string();
  write_lammps_data(file, g, plugflow::Box{9.0, 9.0}, -1.0, 1.0);
  const GrainStore back = read_lammps_data(file, {}).grains;
  REQUIRE(back.size() == g.size());
  int exact = 0;
  for (std::size_t i = 0; i < g.size(); ++i) {
    CHECK(std::abs(back.mass[i] - g.mass[i]) <= std::nextafter(g.mass[i], 10.0) - g.mass[i]);
    exact += same_bits(back.mass[i], g.mass[i]);
    CHECK(same_bits(back.radius[i], g.radius[i]));
  }
  CHECK(exact >= 48);
}

TEST_CASE("lammps data: empty store writes a file that reads back empty") {
  TempDir dir;
  const std::string file = (dir.path / "empty.lmp").string();
  write_lammps_data(file, GrainStore{}, plugflow::Box{5.0, 4.0}, 0.0, 10.0);
  const LammpsData data = read_lammps_data(file, {});
  CHECK(data.grains.size() == 0);
  CHECK(data.box.lx == 5.0);
  CHECK(data.box.ly == 4.0);
}

TEST_CASE("lammps data: overlap check uses minimum image and a cell list") {
  TempDir dir;
  SUBCASE("across the periodic boundary in x") {
    const std::string file = dir.write("wrap.lmp", header("2") +
                                                       "Atoms\n\n"
                                                       "11 1 1 1 0.2 5 5\n"
                                                       "12 1 1 1 9.7 5 5\n");
    const std::string msg = error_of(file);
    CHECK(msg.find("wrap.lmp") != std::string::npos);
    CHECK(msg.find("line 12") != std::string::npos);
    CHECK(msg.find("11") != std::string::npos);
    CHECK(msg.find("12 overlap by 0.") != std::string::npos);
  }
  SUBCASE("across the periodic boundary in y, frozen grains included") {
    const std::string file = dir.write("wrapy.lmp", header("2") +
                                                        "Atoms\n\n"
                                                        "5 2 1 1 5 9.99 5\n"
                                                        "6 2 1 1 5 0.5 5.1\n");
    const std::string msg = error_of(file, {2});
    CHECK(msg.find("atoms 5 (line 11) and 6 overlap") != std::string::npos);
    CHECK(msg.find("line 12") != std::string::npos);
  }
  SUBCASE("touching grains and overlaps within the tolerance are accepted") {
    const std::string file = dir.write("touch.lmp", header("3") +
                                                        "Atoms\n\n"
                                                        "1 1 1 1 0.5 5 5\n"
                                                        "2 1 1 1 9.5 5 5\n"                 // touches 1 through x = 0
                                                        "3 1 0.5 1 0.5 5 5.746\n");  // 0.004 < 0.02 * 0.5
    CHECK(read_lammps_data(file, {}).grains.size() == 3);
    // A looser tolerance lets a bigger overlap through; a stricter one does not.
    CHECK_THROWS_AS(read_lammps_data(file, {}, 1e-3), InputError);
  }
  SUBCASE("a dense packing of many grains is checked quickly") {
    // 32 x 32 x 16 simple cubic lattice at spacing 1: every grain touches six others.
    std::string text = "title\n16384 atoms\n1 atom types\n0 32 xlo xhi\n0 32 ylo yhi\n0 16 zlo zhi\n\nAtoms\n\n";
    std::int64_t id = 1;
    for (int k = 0; k < 16; ++k)
      for (int j = 0; j < 32; ++j)
        for (int i = 0; i < 32; ++i)
          text += std::to_string(id++) + " 1 1 1.909859317102744 " + std::to_string(i + 0.5) + " " +
                  std::to_string(j + 0.5) + " " + std::to_string(k + 0.5) + "\n";
    const std::string ok = dir.write("lattice.lmp", text);
    CHECK(read_lammps_data(ok, {}).grains.size() == 16384);
    // Squeeze the last grain into its neighbour.
    const auto last = text.rfind("31.500000 15.500000");
    text.replace(last, 9, "31.000000");
    const std::string bad = dir.write("lattice_bad.lmp", text);
    const std::string msg = error_of(bad);
    CHECK(msg.find("line 16393") != std::string::npos);
    CHECK(msg.find("and 16384 overlap by 0.5 d") != std::string::npos);
  }
}

TEST_CASE("lammps data: errors name the file, the line and what was expected") {
  TempDir dir;
  const std::string good_atoms = "Atoms # sphere\n\n1 1 1 1 1 1 1\n2 1 1 1 3 3 3\n";

  SUBCASE("missing file") {
    const std::string msg = error_of((dir.path / "nope.lmp").string());
    CHECK(msg.find("nope.lmp") != std::string::npos);
    CHECK(msg.find("cannot open") != std::string::npos);
  }
  SUBCASE("empty file") { CHECK(error_of(dir.write("empty.lmp", "")).find("empty.lmp") != std::string::npos); }
  SUBCASE("no atoms count") {
    const std::string msg =
        error_of(dir.write("noatoms.lmp", "t\n0 10 xlo xhi\n0 10 ylo yhi\n\n" + good_atoms));
    CHECK(msg.find("noatoms.lmp") != std::string::npos);
    CHECK(msg.find("N atoms") != std::string::npos);
  }
  SUBCASE("no xlo xhi") {
    const std::string msg = error_of(dir.write("nox.lmp", "t\n2 atoms\n0 10 ylo yhi\n\n" + good_atoms));
    CHECK(msg.find("nox.lmp") != std::string::npos);
    CHECK(msg.find("xlo xhi") != std::string::npos);
  }
  SUBCASE("no ylo yhi") {
    const std::string msg = error_of(dir.write("noy.lmp", "t\n2 atoms\n0 10 xlo xhi\n\n" + good_atoms));
    CHECK(msg.find("ylo yhi") != std::string::npos);
  }
  SUBCASE("malformed bounds") {
    const std::string msg = error_of(dir.write("badx.lmp", "t\n2 atoms\n10 xlo xhi\n0 10 ylo yhi\n\n" + good_atoms));
    CHECK(msg.find("badx.lmp, line 3") != std::string::npos);
    CHECK(msg.find("XLO XHI") != std::string::npos);
    const std::string inverted =
        error_of(dir.write("inv.lmp", "t\n2 atoms\n10 0 xlo xhi\n0 10 ylo yhi\n\n" + good_atoms));
    CHECK(inverted.find("inv.lmp, line 3") != std::string::npos);
    CHECK(inverted.find("hi > lo") != std::string::npos);
  }
  SUBCASE("tilted box") {
    const std::string msg = error_of(dir.write("tilt.lmp", header("2", "0.5 0 0 xy xz yz\n") + good_atoms));
    CHECK(msg.find("tilt.lmp, line 5") != std::string::npos);
    CHECK(msg.find("triclinic") != std::string::npos);
  }
  SUBCASE("box too small") {
    const std::string msg =
        error_of(dir.write("small.lmp", "t\n2 atoms\n0 10 xlo xhi\n0 2.1 ylo yhi\n\n" + good_atoms));
    CHECK(msg.find("small.lmp, line 4") != std::string::npos);
    CHECK(msg.find("too small for the minimum image convention") != std::string::npos);
    const std::string big = error_of(dir.write(
        "big.lmp", "t\n1 atoms\n0 5 xlo xhi\n0 5 ylo yhi\n\nAtoms\n\n1 1 3 1 1 1 1\n"));  // 5 < 2.2 * 3
    CHECK(big.find("big.lmp") != std::string::npos);
    CHECK(big.find("too small for the minimum image convention") != std::string::npos);
  }
  SUBCASE("wrong number of columns") {
    const std::string msg = error_of(dir.write("cols.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\n2 1 1 1 3 3 3 0 0\n"));
    CHECK(msg.find("cols.lmp, line 12") != std::string::npos);
    CHECK(msg.find("has 9 columns; expected 7") != std::string::npos);
  }
  SUBCASE("image flags on some lines only") {
    // LAMMPS takes the column count from the first line and would drop these flags.
    const std::string msg = error_of(dir.write("mixed.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\n2 1 1 1 3 3 3 0 1 0\n"));
    CHECK(msg.find("mixed.lmp, line 12") != std::string::npos);
    CHECK(msg.find("first one (line 11) has 7") != std::string::npos);
  }
  SUBCASE("non-numeric field") {
    const std::string msg = error_of(dir.write("nan.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\n2 1 1 1 3 abc 3\n"));
    CHECK(msg.find("nan.lmp, line 12") != std::string::npos);
    CHECK(msg.find("(y) is 'abc'") != std::string::npos);
    const std::string real_id = error_of(dir.write("realid.lmp", header("2") + "Atoms\n\n1.5 1 1 1 1 1 1\n2 1 1 1 3 3 3\n"));
    CHECK(real_id.find("realid.lmp, line 11") != std::string::npos);
    CHECK(real_id.find("(id)") != std::string::npos);
    const std::string inf = error_of(dir.write("inf.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 inf\n2 1 1 1 3 3 3\n"));
    CHECK(inf.find("inf.lmp, line 11") != std::string::npos);
    const std::string image = error_of(dir.write("img.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1 0 0.5 0\n2 1 1 1 3 3 3 0 0 0\n"));
    CHECK(image.find("img.lmp, line 11") != std::string::npos);
    CHECK(image.find("(iy)") != std::string::npos);
  }
  SUBCASE("stray word inside Atoms") {
    const std::string msg = error_of(dir.write("word.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\nhello 1 1 1 3 3 3\n"));
    CHECK(msg.find("word.lmp, line 12") != std::string::npos);
  }
  SUBCASE("non-positive diameter or density, bad type or id") {
    const std::string d = error_of(dir.write("diam.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\n2 1 0 1 3 3 3\n"));
    CHECK(d.find("diam.lmp, line 12") != std::string::npos);
    CHECK(d.find("diameter 0; expected > 0") != std::string::npos);
    const std::string r = error_of(dir.write("dens.lmp", header("2") + "Atoms\n\n1 1 1 -1 1 1 1\n2 1 1 1 3 3 3\n"));
    CHECK(r.find("dens.lmp, line 11") != std::string::npos);
    CHECK(r.find("density -1; expected > 0") != std::string::npos);
    const std::string t = error_of(dir.write("type.lmp", header("2") + "Atoms\n\n1 1 1 1 1 1 1\n2 3 1 1 3 3 3\n"));
    CHECK(t.find("type.lmp, line 12") != std::string::npos);
    CHECK(t.find("expected 1..2") != std::string::npos);
    const std::string z = error_of(dir.write("id0.lmp", header("2") + "Atoms\n\n0 1 1 1 1 1 1\n2 1 1 1 3 3 3\n"));
    CHECK(z.find("id0.lmp, line 11") != std::string::npos);
  }
  SUBCASE("duplicate id") {
    const std::string msg = error_of(dir.write("dup.lmp", header("3") + "Atoms\n\n4 1 1 1 1 1 1\n5 1 1 1 3 3 3\n4 1 1 1 5 5 5\n"));
    CHECK(msg.find("dup.lmp, line 13") != std::string::npos);
    CHECK(msg.find("duplicate atom id 4 (first at line 11)") != std::string::npos);
  }
  SUBCASE("fewer atom lines than declared") {
    const std::string msg = error_of(dir.write("few.lmp", header("3") + good_atoms + "\nVelocities\n\n1 0 0 0 0 0 0\n"));
    CHECK(msg.find("few.lmp, line 9") != std::string::npos);
    CHECK(msg.find("has 2 lines; expected 3") != std::string::npos);
  }
  SUBCASE("more atom lines than declared") {
    const std::string msg = error_of(dir.write("many.lmp", header("1") + good_atoms));
    CHECK(msg.find("many.lmp, line 12") != std::string::npos);
    CHECK(msg.find("more Atoms lines than the 1 atoms declared at line 3") != std::string::npos);
  }
  SUBCASE("atoms declared but no Atoms section") {
    const std::string msg = error_of(dir.write("nosec.lmp", header("2") + "Masses\n\n1 1\n"));
    CHECK(msg.find("nosec.lmp, line 3") != std::string::npos);
    CHECK(msg.find("no Atoms section") != std::string::npos);
  }
  SUBCASE("other atom style") {
    const std::string msg = error_of(dir.write("style.lmp", header("2") + "Atoms # atomic\n\n1 1 1 1 1\n2 1 3 3 3\n"));
    CHECK(msg.find("style.lmp, line 9") != std::string::npos);
    CHECK(msg.find("atom_style sphere") != std::string::npos);
  }
  SUBCASE("Velocities line for an unknown id") {
    const std::string msg =
        error_of(dir.write("vel.lmp", header("2") + good_atoms + "\nVelocities\n\n1 0 0 0 0 0 0\n8 0 0 0 0 0 0\n"));
    CHECK(msg.find("vel.lmp, line 17") != std::string::npos);
    CHECK(msg.find("atom id 8") != std::string::npos);
  }
  SUBCASE("Velocities: wrong columns, repeated id, missing atoms, before Atoms") {
    const std::string cols =
        error_of(dir.write("vcols.lmp", header("2") + good_atoms + "\nVelocities\n\n1 0 0 0\n2 0 0 0 0 0 0\n"));
    CHECK(cols.find("vcols.lmp, line 16") != std::string::npos);
    CHECK(cols.find("expected 7") != std::string::npos);
    const std::string twice =
        error_of(dir.write("vtwice.lmp", header("2") + good_atoms + "\nVelocities\n\n1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n"));
    CHECK(twice.find("vtwice.lmp, line 17") != std::string::npos);
    CHECK(twice.find("first at line 16") != std::string::npos);
    const std::string missing =
        error_of(dir.write("vmiss.lmp", header("2") + good_atoms + "\nVelocities\n\n2 0 0 0 0 0 0\n"));
    CHECK(missing.find("vmiss.lmp, line 14") != std::string::npos);
    CHECK(missing.find("none for atom id 1") != std::string::npos);
    const std::string early =
        error_of(dir.write("vearly.lmp", header("2") + "Velocities\n\n1 0 0 0 0 0 0\n2 0 0 0 0 0 0\n\n" + good_atoms));
    CHECK(early.find("vearly.lmp, line 9") != std::string::npos);
  }
  SUBCASE("frozen types must be positive; a type no atom has is fine") {
    const std::string file = dir.write("frozen.lmp", header("2") + good_atoms);
    const std::string msg = error_of(file, {1, 0});
    CHECK(msg.find("frozen.lmp") != std::string::npos);
    CHECK(msg.find("frozen_types entry 0") != std::string::npos);
    const LammpsData data = read_lammps_data(file, {7});
    CHECK(data.grains.mobile_count() == 2);
  }
  SUBCASE("unknown sections are skipped") {
    const std::string file = dir.write("skip.lmp", header("2", "3 bonds\n1 bond types\n4 extra bond per atom\n") +
                                                       "Pair Coeffs # gran\n\n1 1.0\n2 1.0\n\n"
                                                       "Bond Coeffs\n\n1 1.0\n\n" + good_atoms +
                                                       "\nSomeFixSection\n\n1 2 3\n\nBonds\n\n1 1 1 2\n");
    CHECK(read_lammps_data(file, {}).grains.size() == 2);
  }
  SUBCASE("unwritable output") {
    try {
      write_lammps_data((dir.path / "no_such_dir" / "out.lmp").string(), GrainStore{}, plugflow::Box{}, 0, 1);
      FAIL_CHECK("no InputError");
    } catch (const InputError& e) {
      CHECK(std::string(e.what()).find("out.lmp") != std::string::npos);
    }
  }
}

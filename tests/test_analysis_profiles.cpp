// plugflow-analyze profiles: the streaming dump reader and the height
// profiles (phi, v, gdot, T, coordination, stress, momentum balance, block
// errors) on synthetic dumps with known answers, and bad input.
#include <doctest/doctest.h>

#include "cli_runner.hpp"
#include <hdf5.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "analysis/block_average.hpp"
#include "analysis/dump_reader.hpp"
#include "analysis/profiles.hpp"
#include "engine/simulation.hpp"
#include "io/h5md_writer.hpp"
#include "io/input_error.hpp"

namespace fs = std::filesystem;
using plugflow::Box;
using plugflow::GrainStore;
using plugflow::H5mdWriter;
using plugflow::InputError;
using plugflow::Observables;
namespace an = plugflow::analysis;

namespace {

constexpr double kPi = std::numbers::pi;

using plugflow::testing::ScratchDir;

void write_scene(const fs::path& dir, double angle_deg) {
  std::ofstream(dir / "scene.toml") << "[pile]\ncount = 100\n[gravity]\nangle_deg = " << angle_deg << "\ng = 1.0\n";
}

// Shuffles the grain order (the dump re-sorts grains between frames).
void shuffle(GrainStore& g, std::vector<double>& virial, std::mt19937& rng) {
  std::vector<std::size_t> order(g.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<double> v(virial.size());
  for (std::size_t k = 0; k < order.size(); ++k)
    for (int c = 0; c < 9; ++c) v[9 * k + c] = virial[9 * order[k] + c];
  g.permute(order);
  virial = v;
}

// Simple-cubic lattice, spacing 1, nx x ny x 10 mobile grains at
// z = k + 0.5 (k = 0..9) plus a frozen layer at z = -0.5; 10 frames at
// t = 0..9, tilted (angle_deg 22) from t = 3. In the tilted frames:
// v = (0.1 z, 0, 0) + a (s1, s2, s3) with signs s that cancel in every
// layer, virial chosen so that stress = weight of the grains above, plus
// a yy part that varies from frame to frame (block errors).
constexpr int kNx = 6, kNy = 4, kLayers = 10, kFrames = 10, kTilt = 3;
constexpr double kA = 0.05, kTheta = 22.0;

double yy_of_frame(int f) { return 0.1 * f * f; }

void write_lattice_dump(const fs::path& dir) {
  write_scene(dir, kTheta);
  const double th = kTheta * kPi / 180.0;
  Box box{static_cast<double>(kNx), static_cast<double>(kNy)};
  GrainStore g;
  std::int64_t id = 1;
  for (int k = -1; k < kLayers; ++k)
    for (int j = 0; j < kNy; ++j)
      for (int i = 0; i < kNx; ++i) g.add(id++, i + 0.5, j + 0.5, k + 0.5, 0.5, 1.0, k < 0);
  H5mdWriter w((dir / "dump.h5").string(), box, g.size());
  std::mt19937 rng(7);
  for (int f = 0; f < kFrames; ++f) {
    const bool tilted = f >= kTilt;
    std::vector<double> virial(9 * g.size(), 0.0);
    for (std::size_t n = 0; n < g.size(); ++n) {
      if (g.frozen[n]) continue;
      const int i = static_cast<int>(std::floor(g.x[n])), j = static_cast<int>(std::floor(g.y[n]));
      const int k = static_cast<int>(std::floor(g.z[n]));
      const double flip = (f % 2) ? -1.0 : 1.0;
      const double s1 = ((i + j) % 2 ? -1.0 : 1.0) * flip, s2 = (i % 2 ? -1.0 : 1.0) * flip,
                   s3 = (j % 2 ? -1.0 : 1.0) * flip;
      g.vx[n] = tilted ? 0.1 * g.z[n] + kA * s1 : 0.0;
      g.vy[n] = tilted ? kA * s2 : 0.0;
      g.vz[n] = tilted ? kA * s3 : 0.0;
      const double above = kLayers - k - 0.5;  // weight per area above the layer centre / (rho_p g phi)
      double* v = &virial[9 * n];
      v[0] = 1.0;                                      // xx
      v[4] = yy_of_frame(f);                           // yy
      v[8] = std::cos(th) * above - kA * kA;           // zz: szz = kin + con = balance
      v[2] = -std::sin(th) * above + 0.1;              // xz
      v[6] = -std::sin(th) * above - 0.1;              // zx: symmetrised xz = -sin(th) above
      v[1] = 0.3;                                      // xy
      v[3] = 0.1;                                      // yx: symmetrised 0.2
    }
    shuffle(g, virial, rng);
    w.write_frame(100 * f, static_cast<double>(f), g, virial);
    Observables o;
    o.step = 100 * f;
    o.time = f;
    o.angle_deg = tilted ? kTheta : 0.0;
    w.write_observables(o);
  }
  w.close();
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

#ifdef PLUGFLOW_ANALYZE_BINARY
using Run = plugflow::testing::CommandResult;
Run run_analyze(const std::string& args, const ScratchDir&) { return plugflow::testing::run_analyze(args); }
#endif

}  // namespace

TEST_CASE("analysis profiles: sphere-slab volume is exact") {
  const double r = 0.5, v = 4.0 / 3.0 * kPi * r * r * r;
  CHECK(an::sphere_slab_volume(0.0, r, -1, 1) == doctest::Approx(v).epsilon(1e-14));
  CHECK(an::sphere_slab_volume(0.0, r, 0, 1) == doctest::Approx(v / 2).epsilon(1e-14));
  CHECK(an::sphere_slab_volume(0.0, r, 0.6, 1) == 0.0);
  // cap of height h: pi h^2 (3 r - h) / 3
  for (double h : {0.05, 0.25, 0.7}) {
    CHECK(an::sphere_slab_volume(0.0, r, r - h, 5) == doctest::Approx(kPi * h * h * (3 * r - h) / 3).epsilon(1e-13));
    CHECK(an::sphere_slab_volume(0.0, r, -5, -r + h) == doctest::Approx(kPi * h * h * (3 * r - h) / 3).epsilon(1e-13));
  }
  // slabs of a partition add up to the sphere
  double sum = 0;
  for (int k = -10; k < 10; ++k) sum += an::sphere_slab_volume(0.123, r, 0.07 * k, 0.07 * (k + 1));
  CHECK(sum == doctest::Approx(v).epsilon(1e-13));
}

TEST_CASE("analysis profiles: block averaging") {
  CHECK(an::block_count(0, 5) == 0);
  CHECK(an::block_count(3, 5) == 3);
  CHECK(an::block_count(100, 5) == 5);
  std::vector<std::size_t> sizes(5, 0);
  for (std::size_t i = 0; i < 7; ++i) ++sizes[an::block_of(i, 7, 5)];
  for (std::size_t s : sizes) CHECK((s == 1 || s == 2));
  const an::BlockStats s = an::block_average({1, 2, 3, 4}, 2);  // block means 1.5, 3.5
  CHECK(s.mean == doctest::Approx(2.5));
  CHECK(s.error == doctest::Approx(std::sqrt(2.0) / std::sqrt(2.0)));
  CHECK(std::isnan(an::block_error({1.0})));
}

TEST_CASE("analysis profiles: dump reader streams frames and observables") {
  ScratchDir s;
  write_lattice_dump(s.path);
  const an::DumpReader d(s.str());
  CHECK(d.n_grains() == static_cast<std::size_t>(kNx * kNy * (kLayers + 1)));
  CHECK(d.lx() == 6.0);
  CHECK(d.ly() == 4.0);
  CHECK(d.box().lx == 6.0);
  REQUIRE(d.frames() == static_cast<std::size_t>(kFrames));
  CHECK(d.steps()[4] == 400);
  CHECK(d.times()[4] == 4.0);
  an::Frame fr;
  d.read_frame(5, fr);
  CHECK(fr.step == 500);
  CHECK(fr.position.size() == 3 * d.n_grains());
  CHECK(fr.virial.size() == 9 * d.n_grains());
  std::size_t frozen = 0;
  for (auto f : fr.frozen) frozen += f;
  CHECK(frozen == static_cast<std::size_t>(kNx * kNy));
  std::vector<std::int64_t> ids = fr.id;
  std::sort(ids.begin(), ids.end());
  CHECK(ids.front() == 1);
  CHECK(ids.back() == static_cast<std::int64_t>(d.n_grains()));
  CHECK_THROWS_AS(d.read_frame(kFrames, fr), InputError);
  const an::ObservableSeries a = d.observable("angle_deg");
  REQUIRE(a.values.size() == static_cast<std::size_t>(kFrames));
  CHECK(a.values[2] == 0.0);
  CHECK(a.values[3] == kTheta);
  CHECK(a.times[3] == 3.0);
  CHECK(d.has_observable("kinetic_translational"));
  CHECK_THROWS_AS(d.observable("no_such_field"), InputError);
}

TEST_CASE("analysis profiles: lattice gives phi, velocity, shear rate, temperature and stress") {
  ScratchDir s;
  write_lattice_dump(s.path);
  const an::DumpReader d(s.str());
  an::ProfileOptions o;
  o.angle_deg = kTheta;
  const an::Profiles p = an::compute_profiles(d, o);
  // default window: from the tilt (t = 3) to the end
  CHECK(p.frames == static_cast<std::size_t>(kFrames - kTilt));
  CHECK(p.from == 3.0);
  CHECK(p.first_step == 300);
  CHECK(p.blocks == 5);
  REQUIRE(p.slabs() == static_cast<std::size_t>(kLayers));
  const double th = kTheta * kPi / 180.0;
  for (std::size_t k = 0; k < p.slabs(); ++k) {
    CAPTURE(k);
    const double z = k + 0.5;
    CHECK(p.column("z")[k] == doctest::Approx(z));
    CHECK(p.column("phi")[k] == doctest::Approx(kPi / 6).epsilon(1e-12));
    CHECK(p.column("phi_err")[k] == doctest::Approx(0.0));
    CHECK(p.column("vx")[k] == doctest::Approx(0.1 * z).epsilon(1e-12));
    CHECK(p.column("vy")[k] == doctest::Approx(0.0));
    CHECK(p.column("gdot")[k] == doctest::Approx(0.1).epsilon(1e-10));
    CHECK(p.column("T")[k] == doctest::Approx(kA * kA).epsilon(1e-10));
    CHECK(p.column("grains")[k] == doctest::Approx(kNx * kNy));
    // lattice at spacing 1: neighbours touch, none overlap
    CHECK(p.column("coordination")[k] == doctest::Approx(0.0));
    // stress = (virial + kinetic) / V; V = 24 per slab and frame, 24 grains
    CHECK(p.column("sxx")[k] == doctest::Approx(1.0 + kA * kA));
    CHECK(p.column("sxy")[k] == doctest::Approx(-0.2));  // shear components: -P_ab
    CHECK(p.column("szz_kin")[k] == doctest::Approx(kA * kA));
    CHECK(p.column("sxz_kin")[k] == doctest::Approx(0.0));
    const double above = kLayers - z;
    CHECK(p.column("szz_con")[k] == doctest::Approx(std::cos(th) * above - kA * kA));
    CHECK(p.column("szz")[k] == doctest::Approx(std::cos(th) * above));
    CHECK(p.column("sxz")[k] == doctest::Approx(std::sin(th) * above));
    CHECK(p.column("balance_zz")[k] == doctest::Approx(std::cos(th) * above));
    CHECK(p.column("balance_xz")[k] == doctest::Approx(std::sin(th) * above));
  }
  CHECK(p.residual_xz == doctest::Approx(0.0));
  CHECK(p.residual_zz == doctest::Approx(0.0));
  CHECK(p.residual_slabs == static_cast<std::size_t>(kLayers - 1));
  // syy varies by frame: mean over the window and block error of block means
  std::vector<double> frames;
  for (int f = kTilt; f < kFrames; ++f) frames.push_back(yy_of_frame(f));
  const std::size_t n = frames.size(), B = 5;
  std::vector<double> sum(B, 0), cnt(B, 0);
  double mean = 0;
  for (std::size_t i = 0; i < n; ++i) {
    sum[i * B / n] += frames[i];
    cnt[i * B / n] += 1;
    mean += frames[i] / n;
  }
  double bm = 0;
  for (std::size_t b = 0; b < B; ++b) bm += sum[b] / cnt[b] / B;
  double ss = 0;
  for (std::size_t b = 0; b < B; ++b) ss += (sum[b] / cnt[b] - bm) * (sum[b] / cnt[b] - bm);
  const double err = std::sqrt(ss / (B - 1)) / std::sqrt(double(B));
  CHECK(p.column("syy")[4] == doctest::Approx(mean + kA * kA));
  CHECK(p.column("syy_err")[4] == doctest::Approx(err));

  SUBCASE("explicit window, half-d bins, fewer frames than blocks") {
    o.from = 4.5;
    o.to = 6.0;
    o.bin = 0.5;
    const an::Profiles q = an::compute_profiles(d, o);
    CHECK(q.frames == 2);
    CHECK(q.blocks == 2);
    REQUIRE(q.slabs() == 2 * static_cast<std::size_t>(kLayers));
    for (std::size_t k = 0; k < q.slabs(); ++k) {
      CAPTURE(k);
      CHECK(q.column("phi")[k] == doctest::Approx(kPi / 6).epsilon(1e-12));  // half a sphere per grain
      if (k % 2 == 1) {  // the slabs holding the centres
        CHECK(q.column("vx")[k] == doctest::Approx(0.1 * q.column("z")[k] - 0.1 * 0.25));
      } else {
        CHECK(std::isnan(q.column("vx")[k]));
      }
    }
    CHECK(q.column("gdot")[9] == doctest::Approx(0.1).epsilon(1e-10));
  }
  SUBCASE("all frames from t = 0 include the untilted ones") {
    o.from = 0.0;
    const an::Profiles q = an::compute_profiles(d, o);
    CHECK(q.frames == static_cast<std::size_t>(kFrames));
    CHECK(q.column("vx")[5] == doctest::Approx(0.1 * 5.5 * 7 / 10));
  }
}

TEST_CASE("analysis profiles: squeezed lattice has coordination 6 in the bulk") {
  ScratchDir s;
  write_scene(s.path, 0.0);
  const double a = 0.95;  // spacing < diameter: the 6 nearest neighbours overlap
  const int nx = 4, ny = 3, layers = 8;
  Box box{nx * a, ny * a};  // ny = 3 gives 2 cells across y: periodic neighbour cells coincide
  GrainStore g;
  std::int64_t id = 1;
  for (int k = -1; k < layers; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) g.add(id++, (i + 0.5) * a, (j + 0.5) * a, 0.5 + k * a, 0.5, 1.0, k < 0);
  {
    H5mdWriter w((s.path / "dump.h5").string(), box, g.size());
    const std::vector<double> virial(9 * g.size(), 0.0);
    for (int f = 0; f < 3; ++f) w.write_frame(f, f, g, virial);
    w.close();
  }
  const an::DumpReader d(s.str());
  an::ProfileOptions o;
  o.bin = a;
  const an::Profiles p = an::compute_profiles(d, o);
  CHECK(p.frames == 3);  // no angle_deg > 0: all frames
  REQUIRE(p.slabs() >= static_cast<std::size_t>(layers));
  for (int k = 0; k < layers; ++k) {
    CAPTURE(k);
    // bottom layer: 5 mobile + 1 frozen neighbour; top layer: 5
    CHECK(p.column("coordination")[k] == doctest::Approx(k == layers - 1 ? 5.0 : 6.0));
    if (k > 0 && k < layers - 1) CHECK(p.column("phi")[k] == doctest::Approx(kPi / 6 / (a * a * a)).epsilon(1e-12));
  }
}

TEST_CASE("analysis profiles: bad input is an InputError, exit status 2") {
  ScratchDir s;
  CHECK_THROWS_WITH_AS(an::DumpReader(s.str()), doctest::Contains("dump.h5"), InputError);
  std::ofstream(s.path / "dump.h5") << "not hdf5";
  CHECK_THROWS_WITH_AS(an::DumpReader(s.str()), doctest::Contains("not an HDF5 file"), InputError);
  fs::remove(s.path / "dump.h5");

  write_lattice_dump(s.path);
  {
    const an::DumpReader d(s.str());
    an::ProfileOptions o;
    o.from = 100.0;
    CHECK_THROWS_WITH_AS(an::compute_profiles(d, o), doctest::Contains("no frames in the window"), InputError);
    o.from.reset();
    o.bin = -1.0;
    CHECK_THROWS_AS(an::compute_profiles(d, o), InputError);
  }
#ifdef PLUGFLOW_ANALYZE_BINARY
  {
    const std::string dir = s.str();
    // By default profiles want the steady window; this dump is too short to be steady.
    Run r = run_analyze("profiles " + dir, s);
    CHECK(r.status == 2);
    CHECK(r.stderr_text.find("never reached steady state") != std::string::npos);
    CHECK(r.stderr_text.find("--unsteady") != std::string::npos);
    r = run_analyze("profiles " + dir + " --unsteady", s);
    CHECK(r.status == 0);
    const std::string csv = slurp(s.path / "analysis" / "profiles.csv");
    CHECK(csv.rfind("# window [3, 9] tau", 0) == 0);
    CHECK(csv.find("frames used: 7") != std::string::npos);
    CHECK(csv.find("\nz,phi,phi_err,vx,vx_err,vy,vy_err,vz,vz_err,gdot,gdot_err,T,T_err,coordination,") !=
          std::string::npos);
    r = run_analyze("profiles " + dir + " --json --bin 2 --unsteady", s);
    CHECK(r.status == 0);
    const nlohmann::json j = nlohmann::json::parse(r.stdout_text);
    CHECK(j["frames"] == 7);
    CHECK(j["bin"] == 2.0);
    CHECK(j["columns"]["phi"].size() == 5);
    CHECK(j["columns"]["phi"][2].get<double>() == doctest::Approx(kPi / 6));
    CHECK(j["momentum_balance"]["residual_zz"].is_number());
    for (const char* c : {"z", "phi", "vx", "vy", "vz", "gdot", "T", "coordination", "sxx", "syy", "szz", "sxy",
                          "sxz", "syz"}) {
      CAPTURE(c);
      CHECK(j["columns"].contains(c));
      if (std::string(c) != "z") CHECK(j["columns"].contains(std::string(c) + "_err"));
    }
    r = run_analyze("profiles " + dir + " --from 50", s);
    CHECK(r.status == 2);
    CHECK(r.stderr_text.find("no frames in the window") != std::string::npos);
    CHECK(r.stderr_text.find("dump.h5") != std::string::npos);
  }
#endif
#ifdef PLUGFLOW_ANALYZE_BINARY
  // a dump whose writer is still running (SWMR read, another process)
  {
    ScratchDir live;
    write_scene(live.path, 0.0);
    GrainStore g;
    for (int i = 0; i < 4; ++i) g.add(i + 1, i + 0.5, 0.5, 0.5, 0.5, 1.0, false);
    H5mdWriter w((live.path / "dump.h5").string(), Box{4.0, 1.0}, g.size());
    const std::vector<double> virial(9 * g.size(), 0.0);
    w.write_frame(0, 0.0, g, virial);
    w.write_frame(10, 1.0, g, virial);
    w.flush();
    const Run r = run_analyze("profiles " + live.str() + " --json --unsteady", s);
    CHECK(r.status == 0);
    CAPTURE(r.stderr_text);
    if (r.status == 0) CHECK(nlohmann::json::parse(r.stdout_text)["frames"] == 2);
  }
#endif
  // a dump without the virial
  {
    const std::string file = (s.path / "dump.h5").string();
    const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    REQUIRE(f >= 0);
    REQUIRE(H5Ldelete(f, "/particles/grains/virial", H5P_DEFAULT) >= 0);
    H5Fclose(f);
    CHECK_THROWS_WITH_AS(an::DumpReader(s.str()), doctest::Contains("dump.h5 has no /particles/grains/virial"),
                         InputError);
  }
#ifdef PLUGFLOW_ANALYZE_BINARY
  {
    Run r = run_analyze("profiles " + s.str(), s);
    CHECK(r.status == 2);
    CHECK(r.stderr_text.find("/particles/grains/virial") != std::string::npos);
    fs::remove(s.path / "dump.h5");
    r = run_analyze("profiles " + s.str(), s);
    CHECK(r.status == 2);
    CHECK(r.stderr_text.find("dump.h5: no such file") != std::string::npos);
    fs::remove(s.path / "scene.toml");
    r = run_analyze("profiles " + s.str(), s);
    CHECK(r.status == 2);
    CHECK(r.stderr_text.find("scene.toml") != std::string::npos);
  }
#endif
}

// The stress of plugflow-analyze profiles (paper eq. 7, SPEC 4) on lattices
// with a stress known on paper: the engine evaluates the forces of a
// compressed (or stretched, or sheared) lattice once, the per-grain virial
// goes into a dump as a run writes it, and compute_profiles must give back
// the lattice's stress, volume fraction and coordination slab by slab.
// A last case puts known velocities on the lattice for the kinetic part
// and the granular temperature.
//
// The lattice (simple cubic, or monoclinic when sheared): nx x ny grains per
// layer, spacings ax, ay in the periodic x, y; layers k = 0..L-1 of mobile
// grains at z = (k + 1/2) c, shifted by k s along x, on one frozen layer at
// z = -c/2 (the box is open in z). Slabs of thickness c hold one layer each.
// Per grain, W = sum_j r_ij (x) F_ij / 2 over its neighbours; with a bond of
// length b and repulsive force f(b) along it, the two x neighbours give
// W_xx = 2 * ax f_x / 2 = ax f_x, likewise W_yy = ay f_y, and the two z
// neighbours at +-(s, 0, c) give W = (f_z / b_z) [[s^2, ., s c], ., [s c, ., c^2]].
// A slab holds nx ny grains in the volume nx ny ax ay c, so
//   P = W / (ax ay c):  for simple cubic (s = 0, ax = ay = c = a) with one
//   force f: P_aa = a f / a^3 = f / a^2, off-diagonals 0.
// The bottom mobile layer has the same W (its frozen neighbour gives it the
// same half bond as a mobile one would), the top layer has one z bond
// only: P_zz and P_xz there are half the bulk values.
//
// Tolerances: the setups are exact up to the round-off of positions (~1e-16)
// against overlaps of ~1e-2 and sums over ~10^2 grains, so measured values
// must agree to 1e-10 relative; values that are zero on paper to 1e-10 of
// the diagonal stress.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "analysis/dump_reader.hpp"
#include "analysis/profiles.hpp"
#include "cli_runner.hpp"
#include "engine/simulation.hpp"
#include "io/h5md_writer.hpp"
#include "sim_fixtures.hpp"

namespace an = plugflow::analysis;
using plugflow::H5mdWriter;
using plugflow::Simulation;

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kRel = 1e-10;  // see the file comment

struct Lattice {
  int nx = 5, ny = 5, layers = 8;
  double ax = 0.995, ay = 0.995, c = 0.995;  // spacings, d
  double s = 0.0;                            // x shift per layer, d (shear)
  double cohesion_A = 0.0, ell = 0.01;       // Gaussian well (SPEC 3)
};

// Force along a bond of length b (positive: repulsive), SPEC 3 with v = 0
// and no tangential history: kn delta + 2 A delta / ell^2 exp(-delta^2 / ell^2).
double bond_force(const Lattice& l, double kn, double b) {
  const double delta = 1.0 - b;
  double f = delta > 0.0 ? kn * delta : 0.0;
  if (l.cohesion_A > 0.0 && delta > -l.ell)
    f += 2.0 * l.cohesion_A * delta / (l.ell * l.ell) * std::exp(-delta * delta / (l.ell * l.ell));
  return f;
}

// Builds the lattice in the engine, evaluates the forces once (setup(): the
// evaluation before the first step, grains at rest) and returns it; the
// per-grain virial of that evaluation is setup_virial(sim).
Simulation lattice_simulation(const Lattice& l) {
  Simulation sim = plugflow::testing::empty_simulation(l.nx * l.ax, l.ny * l.ay);  // gravity off
  sim.params.cohesion_A = l.cohesion_A;
  sim.params.cohesion_ell = l.ell;
  std::int64_t id = 1;
  for (int k = -1; k < l.layers; ++k)
    for (int j = 0; j < l.ny; ++j)
      for (int i = 0; i < l.nx; ++i)
        plugflow::testing::add_grain(sim, id++, (i + 0.5) * l.ax + k * l.s, (j + 0.5) * l.ay, (k + 0.5) * l.c, 0, 0,
                                     0, k < 0);
  sim.setup();
  return sim;
}

// setup()'s per-grain virial, for every grain (as the step-0 frame asks for it, in one piece).
std::vector<double> setup_virial(Simulation& sim) {
  std::vector<double> v;
  sim.initial_virial(0, sim.grains.size(), v);
  REQUIRE(v.size() == 9 * sim.grains.size());
  return v;
}

// Writes `frames` frames of the simulation's grains with its setup virial.
void write_dump(const std::filesystem::path& dir, Simulation& sim, int frames = 1) {
  H5mdWriter w((dir / "dump.h5").string(), sim.box, sim.grains.size());
  const std::vector<double> virial = setup_virial(sim);
  for (int f = 0; f < frames; ++f) w.write_frame(f, f, sim.grains, virial);
  w.close();
}

an::Profiles lattice_profiles(const std::filesystem::path& dir, const Lattice& l) {
  const an::DumpReader d(dir.string());
  an::ProfileOptions o;
  o.bin = l.c;  // one layer per slab
  const an::Profiles p = an::compute_profiles(d, o);
  // layers 0..L-1, then (if grains stick out of their slab, c < 1) the slab
  // holding the tops of the highest layer
  REQUIRE(p.slabs() == static_cast<std::size_t>(l.layers + (l.c < 1.0 ? 1 : 0)));
  return p;
}

// Volume of a grain (radius 1/2) sticking out of its slab of thickness c on
// one side: a cap of height (1 - c) / 2, none if c >= 1.
double cap(const Lattice& l) {
  const double h = std::max(0.0, 0.5 - 0.5 * l.c);
  return kPi * h * h * (1.5 - h) / 3.0;
}

// Checks every slab of a lattice's profile against the analytic stress.
void check_lattice_stress(const an::Profiles& p, const Lattice& l, double kn) {
  const double fx = bond_force(l, kn, l.ax), fy = bond_force(l, kn, l.ay);
  const double bz = std::hypot(l.s, l.c), fz = bond_force(l, kn, bz);
  const double cell = l.ax * l.ay * l.c;  // volume per grain
  // bulk pressure tensor P (compression positive)
  const double pxx = (l.ax * fx + fz * l.s * l.s / bz) / cell, pyy = l.ay * fy / cell;
  const double pzz = fz * l.c * l.c / bz / cell, pxz = fz * l.s * l.c / bz / cell;
  const double scale = std::max({std::abs(pxx), std::abs(pyy), std::abs(pzz)});
  const bool touching = std::max({1.0 - l.ax, 1.0 - l.ay, 1.0 - bz}) > 0.0;
  for (int k = 0; k < l.layers; ++k) {
    CAPTURE(k);
    const bool top = k == l.layers - 1;
    const double zbond = top ? 0.5 : 1.0;  // the top layer has one z neighbour
    // top: own volume less two caps, plus the cap of the layer below (radius 1/2, caps of height (1 - c)/2)
    const double vol = top ? kPi / 6 - cap(l) : kPi / 6;
    CHECK(p.column("z")[k] == doctest::Approx((k + 0.5) * l.c).epsilon(kRel));
    CHECK(p.column("grains")[k] == doctest::Approx(l.nx * l.ny));
    CHECK(p.column("phi")[k] == doctest::Approx(vol / cell).epsilon(kRel));
    // overlapping neighbours: 4 in the layer (if ax, ay < 1) and 2 (1 on top) across
    const double coord = 2.0 * (l.ax < 1.0) + 2.0 * (l.ay < 1.0) + (bz < 1.0) * (top ? 1.0 : 2.0);
    CHECK(p.column("coordination")[k] == doctest::Approx(coord));
    // the x bond contributes to xx, the z bond to xx, zz and xz
    const double sxx = (l.ax * fx + zbond * fz * l.s * l.s / bz) / cell;
    CHECK(p.column("sxx")[k] == doctest::Approx(sxx).epsilon(kRel));
    CHECK(p.column("syy")[k] == doctest::Approx(pyy).epsilon(kRel));
    CHECK(p.column("szz")[k] == doctest::Approx(zbond * pzz).epsilon(kRel));
    CHECK(p.column("szz_con")[k] == doctest::Approx(zbond * pzz).epsilon(kRel));
    // shear components are reported as -P_ab (profiles.hpp)
    CHECK(p.column("sxz")[k] == doctest::Approx(-zbond * pxz).scale(scale).epsilon(kRel));
    CHECK(p.column("sxz_con")[k] == doctest::Approx(-zbond * pxz).scale(scale).epsilon(kRel));
    CHECK(std::abs(p.column("sxy")[k]) < kRel * scale);
    CHECK(std::abs(p.column("syz")[k]) < kRel * scale);
    // grains at rest: no kinetic part, no temperature
    CHECK(p.column("szz_kin")[k] == 0.0);
    CHECK(p.column("sxz_kin")[k] == 0.0);
    CHECK(p.column("T")[k] == 0.0);
    // one frame: no block errors
    CHECK(std::isnan(p.column("szz_err")[k]));
  }
  if (l.c < 1.0) {  // the slab above the lattice holds the top caps and no centre
    const std::size_t above = static_cast<std::size_t>(l.layers);
    CHECK(p.column("phi")[above] == doctest::Approx(cap(l) / cell).epsilon(kRel));
    CHECK(p.column("grains")[above] == 0.0);
    CHECK(p.column("szz")[above] == 0.0);
  }
  CHECK(touching == (p.column("coordination")[0] > 0));
}

}  // namespace

TEST_CASE("analysis stress: compressed simple-cubic lattice, sigma_aa = kn delta / a^2") {
  plugflow::testing::ScratchDir dir;
  Lattice l;  // a = 0.995: delta = 0.005, f = kn delta = 1000 m g
  Simulation sim = lattice_simulation(l);
  const double kn = sim.params.kn;
  // the engine's own check of what it was given: every mobile grain holds W_aa = a f
  const double f = kn * (1.0 - l.ax);
  const std::vector<double> virial = setup_virial(sim);
  for (std::size_t i = 0; i < sim.grains.size(); ++i) {
    if (sim.grains.frozen[i]) continue;
    const bool top = sim.grains.z[i] > (l.layers - 1) * l.c;
    CHECK(virial[9 * i + 0] == doctest::Approx(l.ax * f).epsilon(kRel));
    CHECK(virial[9 * i + 8] == doctest::Approx((top ? 0.5 : 1.0) * l.c * f).epsilon(kRel));
  }
  write_dump(dir.path, sim);
  const an::Profiles p = lattice_profiles(dir.path, l);
  check_lattice_stress(p, l, kn);
  // the numbers on paper, written out once: sigma = f / a^2, phi = (pi/6) / a^3
  CHECK(p.column("szz")[3] == doctest::Approx(1000.0 / (0.995 * 0.995)).epsilon(kRel));
  CHECK(p.column("sxx")[3] == doctest::Approx(p.column("szz")[3]).epsilon(kRel));
  CHECK(p.column("phi")[3] == doctest::Approx(kPi / 6 / std::pow(0.995, 3)).epsilon(kRel));
  CHECK(p.column("coordination")[3] == 6.0);
}

TEST_CASE("analysis stress: cohesive lattice adds the Gaussian well force to the Hooke force") {
  plugflow::testing::ScratchDir dir;
  SUBCASE("compressed: f = kn delta + 2 A delta / ell^2 exp(-delta^2 / ell^2)") {
    Lattice l;
    l.cohesion_A = 1.0;  // delta / ell = 0.5: the well adds 77.9 to kn delta = 1000, 7.8 %
    Simulation sim = lattice_simulation(l);
    write_dump(dir.path, sim);
    const an::Profiles p = lattice_profiles(dir.path, l);
    check_lattice_stress(p, l, sim.params.kn);
    const double f = 2e5 * 0.005 + 2.0 * 0.005 / 1e-4 * std::exp(-0.25);
    CHECK(p.column("szz")[3] == doctest::Approx(f / (0.995 * 0.995)).epsilon(kRel));
  }
  SUBCASE("stretched inside the well: tension, no contacts") {
    Lattice l;
    l.ax = l.ay = l.c = 1.004;  // delta = -0.004 > -ell: attractive, f = -68.2 m g
    l.cohesion_A = 1.0;
    Simulation sim = lattice_simulation(l);
    write_dump(dir.path, sim);
    const an::Profiles p = lattice_profiles(dir.path, l);
    check_lattice_stress(p, l, sim.params.kn);
    const double f = 2.0 * -0.004 / 1e-4 * std::exp(-0.16);
    CHECK(p.column("szz")[3] == doctest::Approx(f / (1.004 * 1.004)).epsilon(kRel));
    CHECK(p.column("szz")[3] < 0.0);  // compression positive: tension is negative
    CHECK(p.column("coordination")[3] == 0.0);
  }
}

TEST_CASE("analysis stress: sheared anisotropic lattice, every component and the sign of sxz") {
  // Spacings differ along x, y, z and each layer is shifted downhill (+x)
  // by s over the one below: the z bonds lean, (s, 0, c), so P_xz =
  // f_z s / (b ax ay) > 0, and sxz = -P_xz < 0. Bonds other than the six
  // nearest are longer than 1.28 d: no other contacts.
  plugflow::testing::ScratchDir dir;
  Lattice l;
  l.ax = 0.99;
  l.ay = 0.996;
  l.c = 0.97;
  l.s = 0.15;  // z bond 0.9815 long: delta = 0.0185
  Simulation sim = lattice_simulation(l);
  write_dump(dir.path, sim);
  const an::Profiles p = lattice_profiles(dir.path, l);
  check_lattice_stress(p, l, sim.params.kn);
  const double b = std::hypot(0.15, 0.97), fz = 2e5 * (1.0 - b);
  CHECK(p.column("sxz")[3] == doctest::Approx(-fz * 0.15 / (b * 0.99 * 0.996)).epsilon(kRel));
  CHECK(p.column("sxz")[3] < 0.0);
  // the three normal components are all different: none taken for another
  CHECK(p.column("sxx")[3] != doctest::Approx(p.column("syy")[3]).epsilon(0.01));
  CHECK(p.column("syy")[3] != doctest::Approx(p.column("szz")[3]).epsilon(0.01));
}

TEST_CASE("analysis stress: kinetic part and temperature of a uniform flow with thermal velocities") {
  // The compressed lattice, four frames, each grain moving with a uniform
  // velocity U plus a Gaussian thermal velocity of std sigma_T per component
  // (a new draw each frame). Expected values computed here in two passes:
  // vbar = mean velocity of the slab over all frames, kinetic stress =
  // sum m (v - vbar)(v - vbar) / (slab volume * frames), T = <|v - vbar|^2> / 3.
  // The contact part stays the lattice's (velocities do not enter the dumped
  // virial, which is the one of the evaluation at rest).
  plugflow::testing::ScratchDir dir;
  Lattice l;
  l.nx = l.ny = 6;
  Simulation sim = lattice_simulation(l);
  const double U[3] = {0.7, -0.2, 0.1}, sigma_t = 0.05;
  const int frames = 4;
  std::mt19937_64 rng(99);
  std::normal_distribution<double> thermal(0.0, sigma_t);
  const std::size_t n = sim.grains.size(), slabs = l.layers;
  std::vector<std::vector<double>> v(frames, std::vector<double>(3 * n, 0.0));
  {
    const std::vector<double> virial = setup_virial(sim);
    H5mdWriter w((dir.path / "dump.h5").string(), sim.box, n);
    for (int f = 0; f < frames; ++f) {
      for (std::size_t i = 0; i < n; ++i) {
        if (sim.grains.frozen[i]) continue;
        for (int a = 0; a < 3; ++a) v[f][3 * i + a] = U[a] + thermal(rng);
        sim.grains.vx[i] = v[f][3 * i];
        sim.grains.vy[i] = v[f][3 * i + 1];
        sim.grains.vz[i] = v[f][3 * i + 2];
      }
      w.write_frame(f, f, sim.grains, virial);
    }
    w.close();
  }
  auto slab_of = [&](std::size_t i) { return static_cast<std::size_t>(std::floor(sim.grains.z[i] / l.c)); };
  std::vector<std::array<double, 3>> vbar(slabs, {0, 0, 0});
  std::vector<double> count(slabs, 0.0);
  for (int f = 0; f < frames; ++f)
    for (std::size_t i = 0; i < n; ++i)
      if (!sim.grains.frozen[i]) {
        count[slab_of(i)] += 1;
        for (int a = 0; a < 3; ++a) vbar[slab_of(i)][a] += v[f][3 * i + a];
      }
  for (std::size_t k = 0; k < slabs; ++k)
    for (int a = 0; a < 3; ++a) vbar[k][a] /= count[k];
  std::vector<std::array<double, 9>> kin(slabs);
  for (auto& q : kin) q.fill(0.0);
  for (int f = 0; f < frames; ++f)
    for (std::size_t i = 0; i < n; ++i)
      if (!sim.grains.frozen[i]) {
        const std::size_t k = slab_of(i);
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) kin[k][3 * a + b] += (v[f][3 * i + a] - vbar[k][a]) * (v[f][3 * i + b] - vbar[k][b]);
      }

  const an::Profiles p = lattice_profiles(dir.path, l);
  REQUIRE(p.frames == static_cast<std::size_t>(frames));
  const double vol = l.nx * l.ax * l.ny * l.ay * l.c * frames;  // slab volume times frames
  const double contact = 1000.0 / (l.c * l.c);                  // the lattice's f / a^2
  // The kinetic parts are ~1e-3 of the contact stress, so the totals are
  // checked to 1e-10 of the contact stress (its round-off) and the kinetic
  // columns on their own, to 1e-9 of themselves (one-pass sum m v v - M vbar
  // vbar against the two-pass sum here: cancellation of U^2 / sigma_T^2 ~ 200).
  const double kin_scale = sigma_t * sigma_t * count[0] / vol;
  for (std::size_t k = 0; k + 1 < slabs; ++k) {
    CAPTURE(k);
    for (int a = 0; a < 3; ++a) {
      const char* names[3] = {"vx", "vy", "vz"};
      CHECK(p.column(names[a])[k] == doctest::Approx(vbar[k][a]).epsilon(1e-12));
      // and vbar is U within 5 standard errors of 144 draws (sampling: fails with probability ~1e-6)
      CHECK(std::abs(p.column(names[a])[k] - U[a]) < 5.0 * sigma_t / std::sqrt(count[k]));
    }
    CHECK(p.column("szz_kin")[k] == doctest::Approx(kin[k][8] / vol).scale(kin_scale).epsilon(1e-9));
    CHECK(p.column("sxz_kin")[k] == doctest::Approx(-kin[k][2] / vol).scale(kin_scale).epsilon(1e-9));
    CHECK(p.column("szz_con")[k] == doctest::Approx(contact).epsilon(kRel));
    CHECK(p.column("szz")[k] == doctest::Approx(contact + kin[k][8] / vol).epsilon(kRel));
    CHECK(p.column("sxx")[k] == doctest::Approx(contact + kin[k][0] / vol).epsilon(kRel));
    CHECK(p.column("syy")[k] == doctest::Approx(contact + kin[k][4] / vol).epsilon(kRel));
    CHECK(p.column("sxy")[k] == doctest::Approx(-kin[k][1] / vol).scale(kin_scale).epsilon(1e-9));
    CHECK(p.column("sxz")[k] == doctest::Approx(-kin[k][2] / vol).scale(kin_scale).epsilon(1e-9));
    CHECK(p.column("syz")[k] == doctest::Approx(-kin[k][5] / vol).scale(kin_scale).epsilon(1e-9));
    const double T = (kin[k][0] + kin[k][4] + kin[k][8]) / (3.0 * count[k]);
    CHECK(p.column("T")[k] == doctest::Approx(T).epsilon(1e-9));
    // and T is sigma_T^2: 3 x 144 squared draws have a relative std of
    // sqrt(2 / 432) = 6.8 %; 5 of them: 34 %
    CHECK(std::abs(p.column("T")[k] / (sigma_t * sigma_t) - 1.0) < 0.34);
    // U must not leak into the temperature (it would be U^2/3 = 0.18, 70 sigma_T^2)
    CHECK(p.column("T")[k] < 2.0 * sigma_t * sigma_t);
  }
}

// Momentum balance on a real run (SPEC 4): `plugflow run` settles a small
// frictional pile (tests/data/analysis/resting_pile.toml: 600 grains, 6 x 6,
// mu = 0.8) and tilts it to 12 degrees, below its angle of repose, so that
// it comes to rest. In static equilibrium the stress across a horizontal
// plane carries the weight of the grains above it:
//   szz(z) = rho_p g cos(theta) int_z^top phi,  sxz(z) = rho_p g sin(theta) int_z^top phi,
// which `plugflow-analyze profiles` reports as balance_zz, balance_xz. The
// test checks the balance columns against phi, then the measured stress
// against them, slab by slab and integrated over the bulk, and finally that
// the same checks reject the stress with sxz of the wrong sign or with the
// contact virial doubled (the factor 1/2 of eq. 7 lost), so they can fail.
//
// Why slabs of 2 d (--bin 2): the pile is at rest, so every frame shows the
// same force network, and the per-grain virial (each grain holds half of each
// of its contacts at its centre) differs from the force across the slab's
// planes by the contacts that straddle them. That scatter is configurational:
// more frames do not average it out and the block errors (vibration of the
// resting contacts only, ~1 % of szz) do not see it. It falls as 1 / bin:
// with 1 d slabs three runs show up to 24 % of the local szz, with 2 d up to 9 %.
//
// Run time: the run is ~54000 steps of 650 grains, 7 to 10 s on one thread;
// the analysis well under a second.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <string>
#include <vector>

#include "analysis/dump_reader.hpp"
#include "cli_runner.hpp"

namespace fs = std::filesystem;
using plugflow::testing::CommandResult;
using plugflow::testing::run_analyze;
using plugflow::testing::run_plugflow;
using plugflow::testing::ScratchDir;

namespace {

constexpr double kTheta = 12.0 * std::numbers::pi / 180.0;
constexpr double kRhoP = 6.0 / std::numbers::pi;
constexpr double kBin = 2.0;

// Per slab: |s - balance| <= max(3 s_err, floor * balance_zz). The floors
// are the configurational scatter above, in units of the local normal stress
// because it comes from the contact forces, which are mostly vertical. Seen
// over three seeds (bases 21, 31, 41) at 12 degrees and two at 15: szz up to
// 8.9 % of balance_zz, sxz up to 3.2 %; bounds 15 % and 5 %. A sign error in
// sxz is off by 2 tan(12) = 42 % of balance_zz, a lost factor 1/2 by 100 %
// (szz) and 21 % (sxz).
constexpr double kFloorZZ = 0.15, kFloorXZ = 0.05;
// Integrated over the bulk slabs, the scatter of neighbouring slabs cancels
// (a contact straddling their common plane enters one as much as it is
// missing from the other), leaving the contacts across the two outer planes
// of the range; in units of the integrated balance_zz: seen up to 2.7 % (szz)
// and 0.8 % (sxz); bound 5 % (each outer plane's term is about a slab's
// scatter there, <= 9 % of its balance_zz, which is <= 30 % of the integral).
constexpr double kIntegral = 0.05;

struct Column {
  std::vector<double> v;
  double operator[](std::size_t k) const { return v[k]; }
};

Column column(const nlohmann::json& j, const std::string& name) {
  Column c;
  for (const auto& x : j["columns"][name]) c.v.push_back(x.is_null() ? NAN : x.get<double>());
  return c;
}

// The per-slab tolerance (a missing error bar counts as 0).
double tolerance(double err, double floor, double balance_zz) {
  return std::max(std::isfinite(err) ? 3.0 * err : 0.0, floor * balance_zz);
}

// Slabs that fail the per-slab check of `s` against `balance`.
std::size_t failing_slabs(const std::vector<std::size_t>& bulk, const std::vector<double>& s,
                          const std::vector<double>& s_err, double floor, const Column& balance,
                          const Column& balance_zz) {
  std::size_t bad = 0;
  for (std::size_t k : bulk)
    if (!(std::abs(s[k] - balance[k]) <= tolerance(s_err[k], floor, balance_zz[k]))) ++bad;
  return bad;
}

// sum (s - balance) / sum balance_zz over the bulk slabs.
double integral_deviation(const std::vector<std::size_t>& bulk, const std::vector<double>& s, const Column& balance,
                          const Column& balance_zz) {
  double num = 0, den = 0;
  for (std::size_t k : bulk) {
    num += s[k] - balance[k];
    den += balance_zz[k];
  }
  return num / den;
}

}  // namespace

TEST_CASE("analysis momentum: a pile at rest on a 12 degree incline carries the weight above it") {
  ScratchDir dir;
  const fs::path run = dir.path / "run";
  const auto start = std::chrono::steady_clock::now();
  const CommandResult r =
      run_plugflow("run " + std::string(PLUGFLOW_TEST_DATA) + "/analysis/resting_pile.toml -o " + run.string() +
                   " --threads 1");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  REQUIRE_MESSAGE(r.status == 0, r.output);
  MESSAGE("plugflow run: " << seconds << " s");

  // The window: the last 2 tau of the run, at least 5 tau after the tilt.
  double t_tilt = NAN, t_end = NAN;
  std::size_t above_base = 0, below_base = 0;  // mobile grains of the last frame by centre height
  {
    const plugflow::analysis::DumpReader dump(run.string());
    REQUIRE(dump.frames() > 10);
    t_end = dump.times().back();
    plugflow::analysis::Frame last;
    dump.read_frame(dump.frames() - 1, last);
    for (std::size_t i = 0; i < last.id.size(); ++i)
      if (!last.frozen[i]) ++(last.position[3 * i + 2] >= 0.0 ? above_base : below_base);
    REQUIRE(above_base + below_base == 600);
    const auto angle = dump.observable("angle_deg");
    for (std::size_t i = 0; i < angle.values.size(); ++i)
      if (angle.values[i] > 0.0) {
        t_tilt = angle.times[i];
        break;
      }
  }
  REQUIRE(std::isfinite(t_tilt));
  const double from = t_end - 2.0;
  REQUIRE(from >= t_tilt + 5.0);
  char window[96];
  std::snprintf(window, sizeof window, " --from %.6f --to %.6f", from, t_end);
  const CommandResult a = run_analyze("profiles " + run.string() + " --json --bin 2" + window);
  REQUIRE_MESSAGE(a.status == 0, a.output);
  const nlohmann::json j = nlohmann::json::parse(a.stdout_text);
  CHECK(j["frames"].get<int>() >= 6);
  CHECK(j["theta_deg"].get<double>() == doctest::Approx(12.0));
  CHECK(j["bin"].get<double>() == kBin);

  const Column z = column(j, "z"), phi = column(j, "phi"), grains = column(j, "grains"), vx = column(j, "vx");
  const Column szz = column(j, "szz"), szz_err = column(j, "szz_err"), sxz = column(j, "sxz"),
               sxz_err = column(j, "sxz_err");
  const Column szz_kin = column(j, "szz_kin"), szz_con = column(j, "szz_con"), sxz_kin = column(j, "sxz_kin"),
               sxz_con = column(j, "sxz_con");
  const Column bzz = column(j, "balance_zz"), bxz = column(j, "balance_xz");
  const std::size_t n = z.v.size();
  REQUIRE(n >= 6);

  // Every mobile grain with its centre above the base (z = 0) is in some
  // slab. (A grain or two can sink into a hole of the one-grain-thick base;
  // the profiles leave them out of the slabs, whose rows start at z = 0.)
  double count = 0;
  for (std::size_t k = 0; k < n; ++k) count += grains[k];
  MESSAGE("mobile grains: " << above_base << " above the base, " << below_base << " below z = 0");
  CHECK(below_base <= 3);
  CHECK(count == doctest::Approx(static_cast<double>(above_base)));

  // The balance columns, recomputed from phi: slabs from 2 d up hold no base
  // grain (base centres at z <= 0, radius 1/2), so there phi is the mobile phi.
  // Piecewise constant phi, half of the own slab (profiles.hpp). Round-off only.
  for (std::size_t k = 1; k < n; ++k) {
    CAPTURE(z[k]);
    double above = 0.5 * phi[k];
    for (std::size_t i = k + 1; i < n; ++i) above += phi[i];
    const double weight = kRhoP * kBin * above;  // g = 1
    CHECK(bzz[k] == doctest::Approx(weight * std::cos(kTheta)).epsilon(1e-9));
    CHECK(bxz[k] == doctest::Approx(weight * std::sin(kTheta)).epsilon(1e-9));
  }

  // Bulk: above the slab next to the base (whose grains lean on frozen base
  // grains, which hold no virial of their own) and below the surface (phi
  // within 10 % of its bulk maximum).
  double phi_max = 0;
  for (std::size_t k = 0; k < n; ++k) phi_max = std::max(phi_max, phi[k]);
  std::vector<std::size_t> bulk;
  for (std::size_t k = 1; k < n; ++k)
    if (phi[k] >= 0.9 * phi_max) bulk.push_back(k);
  REQUIRE(bulk.size() >= 4);

  // At rest: the pile has stopped, so the kinetic stress is nothing and no
  // deceleration is hidden in the balance (a pile still slowing down by
  // a = 0.01 g would make sxz 5 % high). Speeds below 5e-3 d/tau (seen: up
  // to 1.6e-3), even if lost within the 2 tau window, are a deceleration of
  // 2.5e-3 g at most, 1.2 % of g sin(theta). If this fails, the scene no
  // longer comes to rest (lower its angle) and nothing below is meaningful.
  for (std::size_t k : bulk) {
    CAPTURE(z[k]);
    CHECK(std::abs(vx[k]) < 5e-3);
    CHECK(std::abs(szz_kin[k]) < 1e-4 * szz[k]);
    CHECK(std::abs(sxz_kin[k]) < 1e-4 * szz[k]);
  }

  // The measured stress against the balance, slab by slab.
  for (std::size_t k : bulk) {
    CAPTURE(z[k]);
    CAPTURE(szz[k]);
    CAPTURE(bzz[k]);
    CAPTURE(sxz[k]);
    CAPTURE(bxz[k]);
    CHECK(std::abs(szz[k] - bzz[k]) <= tolerance(szz_err[k], kFloorZZ, bzz[k]));
    CHECK(std::abs(sxz[k] - bxz[k]) <= tolerance(sxz_err[k], kFloorXZ, bzz[k]));
    MESSAGE("z " << z[k] << ": szz " << szz[k] << " +- " << szz_err[k] << " vs " << bzz[k] << " (" << szz[k] / bzz[k]
                 << "), sxz " << sxz[k] << " +- " << sxz_err[k] << " vs " << bxz[k] << " (" << sxz[k] / bxz[k]
                 << ")");
  }
  const double dev_zz = integral_deviation(bulk, szz.v, bzz, bzz), dev_xz = integral_deviation(bulk, sxz.v, bxz, bzz);
  MESSAGE("integrated over " << bulk.size() << " bulk slabs, (s - balance) / balance_zz: szz " << dev_zz << ", sxz "
                             << dev_xz);
  CHECK(std::abs(dev_zz) <= kIntegral);
  CHECK(std::abs(dev_xz) <= kIntegral);
  // the parts add up
  for (std::size_t k : bulk) {
    CHECK(szz[k] == doctest::Approx(szz_kin[k] + szz_con[k]).epsilon(1e-9));
    CHECK(sxz[k] == doctest::Approx(sxz_kin[k] + sxz_con[k]).epsilon(1e-9));
  }

  // The checks can fail: they reject sxz of the wrong sign (P_xz reported as
  // it is dumped) and the contact virial without its factor 1/2, in every
  // bulk slab and integrated.
  std::vector<double> flipped(n), doubled_zz(n), doubled_xz(n);
  for (std::size_t k = 0; k < n; ++k) {
    flipped[k] = -sxz[k];
    doubled_zz[k] = szz_kin[k] + 2.0 * szz_con[k];
    doubled_xz[k] = sxz_kin[k] + 2.0 * sxz_con[k];
  }
  CHECK(failing_slabs(bulk, szz.v, szz_err.v, kFloorZZ, bzz, bzz) == 0);
  CHECK(failing_slabs(bulk, sxz.v, sxz_err.v, kFloorXZ, bxz, bzz) == 0);
  CHECK(failing_slabs(bulk, flipped, sxz_err.v, kFloorXZ, bxz, bzz) == bulk.size());
  CHECK(failing_slabs(bulk, doubled_zz, szz_err.v, kFloorZZ, bzz, bzz) == bulk.size());
  CHECK(failing_slabs(bulk, doubled_xz, sxz_err.v, kFloorXZ, bxz, bzz) == bulk.size());
  CHECK(std::abs(integral_deviation(bulk, flipped, bxz, bzz)) > kIntegral);
  CHECK(std::abs(integral_deviation(bulk, doubled_zz, bzz, bzz)) > kIntegral);
  CHECK(std::abs(integral_deviation(bulk, doubled_xz, bxz, bzz)) > kIntegral);
}

// Plug width and Bagnold fits on synthetic profiles.csv tables (SPEC 4):
// known step heights, known kappa and beta with Gaussian noise of known sigma,
// exact local-law data, and bad input.
#include <doctest/doctest.h>

#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "analysis/plug_width.hpp"
#include "cli_runner.hpp"
#include "analysis/profile_table.hpp"
#include "analysis/rheology.hpp"
#include "io/input_error.hpp"

using namespace plugflow;
using plugflow::testing::CommandResult;
using plugflow::testing::run_analyze;
using namespace plugflow::analysis;

namespace {

constexpr double kPi = 3.14159265358979323846;

const std::vector<std::string> kColumns = {"z",   "phi", "vx",  "vy",  "vz",  "gdot", "T",
                                           "coordination", "sxx", "syy", "szz", "sxy", "sxz", "syz"};

// A profiles.csv as `plugflow-analyze profiles` writes it: a comment line, the
// header, one row per slab; columns not given are zero.
std::string profiles_csv(const std::map<std::string, std::vector<double>>& cols, std::size_t rows,
                         const std::vector<std::string>& drop = {}) {
  std::vector<std::string> names;
  for (const auto& c : kColumns) {
    names.push_back(c);
    names.push_back(c + "_err");
  }
  std::vector<std::string> kept;
  for (const auto& n : names)
    if (std::find(drop.begin(), drop.end(), n) == drop.end()) kept.push_back(n);
  std::ostringstream out;
  out.precision(17);
  out << "# synthetic profiles for test_analysis_fits\n";
  for (std::size_t i = 0; i < kept.size(); ++i) out << (i ? "," : "") << kept[i];
  out << "\n";
  for (std::size_t r = 0; r < rows; ++r) {
    for (std::size_t i = 0; i < kept.size(); ++i) {
      const auto it = cols.find(kept[i]);
      out << (i ? "," : "") << (it == cols.end() ? 0.0 : it->second[r]);
    }
    out << "\n";
  }
  return out.str();
}

std::vector<double> slab_centres(int n, double bin = 1.0) {
  std::vector<double> z(n);
  for (int i = 0; i < n; ++i) z[i] = (i + 0.5) * bin;
  return z;
}

// phi with a tanh step at z0 (denser above) and a free surface at `surface`.
std::vector<double> stepped_phi(const std::vector<double>& z, double z0, double s, double surface) {
  std::vector<double> phi;
  for (double zi : z)
    phi.push_back((0.56 + 0.02 * std::tanh((zi - z0) / s)) * 0.5 * (1.0 - std::tanh((zi - surface) / 0.7)));
  return phi;
}

double c_of(double phi, double angle_deg) { return 6.0 / kPi * phi * std::sin(angle_deg * kPi / 180.0); }

// A flowing layer 0 < z < h with uniform phi, then a plug up to h + 15.
struct LayerData {
  std::map<std::string, std::vector<double>> cols;
  std::size_t rows = 0;
};
LayerData layer(double h, double kappa, double beta, bool bagnold, double sigma, unsigned seed) {
  const double phi = 0.55, c = c_of(phi, 22.0);
  const auto z = slab_centres(static_cast<int>(h) + 15);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  LayerData d;
  d.rows = z.size();
  d.cols["z"] = z;
  for (double zi : z) {
    const double zz = std::min(zi, h);
    const double v = bagnold ? bagnold_velocity(zz, h, c, kappa) : modified_bagnold_velocity(zz, h, c, kappa, beta);
    d.cols["phi"].push_back(phi);
    d.cols["vx"].push_back(v + sigma * noise(rng));
    d.cols["vx_err"].push_back(sigma);
    d.cols["gdot"].push_back(zi < h ? modified_bagnold_shear_rate(zi, h, c, kappa, bagnold ? 0.0 : beta) : 0.0);
    d.cols["sxz"].push_back(c * (h + 15 - zi));
  }
  return d;
}

ProfileTable table_of(const LayerData& d) { return parse_profile_table(profiles_csv(d.cols, d.rows), "synthetic.csv"); }


const char* kScene = "[pile]\ncount = 100\n[gravity]\nangle_deg = 22.0\n[cohesion]\nA = 0.6\nell = 0.01\n";

}  // namespace

TEST_CASE("analysis fits: profile table reads comments, header and numbers") {
  const auto t = parse_profile_table("# a comment\n#another\nz, phi ,gdot\n0.5,0.6,nan\n1.5,0.61,2e-3\n", "t.csv");
  REQUIRE(t.rows() == 2);
  CHECK(t.has("phi"));
  CHECK(t.column("phi")[1] == doctest::Approx(0.61));
  CHECK(std::isnan(t.column("gdot")[0]));
  CHECK(t.column_or_zero("phi_err") == std::vector<double>{0.0, 0.0});
}

TEST_CASE("analysis fits: tanh step in phi gives the plug width within a bin") {
  const double z0 = 50.3, surface = 70.0;
  for (double s : {1.0, 2.5}) {
    const auto z = slab_centres(80);
    auto phi = stepped_phi(z, z0, s, surface);
    std::mt19937 rng(7);
    std::normal_distribution<double> noise(0.0, 0.002);
    for (auto& p : phi) p += noise(rng);
    std::vector<double> gdot(z.size(), 0.0);
    const auto t = parse_profile_table(
        profiles_csv({{"z", z}, {"phi", phi}, {"phi_err", std::vector<double>(z.size(), 0.002)}, {"gdot", gdot}}, z.size()),
        "step.csv");
    const PlugWidth p = measure_plug(t);
    CHECK(p.surface == doctest::Approx(surface).epsilon(0.01));
    REQUIRE(p.step_found);
    CHECK(std::abs(p.z0 - z0) < 0.5);
    CHECK(std::abs(p.w_phi - (surface - z0)) < 1.0);
    CHECK(p.step_width == doctest::Approx(s).epsilon(0.25));
    CHECK(p.w_phi_err >= p.step_width);
    CHECK(p.w_phi_err < p.step_width + 0.5);
    CHECK(p.h == doctest::Approx(p.surface - p.w_phi));
  }
}

TEST_CASE("analysis fits: no step in phi (A = 0) gives no plug") {
  const auto z = slab_centres(60);
  std::vector<double> phi;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.002);
  for (double zi : z) phi.push_back(0.56 * 0.5 * (1.0 - std::tanh((zi - 50.0) / 0.7)) + noise(rng));
  const auto t = parse_profile_table(
      profiles_csv({{"z", z}, {"phi", phi}, {"phi_err", std::vector<double>(z.size(), 0.002)},
                    {"gdot", std::vector<double>(z.size(), 0.1)}},
                   z.size()),
      "flat.csv");
  const PlugWidth p = measure_plug(t);
  CHECK_FALSE(p.step_found);
  CHECK(p.w_phi == 0.0);
  // No step: h falls back to the top of the shearing region (gdot is flat up
  // to the surface here, so h is the last slab centre below it), not the
  // whole slab.
  CHECK(p.h_source == "shear");
  CHECK(p.h == doctest::Approx(p.surface - p.w_shear));
  CHECK(p.h < p.surface);
}

TEST_CASE("analysis fits: shear rate vanishing above a known height gives w_shear") {
  const double surface = 70.0, zp = 50.0;
  const auto z = slab_centres(80);
  const auto phi = stepped_phi(z, zp, 1.5, surface);
  SUBCASE("linear decay: gdot = f max at zp - f (zp - 0.5)") {
    // The largest sampled gdot is at the first slab centre, z = 0.5.
    std::vector<double> gdot;
    for (double zi : z) gdot.push_back(zi < zp ? 0.8 * (zp - zi) / zp : 0.0);
    const auto t = parse_profile_table(profiles_csv({{"z", z}, {"phi", phi}, {"gdot", gdot}}, z.size()), "lin.csv");
    const PlugWidth p = measure_plug(t);
    CHECK(p.z_shear == doctest::Approx(zp - 0.1 * (zp - 0.5)).epsilon(1e-9));
    CHECK(p.w_shear == doctest::Approx(p.surface - (zp - 0.1 * (zp - 0.5))).epsilon(1e-9));
    PlugOptions o;
    o.shear_fraction = 0.5;
    CHECK(measure_plug(t, o).z_shear == doctest::Approx(zp - 0.5 * (zp - 0.5)).epsilon(1e-9));
  }
  SUBCASE("sharp stop: within the bin") {
    std::vector<double> gdot;
    for (double zi : z) gdot.push_back(zi < zp ? 0.8 : 1e-4);
    const auto t = parse_profile_table(profiles_csv({{"z", z}, {"phi", phi}, {"gdot", gdot}}, z.size()), "stop.csv");
    const PlugWidth p = measure_plug(t);
    CHECK(std::abs(p.w_shear - (p.surface - zp)) < 1.0);
  }
}

TEST_CASE("analysis fits: a packing at rest has no shear, so no w_shear (gdot within 3 sigma of its error)") {
  // A settled pile without a step in phi: gdot is noise of either sign,
  // its largest positive value about as large as its error.
  const auto z = slab_centres(30);
  std::vector<double> phi, gdot, gdot_err;
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (double zi : z) {
    phi.push_back(0.58 * 0.5 * (1.0 - std::tanh((zi - 20.0) / 0.7)));
    gdot.push_back(noise(rng));
    gdot_err.push_back(0.01);
  }
  const double largest = *std::max_element(gdot.begin(), gdot.end());
  REQUIRE(largest > 0.0);
  REQUIRE(largest < 3.0 * 0.01);
  auto table = [&](const std::vector<double>& err) {
    return parse_profile_table(profiles_csv({{"z", z}, {"phi", phi}, {"gdot", gdot}, {"gdot_err", err}}, z.size()),
                               "rest.csv");
  };
  const PlugWidth rest = measure_plug(table(gdot_err));
  CHECK_FALSE(rest.step_found);
  CHECK_FALSE(rest.shear_found);
  CHECK(std::isnan(rest.w_shear));
  CHECK(rest.h_source == "surface");
  CHECK(rest.h == doctest::Approx(rest.surface));
  CHECK(rest.gdot_max_err == 0.01);
  // The same shear rates measured 100 times more precisely are resolved.
  const PlugWidth sharp = measure_plug(table(std::vector<double>(z.size(), 1e-4)));
  CHECK(sharp.shear_found);
  CHECK(sharp.h_source == "shear");
  CHECK(std::isfinite(sharp.w_shear));
}

TEST_CASE("analysis fits: predicted plug width is paper eq. 10") {
  CHECK(predicted_plug_width(0.6, 0.01, 22.0) ==
        doctest::Approx(0.6 * (1 - std::exp(-1.0)) / (0.01 * std::sin(22.0 * kPi / 180.0))));
  CHECK(predicted_plug_width(0.0, 0.01, 22.0) == 0.0);
}

TEST_CASE("analysis fits: modified profile is the integral of its shear rate and reduces to Bagnold") {
  const double h = 40, c = c_of(0.55, 22), kappa = 6, beta = 3;
  double v = 0;
  const int n = 4000;
  for (int i = 0; i < n; ++i) v += modified_bagnold_shear_rate((i + 0.5) * 30.0 / n, h, c, kappa, beta) * 30.0 / n;
  CHECK(modified_bagnold_velocity(30, h, c, kappa, beta) == doctest::Approx(v).epsilon(1e-6));
  CHECK(modified_bagnold_velocity(17, h, c, kappa, 0.0) == doctest::Approx(bagnold_velocity(17, h, c, kappa)));
}

TEST_CASE("analysis fits: exact profiles give back kappa and beta") {
  const double h = 60, kappa = 8, beta = 4;
  const RheologyFit r = fit_rheology(table_of(layer(h, kappa, beta, false, 0.0, 1)), h, 22.0, 1.0);
  CHECK(r.modified.converged);
  CHECK(r.kappa == doctest::Approx(kappa).epsilon(1e-6));
  CHECK(r.beta == doctest::Approx(beta).epsilon(1e-6));
  CHECK(r.c == doctest::Approx(c_of(0.55, 22.0)));
  CHECK(r.z.size() == 60);
  // Omega from the closed form at h/4, h/2, 3h/4, increasing with height.
  for (int k = 0; k < 3; ++k) {
    const double z = h * (k + 1) / 4.0;
    CHECK(r.omega_z[k] == doctest::Approx(z));
    CHECK(r.omega[k] == doctest::Approx(beta / (kappa * modified_bagnold_shear_rate(z, h, r.c, kappa, beta))).epsilon(1e-6));
  }
  CHECK(r.omega[0] < r.omega[1]);
  CHECK(r.omega[1] < r.omega[2]);
  // The Bagnold form cannot match it.
  CHECK(r.bagnold.chi2 > 1e3 * (r.modified.chi2 + 1e-12));
}

TEST_CASE("analysis fits: viscous limit (small kappa, large beta) stays accurate") {
  const double h = 60, kappa = 1e-3, beta = 20;
  const double c = c_of(0.55, 22.0);
  // Newtonian limit: v = c (h z - z^2/2) / beta.
  CHECK(modified_bagnold_velocity(30, h, c, 1e-12, beta) == doctest::Approx(c * (h * 30 - 450) / beta).epsilon(1e-6));
  const RheologyFit r = fit_rheology(table_of(layer(h, kappa, beta, false, 0.0, 1)), h, 22.0, 1.0);
  CHECK(r.modified.converged);
  CHECK(r.beta == doctest::Approx(beta).epsilon(1e-5));
  CHECK(r.kappa == doctest::Approx(kappa).epsilon(1e-2));
  CHECK_FALSE(r.kappa_at_bound);
}

TEST_CASE("analysis fits: noisy Bagnold and modified profiles, kappa and beta within their errors") {
  const double h = 60, kappa = 8, beta = 4, sigma = 0.05;
  int within2 = 0, total = 0;
  double pull2 = 0;
  for (unsigned seed = 1; seed <= 12; ++seed) {
    CAPTURE(seed);
    const RheologyFit m = fit_rheology(table_of(layer(h, kappa, beta, false, sigma, seed)), h, 22.0, 1.0);
    REQUIRE(m.modified.converged);
    REQUIRE(m.kappa_err > 0);
    REQUIRE(m.beta_err > 0);
    const double pk = (m.kappa - kappa) / m.kappa_err, pb = (m.beta - beta) / m.beta_err;
    CHECK(std::abs(pk) < 3.5);
    CHECK(std::abs(pb) < 3.5);
    within2 += (std::abs(pk) < 2) + (std::abs(pb) < 2);
    pull2 += pk * pk + pb * pb;
    total += 2;
    CHECK(m.modified.reduced_chi2 == doctest::Approx(1.0).epsilon(0.5));

    const RheologyFit b = fit_rheology(table_of(layer(h, kappa, 0.0, true, sigma, 100 + seed)), h, 22.0, 1.0);
    REQUIRE(b.bagnold.converged);
    const double pbk = (b.bagnold_kappa - kappa) / b.bagnold_kappa_err;
    CHECK(std::abs(pbk) < 3.5);
    // On Bagnold data the modified fit finds beta consistent with zero.
    CHECK(std::abs(b.beta / b.beta_err) < 3.5);
    within2 += std::abs(pbk) < 2;
    pull2 += pbk * pbk;
    total += 1;
  }
  CHECK(within2 >= 0.8 * total);
  CHECK(pull2 / total == doctest::Approx(1.0).epsilon(0.6));
}

TEST_CASE("analysis fits: local law on exact stress and shear rate") {
  const double h = 50, kappa = 7, beta = 2.5, sigma_c = 0.8;
  LayerData d = layer(h, kappa, beta, false, 0.0, 1);
  const double c = c_of(0.55, 22.0);
  for (std::size_t i = 0; i < d.rows; ++i) {
    const double g = d.cols["gdot"][i];
    d.cols["sxz"][i] = kappa * g * g + beta * g + sigma_c;
  }
  (void)c;
  const RheologyFit r = fit_rheology(table_of(d), h, 22.0, 1.0);
  CHECK(r.local.kappa == doctest::Approx(kappa).epsilon(1e-8));
  CHECK(r.local.beta == doctest::Approx(beta).epsilon(1e-8));
  CHECK(r.local.sigma_c == doctest::Approx(sigma_c).epsilon(1e-8));
  CHECK(r.local.points == 50);
  // Without sigma_c, on data without it.
  for (std::size_t i = 0; i < d.rows; ++i) d.cols["sxz"][i] -= sigma_c;
  RheologyOptions o;
  o.fit_sigma_c = false;
  const RheologyFit r2 = fit_rheology(table_of(d), h, 22.0, 1.0, o);
  CHECK(r2.local.kappa == doctest::Approx(kappa).epsilon(1e-8));
  CHECK(r2.local.beta == doctest::Approx(beta).epsilon(1e-8));
  CHECK(r2.local.sigma_c == 0.0);
}

TEST_CASE("analysis fits: bad input is an InputError") {
  testing::ScratchDir dir;
  SUBCASE("no profiles.csv") {
    try {
      (void)read_profiles(dir.path.string());
      FAIL("expected InputError");
    } catch (const InputError& e) {
      CHECK(std::string(e.what()).find("plugflow-analyze profiles") != std::string::npos);
    }
    CHECK_THROWS_AS(measure_plug(dir.path.string()), InputError);
    CHECK_THROWS_AS(fit_rheology(dir.path.string()), InputError);
  }
  SUBCASE("missing column") {
    const auto z = slab_centres(30);
    const auto t = parse_profile_table(profiles_csv({{"z", z}, {"phi", stepped_phi(z, 15, 1, 25)}}, z.size(), {"gdot"}), "nogdot.csv");
    try {
      (void)measure_plug(t);
      FAIL("expected InputError");
    } catch (const InputError& e) {
      CHECK(std::string(e.what()).find("nogdot.csv") != std::string::npos);
      CHECK(std::string(e.what()).find("`gdot`") != std::string::npos);
    }
    const auto t2 = parse_profile_table(profiles_csv({{"z", z}}, z.size(), {"sxz"}), "nosxz.csv");
    CHECK_THROWS_AS(fit_rheology(t2, 10.0, 22.0, 1.0), InputError);
  }
  SUBCASE("malformed rows") {
    CHECK_THROWS_AS(parse_profile_table("z,phi\n1,2,3\n", "x.csv"), InputError);
    CHECK_THROWS_AS(parse_profile_table("z,phi\n1,abc\n", "x.csv"), InputError);
    CHECK_THROWS_AS(parse_profile_table("# only a comment\n", "x.csv"), InputError);
  }
}

TEST_CASE("analysis fits: plug and rheology commands write their files") {
  testing::ScratchDir dir;
  const double z0 = 50.0, surface = 70.0, kappa = 8, beta = 4;
  const auto z = slab_centres(80);
  const auto phi = stepped_phi(z, z0, 1.5, surface);
  const double h = z0;  // the flowing layer below the step, as the step fit should find (about)
  std::map<std::string, std::vector<double>> cols{{"z", z}, {"phi", phi}};
  const double c = c_of(0.54, 22.0);
  for (double zi : z) {
    cols["vx"].push_back(modified_bagnold_velocity(std::min(zi, h), h, c, kappa, beta));
    cols["vx_err"].push_back(0.05);
    cols["gdot"].push_back(modified_bagnold_shear_rate(zi, h, c, kappa, beta));
    cols["sxz"].push_back(c * std::max(surface - zi, 0.0));
  }
  std::filesystem::create_directories(dir.path / "analysis");
  dir.file("analysis/profiles.csv", profiles_csv(cols, z.size()));
  dir.file("scene.toml", kScene);
  const std::string d = dir.path.string();

  const CommandResult p = run_analyze("plug " + d + " --json");
  CHECK(p.status == 0);
  INFO(p.output);
  for (const char* key : {"\"w_phi\"", "\"w_phi_err\"", "\"w_shear\"", "\"w_predicted\"", "\"surface\"", "\"h\""})
    CHECK(p.output.find(key) != std::string::npos);
  CHECK(std::filesystem::exists(dir.path / "analysis" / "plug.csv"));
  const auto plug = read_profile_table((dir.path / "analysis" / "plug.csv").string());
  CHECK(plug.column("w_phi")[0] == doctest::Approx(surface - z0).epsilon(0.05));
  CHECK(plug.column("w_predicted")[0] == doctest::Approx(predicted_plug_width(0.6, 0.01, 22.0)));

  const CommandResult r = run_analyze("rheology " + d + " --json");
  CHECK(r.status == 0);
  INFO(r.output);
  for (const char* key : {"\"kappa\"", "\"kappa_err\"", "\"beta\"", "\"beta_err\"", "\"omega\""})
    CHECK(r.output.find(key) != std::string::npos);
  const auto rh = read_profile_table((dir.path / "analysis" / "rheology.csv").string());
  CHECK(std::isfinite(rh.column("kappa")[0]));
  CHECK(std::isfinite(rh.column("omega2")[0]));
  const auto fit = read_profile_table((dir.path / "analysis" / "rheology_fit.csv").string());
  fit.require({"z", "vx", "bagnold", "modified"});
  CHECK(fit.rows() > 10);

  const CommandResult text = run_analyze("plug " + d + " " + d + " --shear-fraction 0.2");
  CHECK(text.status == 0);
  CHECK(text.output.find("w_predicted") != std::string::npos);

  testing::ScratchDir empty;
  const CommandResult bad = run_analyze("rheology " + empty.path.string());
  CHECK(bad.status == 2);
  CHECK(bad.output.find("plugflow-analyze profiles") != std::string::npos);
}

TEST_CASE("analysis fits: no volume-fraction step: h from the shear rate, and h_source says so") {
  // Uniform phi up to the surface at 50; shear dies linearly at z = 40.
  const auto z = slab_centres(60);
  std::vector<double> phi, gdot;
  for (double zi : z) {
    phi.push_back(0.58 * 0.5 * (1.0 - std::tanh((zi - 50.0) / 0.7)));
    gdot.push_back(zi < 40.0 ? 0.1 * (40.0 - zi) / 40.0 : 0.0);
  }
  const auto t = parse_profile_table(profiles_csv({{"z", z}, {"phi", phi}, {"gdot", gdot}}, z.size()), "noplug.csv");
  const PlugWidth p = measure_plug(t);
  CHECK_FALSE(p.step_found);
  CHECK(p.h_source == "shear");
  CHECK(p.z_shear == doctest::Approx(40.0 - 0.1 * 39.5).epsilon(1e-9));
  CHECK(p.h == doctest::Approx(p.surface - p.w_shear));
  CHECK(p.h < 40.0);  // the old fallback was h = surface (about 50): Bagnold through the plug
  // No shear at all: h is the whole slab, and h_source says so.
  const auto still = parse_profile_table(
      profiles_csv({{"z", z}, {"phi", phi}, {"gdot", std::vector<double>(z.size(), 0.0)}}, z.size()), "still.csv");
  const PlugWidth q = measure_plug(still);
  CHECK(q.h_source == "surface");
  CHECK(std::isnan(q.w_shear));
  CHECK(q.h == doctest::Approx(q.surface));
}

TEST_CASE("analysis fits: w_shear uses the signed shear rate and leaves out the slabs near an empty top") {
  // As run A = 0.3 of the sweep: shear dies at about z = 25 below a surface
  // at 30, and the 5-slab slope reaches into the empty slabs and comes out
  // negative in the top slabs (-0.3 and -0.2 of the maximum). The old |gdot|
  // test stopped there and gave w_shear ~ 0.1.
  const double surface = 30.0;
  const auto z = slab_centres(32);
  std::vector<double> gdot;
  const auto phi = stepped_phi(z, 10.0, 30.0, surface);  // no usable step
  for (double zi : z) gdot.push_back(zi < 25.0 ? 0.02 * (25.0 - zi) / 25.0 : 0.0);
  gdot[28] = -0.006;  // z = 28.5
  gdot[29] = -0.004;  // z = 29.5 (the surface is about 30)
  gdot[30] = -0.012;  // above the surface: left out
  gdot[31] = -0.02;
  const auto t = parse_profile_table(profiles_csv({{"z", z}, {"phi", phi}, {"gdot", gdot}}, z.size()), "a03.csv");
  const PlugWidth p = measure_plug(t);
  CHECK(p.gdot_max == doctest::Approx(0.02 * 24.5 / 25.0));
  CHECK(p.z_gdot_max == doctest::Approx(0.5));
  // gdot = 0.1 gdot_max at 25 - 0.1 * 24.5 = 22.55 on the linear decay.
  CHECK(p.z_shear == doctest::Approx(22.55).epsilon(1e-9));
  CHECK(p.w_shear == doctest::Approx(p.surface - 22.55).epsilon(1e-9));
  CHECK(p.w_shear > 5.0);
}

TEST_CASE("analysis fits: degenerate fits are flagged, beta >= 0, Omega null when the modified fit is not valid") {
  SUBCASE("exact Bagnold data: beta runs to its bound 0, the modified fit is not valid, Omega NaN") {
    const double h = 30, kappa = 40;
    const LayerData d = layer(h, kappa, 0.0, true, 0.002, 5);
    const RheologyFit r = fit_rheology(table_of(d), h, 22.0, 1.0);
    CHECK(r.bagnold_valid);
    CHECK(r.beta >= 0.0);
    CHECK_FALSE(r.modified_valid);
    CHECK(r.modified_invalid.find("beta") != std::string::npos);
    for (int k = 0; k < 3; ++k) CHECK(std::isnan(r.omega[k]));
  }
  SUBCASE("exact modified data: valid, Omega finite") {
    const double h = 30, kappa = 8, beta = 4;
    const LayerData d = layer(h, kappa, beta, false, 0.002, 6);
    const RheologyFit r = fit_rheology(table_of(d), h, 22.0, 1.0);
    INFO(r.modified_invalid);
    CHECK(r.modified_valid);
    CHECK(r.beta == doctest::Approx(beta).epsilon(0.1));
    for (int k = 0; k < 3; ++k) CHECK(std::isfinite(r.omega[k]));
  }
  SUBCASE("a linear velocity profile (constant shear rate) does not slide into kappa -> inf, beta < 0") {
    // The old fit went to kappa ~ 1e9, beta ~ -1e7 and Omega = -1 exactly.
    LayerData d = layer(30, 40, 0.0, true, 0.01, 7);
    for (std::size_t i = 0; i < d.rows; ++i) d.cols["vx"][i] = 0.03 * std::min(d.cols["z"][i], 30.0);
    const RheologyFit r = fit_rheology(table_of(d), 30, 22.0, 1.0);
    CHECK(r.beta >= 0.0);
    CHECK(r.kappa > 0.0);
    if (!r.modified_valid)
      for (int k = 0; k < 3; ++k) CHECK(std::isnan(r.omega[k]));
    for (int k = 0; k < 3; ++k) CHECK(!(r.omega[k] == doctest::Approx(-1.0)));
  }
  SUBCASE("local law: a concave stress (kappa < 0 unconstrained) holds kappa at 0 and is not valid") {
    LayerData d = layer(30, 40, 0.0, true, 0.01, 8);
    for (std::size_t i = 0; i < d.rows; ++i) {
      const double g = d.cols["gdot"][i];
      d.cols["sxz"][i] = 0.5 + 20.0 * g - 100.0 * g * g;
    }
    const RheologyFit r = fit_rheology(table_of(d), 30, 22.0, 1.0);
    CHECK(r.local.kappa == 0.0);
    CHECK(r.local.kappa_at_bound);
    CHECK(r.local.beta >= 0.0);
    CHECK_FALSE(r.local.valid);
  }
  SUBCASE("a layer at rest is an InputError: no flowing layer to fit") {
    LayerData d = layer(30, 40, 0.0, true, 0.01, 9);
    for (std::size_t i = 0; i < d.rows; ++i) d.cols["gdot"][i] = 1e-5 * std::sin(static_cast<double>(i));
    try {
      fit_rheology(table_of(d), 30, 22.0, 1.0);
      FAIL("no exception");
    } catch (const InputError& e) {
      CHECK(std::string(e.what()).find("no flowing layer") != std::string::npos);
    }
  }
}

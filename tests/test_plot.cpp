// tools/plot on small synthetic analysis CSVs: every subcommand writes a PNG,
// and a missing or malformed CSV gives exit status 2 with the file named.
// Skipped when /usr/bin/python3 cannot import numpy and matplotlib.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "cli_runner.hpp"

using plugflow::testing::CommandResult;
using plugflow::testing::run_binary;
using plugflow::testing::ScratchDir;

namespace {

namespace fs = std::filesystem;

const std::string kPython = "/usr/bin/python3";
const std::string kPlot = std::string(PLUGFLOW_SOURCE_DIR) + "/tools/plot";

bool plotting_available() {
  static const bool ok = run_binary(kPython, "-c 'import numpy, h5py, matplotlib'").status == 0;
  return ok;
}

#define SKIP_WITHOUT_MATPLOTLIB()                                                             \
  if (!plotting_available()) {                                                                \
    MESSAGE("skipped: " << kPython << " cannot import numpy, h5py and matplotlib (tools/deps)"); \
    return;                                                                                   \
  }

CommandResult plot(const std::string& args) { return run_binary(kPython, kPlot + " " + args); }

bool is_png(const fs::path& path) {
  if (!fs::exists(path) || fs::file_size(path) < 1000) return false;
  return plugflow::testing::read_file(path.string()).compare(0, 8, "\x89PNG\r\n\x1a\n") == 0;
}

// A run folder RUN with an analysis/ subfolder.
struct Run {
  ScratchDir scratch;
  fs::path dir, analysis;
  explicit Run(const std::string& name = "run_a") : dir(scratch.path / name), analysis(dir / "analysis") {
    fs::create_directories(analysis);
  }
  std::string write(const std::string& name, const std::string& text) const {
    std::ofstream(analysis / name) << text;
    return (analysis / name).string();
  }
};

// profiles.csv of a 20 d slab: a dense plug above z = 12 on a sheared layer.
std::string synthetic_profiles(const std::string& drop_column = "") {
  const std::vector<std::string> values = {"phi",     "vx",      "vy",      "vz",         "gdot",       "T",
                                           "coordination", "sxx", "syy",   "szz",        "sxy",        "sxz",
                                           "syz",     "sxz_kin", "sxz_con", "szz_kin",    "szz_con",    "balance_xz",
                                           "balance_zz", "grains"};
  std::vector<std::string> names = {"z"};
  for (const auto& v : values) names.push_back(v);
  for (const auto& v : values) names.push_back(v + "_err");
  std::ostringstream out;
  out << "# window [10, 20] tau (from the tilt); frames used: 11 (steps 0..1, t = 10..20); bin: 1 d; blocks: 5\n";
  out << "# synthetic profiles for test_plot.cpp\n";
  bool first = true;
  for (const auto& n : names)
    if (n != drop_column) out << (first ? "" : ",") << n, first = false;
  out << "\n";
  const double surface = 20.0, sin_t = std::sin(0.4), cos_t = std::cos(0.4);
  for (int k = 0; k < 23; ++k) {
    const double z = k + 0.5;
    const double phi = z < surface ? (z < 12 ? 0.55 : 0.60) : 0.0;
    const double top = std::max(0.0, surface - z);
    const double vx = z < surface ? 2.0 * (std::pow(12.0, 1.5) - std::pow(std::max(0.0, 12.0 - z), 1.5)) / 20 : NAN;
    const double gdot = z < 12 ? 0.15 * std::sqrt(12.0 - z) : (z < surface ? 0.0 : NAN);
    const double sxz = 1.1 * sin_t * 0.58 * top, szz = 1.1 * cos_t * 0.58 * top;
    std::vector<double> row = {phi, vx,  0.0, 0.0, gdot, 0.01 * gdot, phi > 0 ? 3.5 : NAN, szz, szz, szz, 0.0,
                               sxz, 0.0, 0.1 * sxz, 0.9 * sxz, 0.1 * szz, 0.9 * szz, sxz * 1.02, szz * 1.01,
                               phi > 0 ? 100.0 : 0.0};
    if (phi == 0) row[1] = NAN;
    out << z;
    std::size_t c = 0;
    for (double v : row) {
      if (values[c] + "" != drop_column) out << ',' << (std::isnan(v) ? "nan" : std::to_string(v));
      ++c;
    }
    c = 0;
    for (double v : row) {
      if (values[c] + "_err" != drop_column) out << ',' << (std::isnan(v) ? "nan" : std::to_string(0.03 * std::abs(v)));
      ++c;
    }
    out << "\n";
  }
  return out.str();
}

const char* kPlugCsv =
    "w_phi,w_phi_err,w_shear,w_predicted,surface,h,step_found,z0,z0_err,step_width,phi_below,phi_above,phi_bulk,"
    "z_shear,gdot_max,shear_fraction\n"
    "8.1,0.6,7.5,8.9,20.1,12,1,12,0.1,0.5,0.55,0.6,0.58,12.6,0.52,0.1\n";

const char* kRheologyCsv =
    "h,surface,w_phi,phi_mean,rho,c,bagnold_kappa,bagnold_kappa_err,bagnold_chi2,bagnold_dof,bagnold_reduced_chi2,"
    "kappa,kappa_err,beta,beta_err,kappa_at_bound,kappa_beta_cov,modified_chi2,modified_dof,modified_reduced_chi2,"
    "local_kappa,local_kappa_err,local_beta,local_beta_err,local_sigma_c,local_sigma_c_err,local_chi2,local_dof,"
    "local_reduced_chi2,omega1_z,omega1,omega1_err,omega1_gdot,omega2_z,omega2,omega2_err,omega2_gdot,omega3_z,"
    "omega3,omega3_err,omega3_gdot\n"
    "12,20.1,8.1,0.55,1.05,0.41,19,1.2,30,10,3,15,2,0.8,0.3,0,-0.1,12,9,1.3,14,3,1,0.5,2.9,0.4,8,8,1,"
    "3,0.12,0.03,0.45,6,0.15,0.04,0.37,9,0.2,0.05,0.26\n";

std::string synthetic_rheology_fit() {
  std::ostringstream out;
  out << "z,vx,vx_err,bagnold,modified\n";
  for (int k = 0; k < 12; ++k) {
    const double z = k + 0.5, v = 2.0 * (std::pow(12.0, 1.5) - std::pow(12.0 - z, 1.5)) / 20;
    out << z << ',' << v * 1.01 << ',' << 0.02 * v + 0.01 << ',' << v * 0.97 << ',' << v * 1.005 << "\n";
  }
  return out.str();
}

std::string synthetic_contacts() {
  std::ostringstream out;
  out << "# contact lifetimes, definition overlap, band 0 <= z <= 5 d, window 10 tau\n"
         "# censoring: contacts cut by the window edges are left out; bin 0.01 tau, first bin dropped\n"
         "t_lo,t_hi,t_mid,run_a_count,run_a_pdf,run_a_pdf_err,run_b_count,run_b_pdf,run_b_pdf_err\n";
  for (int k = 1; k < 40; ++k) {
    const double lo = 0.01 * k, hi = lo + 0.01;
    const double ca = std::round(1000 * std::exp(-lo / 0.05)), cb = std::round(500 * std::exp(-lo / 0.1));
    out << lo << ',' << hi << ',' << 0.5 * (lo + hi) << ',' << ca << ',' << ca / (8000 * 0.01) << ','
        << std::sqrt(ca) / (8000 * 0.01) << ',' << cb << ',' << cb / (5000 * 0.01) << ',' << std::sqrt(cb) / (5000 * 0.01)
        << "\n";
  }
  return out.str();
}

const char* kPhaseCsv =
    "dir,theta,A,H,H_source,class,vx,vx_err,vx_frames,vx_t0,vx_t1,t0,t1\n"
    "\"runs/a\",20,0,30,pile,no_flow,0.001,0.0001,3,10,20,nan,nan\n"
    "\"runs/b\",22,0,30,pile,steady,3.2,0.1,3,10,20,5,20\n"
    "\"runs/c\",24,0,30,pile,unstable,9.5,0.4,3,10,20,nan,nan\n"
    "\"runs/d\",22,0.5,30,pile,undetermined,1.1,0.3,3,10,20,nan,nan\n"
    "\"runs/e\",22,0.5,30,pile,steady,1.0,0.1,3,10,20,5,20\n";

void check_error(const CommandResult& r, const std::string& file, const std::string& expected) {
  INFO(r.output);
  CHECK(r.status == 2);
  CHECK(r.stderr_text.find(file) != std::string::npos);
  CHECK(r.stderr_text.find(expected) != std::string::npos);
}

}  // namespace

TEST_CASE("tools/plot --help lists every subcommand") {
  SKIP_WITHOUT_MATPLOTLIB();
  const CommandResult r = plot("--help");
  INFO(r.output);
  CHECK(r.status == 0);
  for (const char* sub : {"profiles", "plug", "rheology", "contacts", "phase", "--out"})
    CHECK(r.stdout_text.find(sub) != std::string::npos);
  CHECK(plot("").status == 2);
  CHECK(plot("nonsense").status == 2);
}

TEST_CASE("tools/plot profiles: one run, several runs overlaid, --out") {
  SKIP_WITHOUT_MATPLOTLIB();
  Run a("run_a"), b("run_b");
  a.write("profiles.csv", synthetic_profiles());
  b.write("profiles.csv", synthetic_profiles());
  CommandResult r = plot("profiles " + a.dir.string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(a.analysis / "profiles.png"));

  const fs::path out = a.scratch.path / "both.png";
  r = plot("profiles " + a.dir.string() + " " + (b.analysis / "profiles.csv").string() + " --out " + out.string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(out));
}

TEST_CASE("tools/plot profiles: a missing or malformed profiles.csv is exit 2 naming it") {
  SKIP_WITHOUT_MATPLOTLIB();
  Run run;
  const std::string csv = (run.analysis / "profiles.csv").string();
  check_error(plot("profiles " + run.dir.string()), csv, "no such file");

  run.write("profiles.csv", synthetic_profiles("gdot"));
  check_error(plot("profiles " + run.dir.string()), csv, "gdot");

  std::string text = synthetic_profiles();
  text.replace(text.rfind("\n", text.size() - 2) + 1, 3, "abc");  // last row's z
  run.write("profiles.csv", text);
  check_error(plot("profiles " + run.dir.string()), csv, "is not a number");

  run.write("profiles.csv", "# only a comment\n");
  check_error(plot("profiles " + run.dir.string()), csv, "no header row");
  CHECK_FALSE(fs::exists(run.analysis / "profiles.png"));
}

TEST_CASE("tools/plot plug: profiles and plug widths; bad plug.csv is exit 2") {
  SKIP_WITHOUT_MATPLOTLIB();
  Run run;
  run.write("profiles.csv", synthetic_profiles());
  const std::string plug = run.write("plug.csv", kPlugCsv);
  CommandResult r = plot("plug " + run.dir.string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(run.analysis / "plug.png"));

  run.write("plug.csv", "w_phi,surface\n1,2\n");
  check_error(plot("plug " + run.dir.string()), plug, "w_predicted");
  run.write("plug.csv", std::string(kPlugCsv).substr(0, std::string(kPlugCsv).find('\n') + 1));
  check_error(plot("plug " + run.dir.string()), plug, "0 data row");
}

TEST_CASE("tools/plot rheology: fits and local law; without profiles.csv; bad input is exit 2") {
  SKIP_WITHOUT_MATPLOTLIB();
  Run run;
  run.write("rheology_fit.csv", synthetic_rheology_fit());
  const std::string summary = run.write("rheology.csv", kRheologyCsv);
  CommandResult r = plot("rheology " + run.dir.string() + " --out " + (run.scratch.path / "no_local.png").string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(run.scratch.path / "no_local.png"));

  run.write("profiles.csv", synthetic_profiles());
  r = plot("rheology " + run.dir.string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(run.analysis / "rheology.png"));

  fs::remove(summary);
  check_error(plot("rheology " + run.dir.string()), summary, "no such file");
  run.write("rheology.csv", kRheologyCsv);
  const std::string fit = run.write("rheology_fit.csv", "z,vx,vx_err,bagnold,modified\n1,2,3\n");
  check_error(plot("rheology " + run.dir.string()), fit, "3 fields");
}

TEST_CASE("tools/plot contacts: lifetime pdf of two runs; bad header is exit 2") {
  SKIP_WITHOUT_MATPLOTLIB();
  Run run;
  const std::string csv = run.write("contacts.csv", synthetic_contacts());
  CommandResult r = plot("contacts " + run.dir.string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(run.analysis / "contacts.png"));
  r = plot("contacts " + csv + " --out " + (run.scratch.path / "c.png").string());
  CHECK(r.status == 0);
  CHECK(is_png(run.scratch.path / "c.png"));

  run.write("contacts.csv", "# lifetimes\nt_lo,t_hi,t_mid,run_a_count\n0.01,0.02,0.015,3\n");
  check_error(plot("contacts " + csv), csv, "_pdf");
  run.write("contacts.csv", "t_lo,t_mid\n0.01,0.015\n");
  check_error(plot("contacts " + csv), csv, "t_hi");
}

TEST_CASE("tools/plot phase: classes on the (A, theta) plane; unknown class is exit 2") {
  SKIP_WITHOUT_MATPLOTLIB();
  ScratchDir scratch;
  const std::string csv = scratch.file("phase.csv", kPhaseCsv);
  CommandResult r = plot("phase " + csv);
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(is_png(scratch.path / "phase.png"));

  scratch.file("phase.csv", std::string(kPhaseCsv) + "\"runs/f\",26,0,30,pile,flowing,1,0.1,3,10,20,5,20\n");
  check_error(plot("phase " + csv), csv, "'flowing'");
  check_error(plot("phase " + scratch.path.string()), (scratch.path / "analysis" / "phase.csv").string(),
              "no such file");
}

// plugflow-analyze rheology DIR... [--json] [--no-sigma-c] (SPEC 4, 5):
// Bagnold and modified-Bagnold fits of the flowing layer 0 < z < h, the
// local-law fit of sxz against gdot and Omega = beta/(kappa gdot) at h/4,
// h/2, 3h/4 (see analysis/rheology.hpp for the forms; the modified profile is
// the dimensionally consistent one, not the paper appendix's G^2 + cH).
// Reads DIR/analysis/profiles.csv and DIR/scene.toml; writes
// DIR/analysis/rheology.csv (one header row, one row) and
// DIR/analysis/rheology_fit.csv (z, vx, vx_err, bagnold, modified per slab).
// --json prints one object (for several DIRs {"runs": [...]}); NaN -> null.
// Each fit carries `valid` (analysis/rheology.hpp); Omega is null when the
// modified fit is not valid, and the text output prints a warning line. A run
// at rest (largest gdot below --min-shear-rate) is exit 2 with the reason.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "analysis/rheology.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"

namespace plugflow::analyze {

namespace {

nlohmann::json fit_json(const analysis::CurveFit& f) {
  return {{"chi2", f.chi2}, {"dof", f.dof}, {"reduced_chi2", f.reduced_chi2}, {"converged", f.converged},
          {"weighted", f.weighted}};
}

// Every scalar of rheology.csv, in column order.
std::vector<std::pair<std::string, double>> summary(const analysis::RheologyFit& r) {
  std::vector<std::pair<std::string, double>> s = {
      {"h", r.h},
      {"surface", r.plug.surface},
      {"w_phi", r.plug.w_phi},
      {"w_shear", r.plug.w_shear},
      {"phi_mean", r.phi_mean},
      {"rho", r.rho},
      {"c", r.c},
      {"bagnold_kappa", r.bagnold_kappa},
      {"bagnold_kappa_err", r.bagnold_kappa_err},
      {"bagnold_chi2", r.bagnold.chi2},
      {"bagnold_dof", static_cast<double>(r.bagnold.dof)},
      {"bagnold_reduced_chi2", r.bagnold.reduced_chi2},
      {"bagnold_valid", r.bagnold_valid ? 1.0 : 0.0},
      {"kappa", r.kappa},
      {"kappa_err", r.kappa_err},
      {"beta", r.beta},
      {"beta_err", r.beta_err},
      {"kappa_at_bound", r.kappa_at_bound ? 1.0 : 0.0},
      {"beta_at_bound", r.beta_at_bound ? 1.0 : 0.0},
      {"modified_valid", r.modified_valid ? 1.0 : 0.0},
      {"kappa_beta_cov", r.modified.covariance[0][1]},
      {"modified_chi2", r.modified.chi2},
      {"modified_dof", static_cast<double>(r.modified.dof)},
      {"modified_reduced_chi2", r.modified.reduced_chi2},
      {"local_kappa", r.local.kappa},
      {"local_kappa_err", r.local.kappa_err},
      {"local_beta", r.local.beta},
      {"local_beta_err", r.local.beta_err},
      {"local_sigma_c", r.local.sigma_c},
      {"local_sigma_c_err", r.local.sigma_c_err},
      {"local_chi2", r.local.chi2},
      {"local_dof", static_cast<double>(r.local.dof)},
      {"local_reduced_chi2", r.local.reduced_chi2},
      {"local_valid", r.local.valid ? 1.0 : 0.0},
  };
  for (int k = 0; k < 3; ++k) {
    const std::string i = std::to_string(k + 1);
    s.emplace_back("omega" + i + "_z", r.omega_z[k]);
    s.emplace_back("omega" + i, r.omega[k]);
    s.emplace_back("omega" + i + "_err", r.omega_err[k]);
    s.emplace_back("omega" + i + "_gdot", r.omega_gdot[k]);
  }
  return s;
}

nlohmann::json to_json(const std::string& dir, const analysis::RheologyFit& r) {
  nlohmann::json j = {{"dir", dir},
                      {"kappa", r.kappa},
                      {"kappa_err", r.kappa_err},
                      {"beta", r.beta},
                      {"beta_err", r.beta_err},
                      {"omega", {r.omega[0], r.omega[1], r.omega[2]}},
                      {"omega_err", {r.omega_err[0], r.omega_err[1], r.omega_err[2]}},
                      {"omega_z", {r.omega_z[0], r.omega_z[1], r.omega_z[2]}},
                      {"h", r.h},
                      {"h_source", r.plug.h_source},
                      {"valid", r.modified_valid},
                      {"c", r.c},
                      {"phi_mean", r.phi_mean}};
  j["bagnold"] = fit_json(r.bagnold);
  j["bagnold"]["kappa"] = r.bagnold_kappa;
  j["bagnold"]["kappa_err"] = r.bagnold_kappa_err;
  j["bagnold"]["valid"] = r.bagnold_valid;
  j["bagnold"]["invalid"] = r.bagnold_invalid;
  j["modified"] = fit_json(r.modified);
  j["modified"]["kappa_beta_cov"] = r.modified.covariance[0][1];
  j["modified"]["kappa_at_bound"] = r.kappa_at_bound;
  j["modified"]["beta_at_bound"] = r.beta_at_bound;
  j["modified"]["valid"] = r.modified_valid;
  j["modified"]["invalid"] = r.modified_invalid;
  j["local"] = {{"kappa", r.local.kappa},         {"kappa_err", r.local.kappa_err}, {"beta", r.local.beta},
                {"beta_err", r.local.beta_err},   {"sigma_c", r.local.sigma_c},     {"sigma_c_err", r.local.sigma_c_err},
                {"chi2", r.local.chi2},           {"dof", r.local.dof},             {"reduced_chi2", r.local.reduced_chi2},
                {"with_sigma_c", r.local.with_sigma_c}, {"valid", r.local.valid},
                {"invalid", r.local.invalid},     {"kappa_at_bound", r.local.kappa_at_bound},
                {"beta_at_bound", r.local.beta_at_bound}};
  return j;
}

void write_files(const std::string& dir, const analysis::RheologyFit& r) {
  const auto folder = std::filesystem::path(dir) / "analysis";
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  {
    const auto path = folder / "rheology.csv";
    std::ofstream out(path);
    if (!out) throw InputError(path.string() + ": cannot write the file");
    const auto s = summary(r);
    out << "# h_source " << r.plug.h_source << " (analysis/plug_width.hpp); *_valid: 0 = degenerate fit (parameter at "
           "its bound 0, relative error above 1 or not converged), Omega is then nan\n";
    for (std::size_t i = 0; i < s.size(); ++i) out << (i ? "," : "") << s[i].first;
    out << '\n';
    for (std::size_t i = 0; i < s.size(); ++i) out << (i ? "," : "") << format_number(s[i].second);
    out << '\n';
    if (!out) throw InputError(path.string() + ": write failed");
  }
  {
    const auto path = folder / "rheology_fit.csv";
    std::ofstream out(path);
    if (!out) throw InputError(path.string() + ": cannot write the file");
    out << "z,vx,vx_err,bagnold,modified\n";
    for (std::size_t i = 0; i < r.z.size(); ++i)
      out << format_number(r.z[i]) << ',' << format_number(r.vx[i]) << ',' << format_number(r.vx_err[i]) << ',' << format_number(r.bagnold_v[i]) << ','
          << format_number(r.modified_v[i]) << '\n';
    if (!out) throw InputError(path.string() + ": write failed");
  }
}

void print(const std::string& dir, const analysis::RheologyFit& r) {
  const char* from = r.plug.h_source == "phi"     ? "surface - w_phi"
                     : r.plug.h_source == "shear" ? "surface - w_shear, no volume-fraction step"
                                                  : "the surface, no step and no shear";
  std::printf("%s: flowing layer 0 < z < h = %.3f (%s), c = rho g sin(theta) = %.5g (mean phi %.4f)\n", dir.c_str(),
              r.h, from, r.c, r.phi_mean);
  std::printf("  Bagnold           kappa = %.5g +- %.2g                      chi2 = %.5g (dof %d)\n", r.bagnold_kappa,
              r.bagnold_kappa_err, r.bagnold.chi2, r.bagnold.dof);
  std::printf("  modified Bagnold  kappa = %.5g +- %.2g  beta = %.5g +- %.2g  chi2 = %.5g (dof %d)%s\n", r.kappa,
              r.kappa_err, r.beta, r.beta_err, r.modified.chi2, r.modified.dof,
              r.kappa_at_bound ? "  (kappa at its bound 0: the data prefer a viscous law)"
              : r.beta_at_bound ? "  (beta at its bound 0: the data prefer beta <= 0)"
                                : "");
  std::printf("  local law         kappa = %.5g +- %.2g  beta = %.5g +- %.2g  sigma_c = %.5g +- %.2g  chi2 = %.5g (dof %d)\n",
              r.local.kappa, r.local.kappa_err, r.local.beta, r.local.beta_err, r.local.sigma_c, r.local.sigma_c_err,
              r.local.chi2, r.local.dof);
  for (int k = 0; k < 3; ++k)
    std::printf("  Omega(z = %.2f) = %.4g +- %.2g  (gdot %.4g)\n", r.omega_z[k], r.omega[k], r.omega_err[k],
                r.omega_gdot[k]);
  if (!r.bagnold_valid) std::printf("  warning: Bagnold fit not valid: %s\n", r.bagnold_invalid.c_str());
  if (!r.modified_valid)
    std::printf("  warning: modified Bagnold fit not valid (%s): Omega not reported\n", r.modified_invalid.c_str());
  if (!r.local.valid) std::printf("  warning: local-law fit not valid: %s\n", r.local.invalid.c_str());
}

}  // namespace

Command add_rheology(CLI::App& cmd) {
  auto options = std::make_shared<analysis::RheologyOptions>();
  auto no_sigma_c = std::make_shared<bool>(false);
  cmd.add_flag("--no-sigma-c", *no_sigma_c, "local-law fit without the constant sigma_c term");
  cmd.add_option("--min-shear-rate", options->min_shear_rate,
                 "per tau: a layer whose largest shear rate is below this is at rest, and is not fitted (exit 2)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd.add_option("--shear-fraction", options->plug.shear_fraction,
                 "as for `plug` (changes h only when there is no volume-fraction step)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  return [options, no_sigma_c](const CommonOptions& common) {
    options->fit_sigma_c = !*no_sigma_c;
    nlohmann::json runs = nlohmann::json::array();
    try {
      for (const auto& dir : common.dirs) {
        const analysis::RheologyFit r = analysis::fit_rheology(dir, *options);
        write_files(dir, r);
        if (common.json)
          runs.push_back(to_json(dir, r));
        else
          print(dir, r);
      }
    } catch (const InputError& e) {
      std::fflush(stdout);
      std::cerr << "plugflow-analyze rheology: " << e.what() << "\n";
      return 2;
    }
    if (common.json) std::cout << (runs.size() == 1 ? runs[0] : nlohmann::json{{"runs", runs}}).dump(2) << "\n";
    return 0;
  };
}

}  // namespace plugflow::analyze

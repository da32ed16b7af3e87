// plugflow-analyze plug DIR... [--shear-fraction F] [--json] (SPEC 4, 5):
// plug width from the volume-fraction step and from the shear rate, against
// the prediction of paper eq. 10. Reads DIR/analysis/profiles.csv and
// DIR/scene.toml, writes DIR/analysis/plug.csv (one header row, one row).
// h_source says where h comes from: phi (the step), shear (no step: surface
// - w_shear) or surface (neither); see analysis/plug_width.hpp.
// Prints one row per run; --json prints one object: the keys below for one
// DIR, {"runs": [ {...}, ... ]} for several. Unmeasurable values are null.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "analysis/plug_width.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"

namespace plugflow::analyze {

namespace {

nlohmann::json to_json(const std::string& dir, const analysis::PlugWidth& p) {
  return {{"dir", dir},
          {"w_phi", p.w_phi},
          {"w_phi_err", p.w_phi_err},
          {"w_shear", p.w_shear},
          {"w_predicted", p.w_predicted},
          {"surface", p.surface},
          {"h", p.h},
          {"h_source", p.h_source},
          {"step_found", p.step_found},
          {"shear_found", p.shear_found},
          {"z0", p.z0},
          {"z0_err", p.z0_err},
          {"step_width", p.step_width},
          {"phi_below", p.step_low},
          {"phi_above", p.step_high},
          {"phi_bulk", p.phi_bulk},
          {"z_shear", p.z_shear},
          {"gdot_max", p.gdot_max},
          {"gdot_max_err", p.gdot_max_err},
          {"z_gdot_max", p.z_gdot_max},
          {"shear_fraction", p.shear_fraction}};
}

void write_csv(const std::string& dir, const analysis::PlugWidth& p) {
  const auto path = std::filesystem::path(dir) / "analysis" / "plug.csv";
  std::error_code ec;
  std::filesystem::create_directories(path.parent_path(), ec);
  std::ofstream out(path);
  if (!out) throw InputError(path.string() + ": cannot write the file");
  out << "# h_source " << p.h_source << ": h = "
      << (p.h_source == "phi" ? "surface - w_phi" : p.h_source == "shear" ? "surface - w_shear (no volume-fraction step)"
                                                                          : "surface (no step, no resolved shear)")
      << "\n";
  out << "w_phi,w_phi_err,w_shear,w_predicted,surface,h,step_found,z0,z0_err,step_width,phi_below,phi_above,phi_bulk,"
         "z_shear,gdot_max,shear_fraction,shear_found,z_gdot_max,gdot_max_err\n";
  out << format_number(p.w_phi) << ',' << format_number(p.w_phi_err) << ',' << format_number(p.w_shear) << ',' << format_number(p.w_predicted) << ','
      << format_number(p.surface) << ',' << format_number(p.h) << ',' << (p.step_found ? 1 : 0) << ',' << format_number(p.z0) << ','
      << format_number(p.z0_err) << ',' << format_number(p.step_width) << ',' << format_number(p.step_low) << ',' << format_number(p.step_high) << ','
      << format_number(p.phi_bulk) << ',' << format_number(p.z_shear) << ',' << format_number(p.gdot_max) << ',' << format_number(p.shear_fraction) << ','
      << (p.shear_found ? 1 : 0) << ',' << format_number(p.z_gdot_max) << ',' << format_number(p.gdot_max_err) << '\n';
  if (!out) throw InputError(path.string() + ": write failed");
}

}  // namespace

Command add_plug(CLI::App& cmd) {
  auto options = std::make_shared<analysis::PlugOptions>();
  cmd.add_option("--shear-fraction", options->shear_fraction,
                 "w_shear: height above which gdot stays below this fraction of its maximum")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  cmd.add_option("--surface-margin", options->surface_margin, "d below the free surface left out of the step fit")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd.add_option("--base-margin", options->base_margin, "d above the base left out of the step fit")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  return [options](const CommonOptions& common) {
    nlohmann::json runs = nlohmann::json::array();
    try {
      if (!common.json)
        std::printf("%-30s %10s %10s %10s %12s %10s %10s %8s\n", "dir", "w_phi", "w_phi_err", "w_shear", "w_predicted",
                    "surface", "h", "h_from");
      for (const auto& dir : common.dirs) {
        const analysis::PlugWidth p = analysis::measure_plug(dir, *options);
        write_csv(dir, p);
        if (common.json)
          runs.push_back(to_json(dir, p));
        else
          std::printf("%-30s %10.3f %10.3f %10.3f %12.3f %10.3f %10.3f %8s%s\n", dir.c_str(), p.w_phi, p.w_phi_err,
                      p.w_shear, p.w_predicted, p.surface, p.h, p.h_source.c_str(),
                      p.step_found ? ""
                      : p.shear_found ? "  (no volume-fraction step: h = surface - w_shear)"
                                      : "  (no volume-fraction step and no shear above 3 sigma, as at rest: h = surface)");
      }
    } catch (const InputError& e) {
      std::cout.flush();
      std::cerr << "plugflow-analyze plug: " << e.what() << "\n";
      return 2;
    }
    if (common.json) std::cout << (runs.size() == 1 ? runs[0] : nlohmann::json{{"runs", runs}}).dump(2) << "\n";
    return 0;
  };
}

}  // namespace plugflow::analyze

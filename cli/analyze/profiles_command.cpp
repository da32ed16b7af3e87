// plugflow-analyze profiles DIR... [--from T] [--to T] [--unsteady] [--bin B] [--blocks N]
//   [--steady-window T ...] [--json]
// (SPEC 4, 5): height profiles of phi, v, gdot, T, coordination and stress
// from DIR/dump.h5 over a time window, with block-averaged errors and the
// momentum balance (theta, g from DIR/scene.toml).
// The window: --from/--to when given (either one; the other end open: the
// tilt, the last frame); else the steady window of the kinetic-energy test
// (analysis/steady_state.hpp, thresholds --steady-*), and a run that is not
// steady is an error (exit 2) unless --unsteady asks for the whole flow
// from the tilt to the last frame. Writes
// DIR/analysis/profiles.csv (conventions: analysis/profiles.hpp). Prints one
// line per run; --json prints one object: the keys below for one DIR,
// {"runs": [ {...}, ... ]} for several. NaN values are null.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "analysis/dump_reader.hpp"
#include "analysis/profiles.hpp"
#include "analysis/steady_state.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analyze {

namespace {

struct ProfilesCli {
  std::optional<double> from, to;
  double bin = 1.0;
  std::size_t blocks = 5;
  bool unsteady = false;
  SteadyTestOptions test;
};

nlohmann::json to_json(const std::string& dir, const std::string& csv, const analysis::Profiles& p) {
  nlohmann::json columns = nlohmann::json::object();
  for (std::size_t c = 0; c < p.names.size(); ++c) columns[p.names[c]] = p.columns[c];
  nlohmann::json names = p.names;
  return {{"dir", dir},
          {"csv", csv},
          {"window",
           {{"from", p.from},
            {"to", p.to},
            {"rule", p.from_rule},
            {"first_step", p.first_step},
            {"last_step", p.last_step},
            {"first_time", p.first_time},
            {"last_time", p.last_time}}},
          {"frames", p.frames},
          {"blocks", p.blocks},
          {"bin", p.bin},
          {"slabs", p.slabs()},
          {"gdot_method", analysis::kGdotMethod},
          {"theta_deg", p.angle_deg},
          {"g", p.g},
          {"column_names", names},
          {"columns", columns},
          {"momentum_balance",
           {{"residual_xz", p.residual_xz}, {"residual_zz", p.residual_zz}, {"slabs", p.residual_slabs}}}};
}

}  // namespace

Command add_profiles(CLI::App& cmd) {
  auto options = std::make_shared<ProfilesCli>();
  cmd.add_option("--from", options->from,
                 "window start, tau (default: the steady window; with --to alone: the tilt)");
  cmd.add_option("--to", options->to, "window end, tau (default: the steady window; with --from alone: the last frame)");
  cmd.add_flag("--unsteady", options->unsteady,
               "without --from/--to: average the whole flow, from the tilt to the last frame, even if the run is not "
               "steady");
  add_steady_test_options(cmd, options->test, "steady-");
  cmd.add_option("--bin", options->bin, "slab thickness, d")->capture_default_str()->check(CLI::PositiveNumber);
  cmd.add_option("--blocks", options->blocks, "blocks for the error bars (fewer if fewer frames)")
      ->capture_default_str()
      ->check(CLI::Range(std::size_t{1}, std::size_t{100000}));
  return [options](const CommonOptions& common) {
    nlohmann::json runs = nlohmann::json::array();
    try {
      for (const auto& dir : common.dirs) {
        namespace fs = std::filesystem;
        const fs::path scene_path = fs::path(dir) / "scene.toml";
        if (!fs::exists(scene_path))
          throw InputError(scene_path.string() +
                           ": no such file (expected the run's scene, for theta and g of the momentum balance)");
        const Scene scene = read_scene(scene_path.string()).scene;
        analysis::ProfileOptions o;
        o.from = options->from;
        o.to = options->to;
        const analysis::DumpReader dump(dir);  // first: says what the dump lacks
        std::string window_rule;
        if (!o.from && !o.to && !options->unsteady) {
          const analysis::SteadyTest test = options->test.for_run(dir);
          const analysis::SteadyResult r = analysis::classify_run(dir, test);
          analysis::require_steady(r, dir,
                                   "profiles average the steady window by default: give the window with --from/--to, "
                                   "or pass --unsteady to average the whole flow");
          o.from = r.t0;
          o.to = r.t1;
          window_rule = "steady window of the kinetic-energy test (" + test.describe() + ")";
        }
        o.bin = options->bin;
        o.blocks = options->blocks;
        o.angle_deg = scene.angle_deg;
        o.g = scene.g;
        analysis::Profiles p = analysis::compute_profiles(dump, o);
        if (!window_rule.empty()) p.from_rule = window_rule;
        const fs::path out_dir = fs::path(dir) / "analysis";
        std::error_code ec;
        fs::create_directories(out_dir, ec);
        if (ec) throw InputError(out_dir.string() + ": cannot create the folder: " + ec.message());
        const std::string csv = (out_dir / "profiles.csv").string();
        analysis::write_profiles_csv(p, csv);
        if (common.json)
          runs.push_back(to_json(dir, csv, p));
        else
          std::printf("%s: %zu frames, t = %.6g..%.6g, %zu slabs of %.6g d -> %s; momentum balance residual xz %.3g, "
                      "zz %.3g\n",
                      dir.c_str(), p.frames, p.first_time, p.last_time, p.slabs(), p.bin, csv.c_str(), p.residual_xz,
                      p.residual_zz);
      }
    } catch (const InputError& e) {
      std::cout.flush();
      std::cerr << "plugflow-analyze profiles: " << e.what() << "\n";
      return 2;
    }
    if (common.json) std::cout << (runs.size() == 1 ? runs[0] : nlohmann::json{{"runs", runs}}).dump() << "\n";
    return 0;
  };
}

}  // namespace plugflow::analyze

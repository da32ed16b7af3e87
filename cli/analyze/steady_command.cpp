// plugflow-analyze steady DIR... [--window T] [--sigmas S] [--tolerance F]
//   [--rest-energy E] [--blocks N] [--min-windows K] [--accel-ratio R] [--json]
// Classifies each run (no_flow, steady, unstable, undetermined) from its
// kinetic-energy series after the tilt (analysis/steady_state.hpp), prints
// the class, the window, the statistics and the test with its thresholds
// (defaults: the run's scene.toml [steady], as run.until_steady used them),
// and writes DIR/analysis/steady.csv (one row). An undetermined run (too
// short, still relaxing) is not an error here: exit 0. Exit 2 on bad input.
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include "analysis/steady_state.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analyze {

// Shared with the other commands that classify runs (profiles, contacts,
// phase): the test's options; defaults from each run's scene.toml [steady].
void add_steady_test_options(CLI::App& cmd, SteadyTestOptions& o, const std::string& prefix) {
  const std::string p = "--" + prefix;
  const analysis::SteadyTest d;
  const auto dflt = [](const std::string& v) { return " (default: the run's scene.toml [steady] value, else " + v + ")"; };
  const auto num = [](double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  };
  o.given = d;
  o.window = cmd.add_option(p + "window", o.given.window, "steady-state window, tau" + dflt(num(d.window)));
  o.sigmas = cmd.add_option(p + "sigmas", o.given.sigmas,
                            "a trend is significant at this many standard errors" + dflt(num(d.sigmas)));
  o.tolerance = cmd.add_option(p + "tolerance", o.given.tolerance,
                               "relative change across a window that counts as none" + dflt(num(d.tolerance)));
  o.rest_energy = cmd.add_option(p + "rest-energy", o.given.rest_energy,
                                 "kinetic energy per grain below which grains are at rest, m g d" + dflt(num(d.rest_energy)));
  o.blocks = cmd.add_option(p + "blocks", o.given.blocks,
                            "blocks per window for the autocorrelation-safe errors" + dflt(num(d.blocks)));
  o.min_windows = cmd.add_option(p + "min-windows", o.given.min_windows,
                                 "flow shorter than this many windows is undetermined" + dflt(num(d.min_windows)));
  o.accel_ratio = cmd.add_option(p + "accel-ratio", o.given.accel_ratio,
                                 "growth counts as slowing (not unstable) if the last window's slope is significantly "
                                 "below this times the window before's" +
                                     dflt(num(d.accel_ratio)));
}

analysis::SteadyTest SteadyTestOptions::for_run(const std::string& dir) const {
  analysis::SteadyTest t;
  const std::filesystem::path scene_path = std::filesystem::path(dir) / "scene.toml";
  if (std::filesystem::exists(scene_path)) {
    t = analysis::steady_test_of(read_scene(scene_path.string()).scene);
  }
  const auto given_on_line = [](const CLI::Option* opt) { return opt != nullptr && opt->count() > 0; };
  if (given_on_line(window)) t.window = given.window;
  if (given_on_line(sigmas)) t.sigmas = given.sigmas;
  if (given_on_line(tolerance)) t.tolerance = given.tolerance;
  if (given_on_line(rest_energy)) t.rest_energy = given.rest_energy;
  if (given_on_line(blocks)) t.blocks = given.blocks;
  if (given_on_line(min_windows)) t.min_windows = given.min_windows;
  if (given_on_line(accel_ratio)) t.accel_ratio = given.accel_ratio;
  return t;
}

namespace {

nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

nlohmann::json to_json(const std::string& dir, const analysis::SteadyResult& r, const analysis::SteadyTest& t) {
  return {{"dir", dir},
          {"class", analysis::to_string(r.cls)},
          {"t0", number(r.t0)},
          {"t1", number(r.t1)},
          {"windows", number(r.windows)},
          {"samples", r.samples},
          {"ke_mean", number(r.mean)},
          {"ke_mean_err", number(r.mean_err)},
          {"slope", number(r.slope)},
          {"slope_err", number(r.slope_err)},
          {"relative_change", number(r.relative_change)},
          {"significance", number(r.significance)},
          {"t_start", number(r.t_start)},
          {"t_end", number(r.t_end)},
          {"correlation_time", number(r.correlation_time)},
          {"warning", r.warning},
          {"message", r.message},
          {"test", r.test},
          {"thresholds",
           {{"window", t.window},
            {"sigmas", t.sigmas},
            {"tolerance", t.tolerance},
            {"rest_energy", t.rest_energy},
            {"blocks", t.blocks},
            {"min_windows", t.min_windows},
            {"accel_ratio", t.accel_ratio}}}};
}

std::string csv_quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

void write_csv(const std::string& dir, const analysis::SteadyResult& r, const analysis::SteadyTest& t) {
  const std::filesystem::path folder = std::filesystem::path(dir) / "analysis";
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  const std::string path = (folder / "steady.csv").string();
  std::ofstream out(path);
  if (!out) throw InputError(path + ": cannot write");
  out << std::setprecision(10);
  out << "class,t0,t1,windows,samples,ke_mean,ke_mean_err,slope,slope_err,relative_change,significance,t_start,t_end,"
         "correlation_time,window,sigmas,tolerance,rest_energy,blocks,min_windows,accel_ratio,message,warning\n";
  out << analysis::to_string(r.cls) << ',' << r.t0 << ',' << r.t1 << ',' << r.windows << ',' << r.samples << ','
      << r.mean << ',' << r.mean_err << ',' << r.slope << ',' << r.slope_err << ',' << r.relative_change << ','
      << r.significance << ',' << r.t_start << ',' << r.t_end << ',' << r.correlation_time << ',' << t.window << ',' << t.sigmas << ','
      << t.tolerance << ',' << t.rest_energy << ',' << t.blocks << ',' << t.min_windows << ',' << t.accel_ratio
      << ',' << csv_quote(r.message) << ',' << csv_quote(r.warning) << '\n';
  if (!out) throw InputError(path + ": cannot write");
}

void print_text(const std::string& dir, const analysis::SteadyResult& r) {
  std::cout << std::setprecision(5);
  std::cout << dir << ": " << analysis::to_string(r.cls) << "\n";
  std::cout << "  flow after the tilt: t = " << r.t_start << " to " << r.t_end << " tau\n";
  std::cout << "  window: [" << r.t0 << ", " << r.t1 << "] tau (" << r.windows << " windows, " << r.samples
            << " samples)\n";
  std::cout << "  KE per grain: " << r.mean << " +- " << r.mean_err << " m g d; slope " << r.slope << " +- "
            << r.slope_err << " per tau (" << r.significance << " sigma); change across the window "
            << 100 * r.relative_change << "%\n";
  std::cout << "  " << r.message << "\n";
  if (!r.warning.empty()) std::cout << "  warning: " << r.warning << "\n";
  std::cout << "  test: " << r.test << "\n";
}

}  // namespace

Command add_steady(CLI::App& cmd) {
  auto options = std::make_shared<SteadyTestOptions>();
  add_steady_test_options(cmd, *options);
  return [options](const CommonOptions& common) {
    try {
      nlohmann::json runs = nlohmann::json::array();
      for (const std::string& dir : common.dirs) {
        const analysis::SteadyTest test = options->for_run(dir);
        const analysis::SteadyResult r = analysis::classify_run(dir, test);
        write_csv(dir, r, test);
        if (common.json) runs.push_back(to_json(dir, r, test));
        else print_text(dir, r);
      }
      if (common.json) {
        if (runs.size() == 1) std::cout << runs[0].dump(2) << "\n";
        else std::cout << nlohmann::json{{"runs", runs}}.dump(2) << "\n";
      }
      return 0;
    } catch (const std::exception& e) {
      std::cerr << "plugflow-analyze steady: " << e.what() << "\n";
      return 2;
    }
  };
}

}  // namespace plugflow::analyze

// plugflow-analyze phase DIR... [--out FILE] [steady-test options] [--json]
// One row per run: theta, A, H, steady-state class, mean velocity; written
// to the first DIR's analysis/phase.csv (or --out FILE), and a pivot table
// (theta rows x A columns, class letters) printed.
//  - H: pile.count (pi/6) / (0.58 lx ly) for pile scenes (SPEC 2: volume
//    fraction 0.58); for imported grains the highest mobile grain centre in
//    the first dump frame at or after the tilt (from z = 0 of the file).
//  - Mean velocity: mean vx of the mobile grains (all of equal mass) over
//    the dump frames in the steady window if the run is steady, else over
//    the last 10% of the flow (the last frame if none falls there); its
//    error is the spread of the per-frame means over sqrt(frames).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <numbers>
#include <set>
#include <sstream>

#include "analysis/observables_reader.hpp"
#include "analysis/steady_state.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace plugflow::analyze {

namespace {

struct PhaseRow {
  std::string dir;
  double theta = 0, A = 0, H = 0;
  std::string H_source;
  analysis::SteadyResult steady;
  double vx = NAN, vx_err = NAN, vx_t0 = NAN, vx_t1 = NAN;
  std::size_t vx_frames = 0;
};

char letter(analysis::SteadyClass c) {
  switch (c) {
    case analysis::SteadyClass::no_flow: return 'n';
    case analysis::SteadyClass::steady: return 's';
    case analysis::SteadyClass::unstable: return 'u';
    case analysis::SteadyClass::undetermined: break;
  }
  return '?';
}

PhaseRow analyse(const std::string& dir, const analysis::SteadyTest& test) {
  const std::string scene_path = (std::filesystem::path(dir) / "scene.toml").string();
  if (!std::filesystem::exists(scene_path)) throw InputError(scene_path + ": no such file (expected a run directory)");
  const Scene scene = read_scene(scene_path).scene;
  const std::string dump = (std::filesystem::path(dir) / "dump.h5").string();
  PhaseRow row;
  row.dir = dir;
  row.theta = scene.angle_deg;
  row.A = scene.contact.cohesion_A;
  const analysis::RunSeries series = analysis::read_run_series(dir);
  row.steady = analysis::classify_steady(series.time, series.kinetic_per_grain, test);

  const analysis::FrameIndex frames = analysis::read_frame_index(dump);
  if (scene.pile_count > 0) {
    row.H = static_cast<double>(scene.pile_count) * (std::numbers::pi / 6.0) / (0.58 * scene.lx * scene.ly);
    row.H_source = "pile";
  } else {
    std::size_t f = 0;
    while (f < frames.frames() && frames.time[f] < series.t_tilt) ++f;
    if (f == frames.frames()) throw InputError(dump + ": no frame after the tilt to measure the height H from");
    const analysis::GrainFrame g = analysis::read_grain_frame(dump, f, true, false);
    double top = -INFINITY;
    for (std::size_t i = 0; i < g.grains(); ++i)
      if (!g.frozen[i]) top = std::max(top, g.position[3 * i + 2]);
    row.H = top;
    row.H_source = "dump";
  }

  // Frames for the velocity.
  const double t_end = series.time.empty() ? series.t_tilt : series.time.back();
  double lo = t_end - 0.1 * (t_end - series.t_tilt), hi = t_end;
  if (row.steady.cls == analysis::SteadyClass::steady) lo = row.steady.t0, hi = row.steady.t1;
  const double eps = 1e-9 * std::max(1.0, std::abs(t_end));
  std::vector<std::size_t> use;
  for (std::size_t f = 0; f < frames.frames(); ++f)
    if (frames.time[f] >= lo - eps && frames.time[f] <= hi + eps) use.push_back(f);
  if (use.empty() && frames.frames() > 0 && frames.time.back() >= series.t_tilt - eps) use.push_back(frames.frames() - 1);
  std::vector<double> means;
  for (std::size_t f : use) {
    const analysis::GrainFrame g = analysis::read_grain_frame(dump, f, false, true);
    double sum = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < g.grains(); ++i)
      if (!g.frozen[i]) sum += g.velocity[3 * i], ++n;
    if (n > 0) means.push_back(sum / static_cast<double>(n));
  }
  if (!means.empty()) {
    double m = 0;
    for (double v : means) m += v;
    m /= static_cast<double>(means.size());
    row.vx = m;
    row.vx_frames = means.size();
    row.vx_t0 = frames.time[use.front()];
    row.vx_t1 = frames.time[use.back()];
    if (means.size() > 1) {
      double s = 0;
      for (double v : means) s += (v - m) * (v - m);
      row.vx_err = std::sqrt(s / static_cast<double>(means.size() - 1) / static_cast<double>(means.size()));
    }
  }
  return row;
}

nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

}  // namespace

Command add_phase(CLI::App& cmd) {
  auto test = std::make_shared<SteadyTestOptions>();
  auto out_file = std::make_shared<std::string>();
  add_steady_test_options(cmd, *test);
  cmd.add_option("--out", *out_file, "CSV to write (default: the first DIR's analysis/phase.csv)");
  return [test, out_file](const CommonOptions& common) {
    try {
      std::vector<PhaseRow> rows;
      for (const std::string& dir : common.dirs) rows.push_back(analyse(dir, test->for_run(dir)));

      std::string path = *out_file;
      if (path.empty()) {
        const std::filesystem::path folder = std::filesystem::path(common.dirs.front()) / "analysis";
        std::error_code ec;
        std::filesystem::create_directories(folder, ec);
        path = (folder / "phase.csv").string();
      }
      std::ofstream csv(path);
      if (!csv) throw InputError(path + ": cannot write");
      csv << std::setprecision(10);
      csv << "dir,theta,A,H,H_source,class,vx,vx_err,vx_frames,vx_t0,vx_t1,t0,t1\n";
      for (const PhaseRow& r : rows)
        csv << '"' << r.dir << "\"," << r.theta << ',' << r.A << ',' << r.H << ',' << r.H_source << ','
            << analysis::to_string(r.steady.cls) << ',' << r.vx << ',' << r.vx_err << ',' << r.vx_frames << ','
            << r.vx_t0 << ',' << r.vx_t1 << ',' << r.steady.t0 << ',' << r.steady.t1 << '\n';
      if (!csv) throw InputError(path + ": cannot write");

      // Pivot: theta rows x A columns; several runs in one cell show all letters.
      std::set<double> thetas, As;
      std::map<std::pair<double, double>, std::string> cells;
      for (const PhaseRow& r : rows) {
        thetas.insert(r.theta);
        As.insert(r.A);
        cells[{r.theta, r.A}] += letter(r.steady.cls);
      }
      if (common.json) {
        nlohmann::json runs = nlohmann::json::array();
        for (const PhaseRow& r : rows)
          runs.push_back({{"dir", r.dir}, {"theta", r.theta}, {"A", r.A}, {"H", number(r.H)},
                          {"H_source", r.H_source}, {"class", analysis::to_string(r.steady.cls)},
                          {"vx", number(r.vx)}, {"vx_err", number(r.vx_err)}, {"vx_frames", r.vx_frames},
                          {"vx_t0", number(r.vx_t0)}, {"vx_t1", number(r.vx_t1)}, {"t0", number(r.steady.t0)},
                          {"t1", number(r.steady.t1)}, {"message", r.steady.message},
                          {"warning", r.steady.warning}, {"test", r.steady.test}});
        nlohmann::json table = nlohmann::json::array();
        for (double th : thetas) {
          nlohmann::json line = nlohmann::json::array();
          for (double a : As) {
            const auto it = cells.find({th, a});
            line.push_back(it == cells.end() ? "." : it->second);
          }
          table.push_back(line);
        }
        std::cout << nlohmann::json{{"runs", runs},
                                    {"csv", path},
                                    {"pivot", {{"theta", thetas}, {"A", As}, {"cells", table}}},
                                    {"test", rows.front().steady.test}}
                         .dump(2)
                  << "\n";
        return 0;
      }
      std::cout << std::setprecision(5);
      for (const PhaseRow& r : rows)
        std::cout << r.dir << ": theta " << r.theta << " deg, A " << r.A << ", H " << r.H << " (" << r.H_source
                  << "), " << analysis::to_string(r.steady.cls) << ", vx " << r.vx << " +- " << r.vx_err << " over "
                  << r.vx_frames << " frames\n"
                  << (r.steady.warning.empty() ? "" : "  warning: " + r.steady.warning + "\n");
      std::cout << "\nclass by theta (rows, deg) and A (columns, m g d): n no_flow, s steady, u unstable, "
                   "? undetermined, . no run\n";
      std::cout << std::setw(8) << "theta\\A";
      for (double a : As) std::cout << std::setw(8) << a;
      std::cout << "\n";
      for (double th : thetas) {
        std::cout << std::setw(8) << th;
        for (double a : As) {
          const auto it = cells.find({th, a});
          std::cout << std::setw(8) << (it == cells.end() ? std::string(".") : it->second);
        }
        std::cout << "\n";
      }
      std::cout << "\nwritten: " << path << "\ntest (each run's scene.toml [steady], overridden by the options given; the first run's): "
                << rows.front().steady.test << "\n";
      return 0;
    } catch (const std::exception& e) {
      std::cerr << "plugflow-analyze phase: " << e.what() << "\n";
      return 2;
    }
  };
}

}  // namespace plugflow::analyze

// Steady-state classifier (analysis/steady_state.hpp) on synthetic kinetic
// energy series, the observables reader on a synthetic dump, and the
// `plugflow-analyze steady` / `phase` commands end to end.
#include <doctest/doctest.h>

#include "cli_runner.hpp"

#include <cmath>
#include <nlohmann/json.hpp>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "analysis/observables_reader.hpp"
#include "analysis/steady_state.hpp"
#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "io/h5md_writer.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

namespace fs = std::filesystem;
using plugflow::analysis::SteadyClass;
using plugflow::analysis::SteadyResult;
using plugflow::analysis::SteadyTest;
using plugflow::analysis::classify_steady;

namespace {

struct Series {
  std::vector<double> t, e;
};

// f(t) plus AR(1) noise of standard deviation `noise` and correlation time
// `corr` (tau), sampled every dt from 0 to t_end.
template <class F>
Series make(double t_end, double dt, F f, double noise = 0.0, double corr = 0.5, unsigned seed = 7) {
  Series s;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const double a = std::exp(-dt / corr);
  double x = 0;
  for (int i = 0; i * dt <= t_end + 1e-12; ++i) {
    x = a * x + std::sqrt(1 - a * a) * normal(rng);
    const double t = i * dt;
    s.t.push_back(t);
    s.e.push_back(f(t) + noise * x);
  }
  return s;
}

SteadyResult classify(const Series& s, const SteadyTest& test = SteadyTest{}) {
  return classify_steady(s.t, s.e, test);
}

using plugflow::testing::ScratchDir;

// A run directory: scene.toml (pile scene) and dump.h5 with `frames` frames
// of n grains (the first `frozen` frozen) moving with vx = frame velocity,
// and observables rows: angle 0 up to t_tilt, then angle; KE from series.
void write_run(const fs::path& dir, const Series& ke_per_grain, double t_tilt, double angle, std::size_t n,
               std::size_t frozen, double A = 0.0) {
  plugflow::Scene scene;
  scene.pile_count = static_cast<std::int64_t>(n - frozen);
  scene.angle_deg = angle;
  scene.contact.cohesion_A = A;
  scene.lx = 10;
  scene.ly = 10;
  {
    std::ofstream out(dir / "scene.toml");
    out << plugflow::scene_to_toml(scene);
  }
  plugflow::Box box{10.0, 10.0};
  plugflow::H5mdWriter w((dir / "dump.h5").string(), box, n);
  plugflow::GrainStore g;
  for (std::size_t i = 0; i < n; ++i)
    g.add(static_cast<std::int64_t>(i + 1), 0.5 + static_cast<double>(i % 9), 0.5 + static_cast<double>(i / 9 % 9),
          1.0 + static_cast<double>(i), 0.5, 1.0, i < frozen);
  const std::vector<double> virial(9 * n, 0.0);
  const double dt = ke_per_grain.t[1] - ke_per_grain.t[0];
  std::size_t next_frame = 0;
  for (std::size_t r = 0; r < ke_per_grain.t.size(); ++r) {
    const double t = t_tilt + ke_per_grain.t[r];
    const std::int64_t step = static_cast<std::int64_t>(std::llround(t / dt));
    plugflow::Observables o;
    o.step = step;
    o.time = t;
    o.angle_deg = r == 0 ? 0.0 : angle;
    o.kinetic_translational = 0.75 * ke_per_grain.e[r] * static_cast<double>(n - frozen);
    o.kinetic_rotational = 0.25 * ke_per_grain.e[r] * static_cast<double>(n - frozen);
    if (r % 50 == 0) {
      for (std::size_t i = 0; i < n; ++i) g.vx[i] = i < frozen ? 0.0 : 2.0 + 0.001 * static_cast<double>(next_frame);
      w.write_frame(step, t, g, virial);
      ++next_frame;
    }
    w.write_observables(o);
  }
  w.close();
}

int run_analyze(const std::string& args, std::string* output) {
  const plugflow::testing::CommandResult r = plugflow::testing::run_analyze(args);
  *output = r.output;
  return r.status;
}

}  // namespace

TEST_CASE("analysis steady: relaxation to a plateau with correlated noise is steady, window excludes the transient") {
  // KE = 0.5 (1 - exp(-t/10)) + 2% noise (correlation time 0.5 tau), 200 tau.
  const Series s = make(200.0, 0.05, [](double t) { return 0.5 * (1 - std::exp(-t / 10.0)); }, 0.01);
  const SteadyResult r = classify(s);
  INFO(r.message);
  CHECK(r.cls == SteadyClass::steady);
  CHECK(r.t1 == doctest::Approx(200.0));
  // Whole windows of 20 tau stepped back from the end: the transient (still
  // 2% low at t = 40) must be cut, and at least 3 windows kept.
  CHECK(r.t0 >= 20.0);
  CHECK(r.t0 <= 140.0 + 1e-9);
  CHECK(std::fmod(200.0 - r.t0 + 1e-6, 20.0) < 1e-3);
  CHECK(r.mean == doctest::Approx(0.5).epsilon(0.01));
  CHECK(r.mean_err > 0);
  CHECK(r.mean_err < 0.005);
  CHECK(std::abs(r.slope) < 3 * r.slope_err + 0.05 * r.mean / (r.t1 - r.t0));
  CHECK(r.test.find("window 20 tau") != std::string::npos);
  CHECK(r.test.find("3 sigma") != std::string::npos);
  CHECK(r.test.find("5%") != std::string::npos);
  CHECK_NOTHROW(plugflow::analysis::require_steady(r, "run"));
  // Correlation time of the noise (0.5 tau) recovered (the sum stops at the
  // first negative autocorrelation, so it comes out somewhat low).
  CHECK(r.correlation_time == doctest::Approx(0.5).epsilon(0.4));
}

TEST_CASE("analysis steady: warns when blocks are not much longer than the correlation time") {
  const auto flat = [](double) { return 0.5; };
  const SteadyResult fast = classify(make(100.0, 0.05, flat, 0.01, 0.2));
  CHECK(fast.cls == SteadyClass::steady);
  CHECK(fast.correlation_time == doctest::Approx(0.2).epsilon(0.4));
  CHECK(fast.warning.empty());
  const SteadyResult slow = classify(make(100.0, 0.05, flat, 0.01, 2.0));
  CHECK(slow.correlation_time == doctest::Approx(2.0).epsilon(0.5));
  CHECK(slow.warning.find("correlation times") != std::string::npos);
  SteadyTest few;
  few.blocks = 3;
  few.window = 40;
  CHECK(classify(make(100.0, 0.05, flat, 0.01, 2.0), few).warning.empty());
}

TEST_CASE("analysis steady: a short transient is cut at a whole window") {
  // Noise-free: first 30 tau ramp up, then exactly flat to t = 100.
  const Series s = make(100.0, 0.1, [](double t) { return t < 30 ? 0.01 + t / 30.0 : 1.01; });
  const SteadyResult r = classify(s);
  INFO(r.message);
  CHECK(r.cls == SteadyClass::steady);
  // [40, 100] is flat (3 windows); [20, 100] holds part of the ramp, whose
  // trend (noise free, so significant) exceeds 5%.
  CHECK(r.t0 == doctest::Approx(40.0));
  CHECK(r.windows == doctest::Approx(3.0));
  CHECK(r.mean == doctest::Approx(1.01));
}

TEST_CASE("analysis steady: exponential decay to zero is no_flow") {
  const Series s = make(100.0, 0.05, [](double t) { return std::exp(-t / 5.0); });
  const SteadyResult r = classify(s);
  INFO(r.message);
  CHECK(r.cls == SteadyClass::no_flow);
  // Below 1e-4 from t = 5 ln(1e4) = 46.05 on.
  CHECK(r.t0 == doctest::Approx(46.05).epsilon(0.002));
  CHECK(r.t1 == doctest::Approx(100.0));
  CHECK(r.mean < 1e-4);
  CHECK_THROWS_AS(plugflow::analysis::require_steady(r, "run"), plugflow::InputError);
  try {
    plugflow::analysis::require_steady(r, "RUNDIR");
  } catch (const plugflow::InputError& e) {
    CHECK(std::string(e.what()).find("RUNDIR: the run never reached steady state") != std::string::npos);
  }
}

TEST_CASE("analysis steady: linear and quadratic growth are unstable") {
  const Series lin = make(100.0, 0.05, [](double t) { return 0.1 + 0.01 * t; }, 0.01);
  const SteadyResult a = classify(lin);
  INFO(a.message);
  CHECK(a.cls == SteadyClass::unstable);
  CHECK(a.slope == doctest::Approx(0.01).epsilon(0.1));
  CHECK(a.t0 == doctest::Approx(80.0).epsilon(0.001));
  const Series quad = make(100.0, 0.05, [](double t) { return 0.01 * t * t; }, 0.5);
  const SteadyResult b = classify(quad);
  INFO(b.message);
  CHECK(b.cls == SteadyClass::unstable);
  CHECK(b.slope == doctest::Approx(0.02 * 90).epsilon(0.05));
}

TEST_CASE("analysis steady: too short or too sparse runs are undetermined") {
  const Series s = make(30.0, 0.05, [](double) { return 0.5; }, 0.01);
  const SteadyResult r = classify(s);
  CHECK(r.cls == SteadyClass::undetermined);
  CHECK(r.message.find("too short") != std::string::npos);
  CHECK(r.message.find("40 tau") != std::string::npos);
  // The same run passes with a window of 10 tau.
  SteadyTest shorter;
  shorter.window = 10;
  CHECK(classify(s, shorter).cls == SteadyClass::steady);
  // Sparse: 100 tau but one sample per 2 tau -> 10 per window < 20 needed.
  const Series sparse = make(100.0, 2.0, [](double) { return 0.5; }, 0.01);
  const SteadyResult q = classify(sparse);
  CHECK(q.cls == SteadyClass::undetermined);
  CHECK(q.message.find("samples") != std::string::npos);
  // Empty series.
  CHECK(classify_steady({}, {}, SteadyTest{}).cls == SteadyClass::undetermined);
  CHECK_THROWS_AS(classify_steady({0.0, 1.0}, {1.0}, SteadyTest{}), std::invalid_argument);
  CHECK_THROWS_AS(classify_steady({1.0, 0.0}, {1.0, 1.0}, SteadyTest{}), std::invalid_argument);
}

TEST_CASE("analysis steady: still relaxing (decreasing, or growing and slowing) is undetermined") {
  const Series down = make(100.0, 0.05, [](double t) { return 0.1 + std::exp(-t / 30.0); });
  const SteadyResult d = classify(down);
  INFO(d.message);
  CHECK(d.cls == SteadyClass::undetermined);
  CHECK(d.message.find("decreasing") != std::string::npos);
  const Series up = make(100.0, 0.05, [](double t) { return 1 - std::exp(-t / 40.0); });
  const SteadyResult u = classify(up);
  INFO(u.message);
  CHECK(u.cls == SteadyClass::undetermined);
  CHECK(u.message.find("slowing") != std::string::npos);
}

TEST_CASE("analysis steady: thresholds change the verdict as documented") {
  // A slow drift of 2% per 20-tau window with little noise: significant, but
  // below the default 5% tolerance -> steady; with 1% -> unstable.
  const Series drift = make(100.0, 0.05, [](double t) { return 1.0 + 0.001 * t; }, 0.001);
  CHECK(classify(drift).cls == SteadyClass::steady);
  SteadyTest strict;
  strict.tolerance = 0.01;
  const SteadyResult r = classify(drift, strict);
  INFO(r.message);
  CHECK(r.cls == SteadyClass::unstable);
  CHECK(r.test.find("1%") != std::string::npos);
  // The same drift in large noise is not significant at 3 sigma, but its
  // fitted change across the last window (31%) is above twice the tolerance:
  // undetermined (the old rule called it steady because the trend was not
  // significant), and not steady either when sigmas is tiny.
  const Series noisy = make(100.0, 0.05, [](double t) { return 1.0 + 0.001 * t; }, 0.3, 2.0);
  const SteadyResult n1 = classify(noisy, strict);
  INFO(n1.message);
  CHECK(n1.cls == SteadyClass::undetermined);
  CHECK(n1.significance < 3);
  CHECK(n1.message.find("twice the tolerance") != std::string::npos);
  SteadyTest loose = strict;
  loose.sigmas = 0.01;
  CHECK(classify(noisy, loose).cls != SteadyClass::steady);
  // A plateau at 1e-3 per grain: flowing at the default rest energy 1e-4,
  // at rest with rest energy 1e-2.
  const Series low = make(100.0, 0.05, [](double) { return 1e-3; }, 1e-5);
  CHECK(classify(low).cls == SteadyClass::steady);
  SteadyTest rest;
  rest.rest_energy = 1e-2;
  CHECK(classify(low, rest).cls == SteadyClass::no_flow);
  // Bad thresholds are input errors.
  SteadyTest bad;
  bad.window = 0;
  CHECK_THROWS_AS(classify(low, bad), plugflow::InputError);
  bad = SteadyTest{};
  bad.blocks = 2;
  CHECK_THROWS_AS(classify(low, bad), plugflow::InputError);
}

TEST_CASE("analysis steady: a synthetic dump read back through the reader, steady and phase commands") {
  ScratchDir dir;
  const Series ke = make(100.0, 0.05, [](double t) { return 0.5 * (1 - std::exp(-t / 5.0)); }, 0.005);
  const double t_tilt = 7.5;
  write_run(dir.path, ke, t_tilt, 22.0, 120, 20, 0.25);
  const std::string dump = (dir.path / "dump.h5").string();

  const auto obs = plugflow::analysis::read_observables(dump, {"kinetic_translational", "angle_deg", "contacts"});
  REQUIRE(obs.rows() == ke.t.size());
  CHECK(obs.time.front() == doctest::Approx(t_tilt));
  CHECK(obs["angle_deg"][0] == 0.0);
  CHECK(obs["angle_deg"][1] == 22.0);
  for (std::size_t i = 0; i < obs.rows(); i += 97)
    CHECK(obs["kinetic_translational"][i] == doctest::Approx(0.75 * ke.e[i] * 100));
  CHECK_THROWS_AS(obs["kinetic_rotational"], plugflow::InputError);
  CHECK_THROWS_AS(plugflow::analysis::read_observables(dump, {"no_such_field"}), plugflow::InputError);
  CHECK_THROWS_AS(plugflow::analysis::read_observables((dir.path / "missing.h5").string(), {"angle_deg"}),
                  plugflow::InputError);
  CHECK(plugflow::analysis::mobile_grain_count(dump) == 100);
  const auto frames = plugflow::analysis::read_frame_index(dump);
  CHECK(frames.frames() == (ke.t.size() + 49) / 50);
  const auto g = plugflow::analysis::read_grain_frame(dump, 3, true, true);
  CHECK(g.grains() == 120);
  CHECK(g.velocity[3 * 50] == doctest::Approx(2.003));
  CHECK(g.position[3 * 5 + 2] == doctest::Approx(6.0));

  const auto series = plugflow::analysis::read_run_series(dir.path.string());
  CHECK(series.mobile == 100);
  CHECK(series.t_tilt == doctest::Approx(t_tilt));
  REQUIRE(series.kinetic_per_grain.size() == ke.e.size());
  CHECK(series.kinetic_per_grain[500] == doctest::Approx(ke.e[500]));
  const SteadyResult direct = classify(ke);
  const SteadyResult viafile = plugflow::analysis::classify_run(dir.path.string(), SteadyTest{});
  CHECK(viafile.cls == SteadyClass::steady);
  CHECK(viafile.t0 == doctest::Approx(direct.t0 + t_tilt));
  CHECK(viafile.mean == doctest::Approx(direct.mean));

  std::string out;
  CHECK(run_analyze("steady " + dir.path.string(), &out) == 0);
  CHECK(out.find("steady") != std::string::npos);
  CHECK(out.find("test:") != std::string::npos);
  CHECK(fs::exists(dir.path / "analysis" / "steady.csv"));
  CHECK(run_analyze("steady " + dir.path.string() + " --json --window 200", &out) == 0);
  CHECK(out.find("\"class\": \"undetermined\"") != std::string::npos);
  CHECK(out.find("\"window\": 200") != std::string::npos);
  CHECK(run_analyze("steady " + dir.path.string() + " " + dir.path.string() + " --json", &out) == 0);
  CHECK(out.find("\"runs\"") != std::string::npos);

  CHECK(run_analyze("phase " + dir.path.string() + " --json", &out) == 0);
  INFO(out);
  CHECK(out.find("\"class\": \"steady\"") != std::string::npos);
  CHECK(out.find("\"theta\": 22") != std::string::npos);
  CHECK(fs::exists(dir.path / "analysis" / "phase.csv"));
  CHECK(run_analyze("phase " + dir.path.string(), &out) == 0);
  CHECK(out.find("theta\\A") != std::string::npos);

  // Missing dump: exit 2 with the file named.
  ScratchDir empty;
  CHECK(run_analyze("steady " + empty.path.string(), &out) == 2);
  CHECK(out.find("dump.h5") != std::string::npos);
}

TEST_CASE("analysis steady: growth after a dip is not sustained growth (undetermined, not unstable)") {
  // As run A = 0.2 of the validation sweep: KE fluctuating without a trend,
  // the last window rising out of a dip that the window before fell into.
  // The old rule called any growth after a negative slope "keeps growing".
  const Series s = make(100.0, 0.05, [](double t) { return 0.16 - 0.03 * std::cos(2 * 3.14159265358979323846 * (t - 80) / 40); }, 0.002);
  const SteadyResult r = classify(s);
  INFO(r.message);
  CHECK(r.slope > 0);
  CHECK(r.significance > 3);
  CHECK(r.cls == SteadyClass::undetermined);
  CHECK(r.message.find("not sustained") != std::string::npos);
  CHECK(r.test.find("the window before also grows significantly") != std::string::npos);
}

TEST_CASE("analysis steady: an insignificant trend with a large change is not steady") {
  // As run A = 0.4 of the sweep: a change of 31% across the last window,
  // hidden by noise (1.8 sigma). The old rule passed any insignificant trend.
  const Series noisy = make(100.0, 0.05, [](double t) { return 1.0 + 0.001 * t; }, 0.3, 2.0);
  const SteadyResult r = classify(noisy);
  INFO(r.message);
  CHECK(r.significance < 3);
  CHECK(r.relative_change > 0.10);
  CHECK(r.cls == SteadyClass::undetermined);
  // Insignificant and below twice the tolerance: steady.
  SteadyTest wide;
  wide.tolerance = 0.2;
  const SteadyResult w = classify(noisy, wide);
  INFO(w.message);
  CHECK(w.cls == SteadyClass::steady);
  CHECK(w.relative_change < 2 * wide.tolerance);
  CHECK(w.test.find("change < 40%") != std::string::npos);
}

TEST_CASE("analysis steady: a decaying run says how many samples are above the rest energy") {
  // Mean below the rest energy 1e-4, many samples above it, decreasing.
  const Series s = make(100.0, 0.05, [](double t) { return 9e-5 - 1e-6 * (t - 90) + 3e-5 * std::sin(2 * 3.14159265358979323846 * t); });
  const SteadyResult r = classify(s);
  INFO(r.message);
  CHECK(r.cls == SteadyClass::undetermined);
  CHECK(r.mean < 1e-4);
  std::size_t above = 0, last = 0;
  for (std::size_t i = 0; i < s.t.size(); ++i)
    if (s.t[i] >= 80.0 - 1e-9) ++last, above += s.e[i] >= 1e-4 ? 1 : 0;
  CHECK(r.message.find(std::to_string(above) + " of " + std::to_string(last) + " samples") != std::string::npos);
  CHECK(r.message.find("and above the rest energy") == std::string::npos);
}

TEST_CASE("analysis steady: the commands take the run's [steady] thresholds unless given") {
  // The scene of the run asks for a 10-tau window and 5 blocks, as the
  // engine's run.until_steady applied them (both through
  // analysis::steady_test_of).
  ScratchDir dir;
  const Series ke = make(60.0, 0.05, [](double t) { return 0.5 * (1 - std::exp(-t / 3.0)); }, 0.005);
  write_run(dir.path, ke, 2.5, 22.0, 120, 20);
  plugflow::Scene scene = plugflow::read_scene((dir.path / "scene.toml").string()).scene;
  scene.steady_window = 10.0;
  scene.steady_blocks = 5;
  scene.steady_tolerance = 0.04;
  scene.steady_min_windows = 3.0;
  {
    std::ofstream out(dir.path / "scene.toml");
    out << plugflow::scene_to_toml(scene);
  }
  const SteadyTest engine = plugflow::analysis::steady_test_of(scene);  // what the engine's SteadyWatch uses
  const SteadyResult expect = plugflow::analysis::classify_run(dir.path.string(), engine);
  const SteadyResult defaults = plugflow::analysis::classify_run(dir.path.string(), SteadyTest{});
  REQUIRE(expect.cls == SteadyClass::steady);
  REQUIRE(defaults.t0 != doctest::Approx(expect.t0));  // the scene's window matters here

  std::string out;
  REQUIRE(run_analyze("steady " + dir.path.string() + " --json", &out) == 0);
  INFO(out);
  const nlohmann::json j = nlohmann::json::parse(out.substr(out.find('{')));
  CHECK(j["class"] == "steady");
  CHECK(j["t0"].get<double>() == doctest::Approx(expect.t0));
  CHECK(j["t1"].get<double>() == doctest::Approx(expect.t1));
  CHECK(j["thresholds"]["window"].get<double>() == 10.0);
  CHECK(j["thresholds"]["blocks"].get<int>() == 5);
  CHECK(j["thresholds"]["tolerance"].get<double>() == 0.04);
  // An option given overrides that one threshold only.
  REQUIRE(run_analyze("steady " + dir.path.string() + " --json --sigmas 4", &out) == 0);
  const nlohmann::json k = nlohmann::json::parse(out.substr(out.find('{')));
  CHECK(k["thresholds"]["sigmas"].get<double>() == 4.0);
  CHECK(k["thresholds"]["window"].get<double>() == 10.0);
  CHECK(k["thresholds"]["blocks"].get<int>() == 5);
  // phase uses the same per-run thresholds.
  REQUIRE(run_analyze("phase " + dir.path.string() + " --json", &out) == 0);
  const nlohmann::json p = nlohmann::json::parse(out.substr(out.find('{')));
  CHECK(p["runs"][0]["t0"].get<double>() == doctest::Approx(expect.t0));
  CHECK(p["runs"][0]["test"].get<std::string>().find("window 10 tau") != std::string::npos);
}

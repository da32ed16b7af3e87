// Contact-lifetime histogram (analysis/contact_lifetimes.hpp, SPEC 4): a
// synthetic contact log whose every row is placed on purpose, so each bin
// count is known exactly under every band and censoring rule, including
// the edges of the window and of the bins.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "analysis/contact_lifetimes.hpp"
#include "cli_runner.hpp"
#include "engine/simulation.hpp"
#include "io/contact_log_writer.hpp"
#include "io/h5md_writer.hpp"
#include "io/input_error.hpp"
#include "io/scene_toml.hpp"

using namespace plugflow;
using namespace plugflow::analysis;
using plugflow::testing::ScratchDir;
namespace fs = std::filesystem;

namespace {

constexpr double kDt = 1e-3;  // 10 steps per 0.01 tau bin

// name: begin step, end step, begin and end height. Window [5, 15] tau.
struct Row {
  const char* name;
  std::int64_t begin, end;
  double zb, ze;
};
const std::vector<Row> kRows = {
    {"a", 5000, 5005, 80, 80},     // 0.005 tau: first bin; begins at t0 exactly
    {"b", 6000, 6010, 80, 80},     // 0.010 tau exactly: still the first bin (bins are (lo, hi])
    {"c", 7000, 7011, 80, 80},     // 0.011: bin 1
    {"d", 4990, 5050, 80, 80},     // 0.06: bin 5; begins before the window, ends inside
    {"e", 14990, 15020, 80, 80},   // 0.03: bin 2; begins inside, ends after the window
    {"f", 8000, 8100, 60, 80},     // 0.1: bin 9; begins below z = 70
    {"g", 9000, 9500, 90, 95},     // 0.5: bin 49
    {"h", 4000, 4100, 80, 80},     // over before the window
    {"i", 5000, 5003, 80, 80},     // 0.003: first bin
    {"j", 14000, 15000, 80, 80},   // 1.0: bin 99; ends at t1 exactly
    {"k", 4950, 5000, 80, 80},     // ends at t0 exactly: not in (t0, t1]
};

std::string write_log(const fs::path& dir, const std::vector<Row>& rows = kRows) {
  const std::string path = (dir / "contacts.h5").string();
  ContactLogWriter w(path, kDt, "overlap", 0.0, 100.0);
  std::vector<ContactEnd> ended;
  std::int64_t id = 1;
  for (const Row& r : rows) ended.push_back({id, id + 1000, r.begin, r.end, r.zb, r.ze}), ++id;
  w.append(ended);
  w.close();
  return path;
}

LifetimeOptions window(const std::string& censoring, const std::string& band_rule = "both") {
  LifetimeOptions o;
  o.from = 5.0;
  o.to = 15.0;
  o.censoring = censoring;
  o.band_rule = band_rule;
  return o;
}

// Counts per bin index of one sample (first bin kept).
std::vector<std::int64_t> counts(const LifetimeSample& s, const LifetimeOptions& o) {
  const LifetimeHistogram h = histogram({s}, o, 1.0, true);
  return h.columns[0].count;
}

}  // namespace

TEST_CASE("contact lifetimes: exact bins under each censoring rule, bin edges right-closed") {
  ScratchDir scratch;
  const std::string log = write_log(scratch.path);

  SUBCASE("end: contacts ending in (t0, t1], whole lifetime") {
    const LifetimeOptions o = window("end");
    const LifetimeSample s = sample_lifetimes(log, 20.0, o);
    CHECK(s.rows == 11);
    CHECK(s.in_band == 11);  // the log's band [0, 100] holds every row
    const auto c = counts(s, o);
    REQUIRE(c.size() == 100);
    CHECK(c[0] == 3);   // a, b, i
    CHECK(c[1] == 1);   // c
    CHECK(c[5] == 1);   // d, with the part before t0
    CHECK(c[9] == 1);   // f
    CHECK(c[49] == 1);  // g
    CHECK(c[99] == 1);  // j, ending at t1
    CHECK(c[2] == 0);   // e ends after t1
    std::int64_t total = 0;
    for (auto n : c) total += n;
    CHECK(total == 8);  // h and k (end at t0) out
    CHECK(std::isinf(s.complete_below));
  }
  SUBCASE("begin: contacts beginning in [t0, t1); lifetimes above t_log - t1 flagged") {
    const LifetimeOptions o = window("begin");
    const LifetimeSample s = sample_lifetimes(log, 20.0, o);
    const auto c = counts(s, o);
    CHECK(c[0] == 3);   // a (begins at t0), b, i
    CHECK(c[1] == 1);   // c
    CHECK(c[2] == 1);   // e, ending after t1
    CHECK(c[5] == 0);   // d began before t0
    CHECK(c[99] == 1);  // j
    CHECK(s.lifetimes.size() == 8);  // a b c e f g i j
    CHECK(s.complete_below == doctest::Approx(5.0));
  }
  SUBCASE("inside: begin and end inside [t0, t1]") {
    const LifetimeOptions o = window("inside");
    const LifetimeSample s = sample_lifetimes(log, 20.0, o);
    CHECK(s.lifetimes.size() == 7);  // a b c f g i j
    const auto c = counts(s, o);
    CHECK(c[2] == 0);
    CHECK(c[5] == 0);
    CHECK(c[99] == 1);
  }
}

TEST_CASE("contact lifetimes: band rules, band limits, first bin, overflow and normalisation") {
  ScratchDir scratch;
  const std::string log = write_log(scratch.path);
  auto n_counted = [&](const LifetimeOptions& o) { return sample_lifetimes(log, 20.0, o).lifetimes.size(); };
  LifetimeOptions o = window("end");
  o.zmin = 70.0;
  CHECK(n_counted(o) == 7);  // f begins at z = 60
  o.band_rule = "end";
  CHECK(n_counted(o) == 8);
  o.band_rule = "either";
  CHECK(n_counted(o) == 8);
  o.band_rule = "begin";
  CHECK(n_counted(o) == 7);
  o.zmax = 92.0;  // g ends at 95, begins at 90
  CHECK(n_counted(o) == 7);
  o.band_rule = "both";
  CHECK(n_counted(o) == 6);

  // A band reaching outside what the run logged is refused: those contacts were never written.
  LifetimeOptions outside = window("end");
  outside.zmin = -5.0;
  CHECK_THROWS_AS(sample_lifetimes(log, 20.0, outside), InputError);
  LifetimeOptions bad = window("clip");
  CHECK_THROWS_AS(sample_lifetimes(log, 20.0, bad), InputError);

  // First bin dropped (the paper's choice) but kept in the normalisation;
  // a --max of 0.5 tau puts j (1.0) in the overflow.
  const LifetimeOptions e = window("end");
  const LifetimeSample s = sample_lifetimes(log, 20.0, e);
  const LifetimeHistogram h = histogram({s}, e, 0.5, false);
  REQUIRE(h.lo.size() == 49);  // bins 1..49
  CHECK(h.lo.front() == doctest::Approx(0.01));
  CHECK(h.hi.back() == doctest::Approx(0.5));
  const auto& col = h.columns[0];
  CHECK(col.counted == 8);
  CHECK(col.first_bin == 3);
  CHECK(col.overflow == 1);
  CHECK(col.count[0] == 1);  // bin 1 = row 0 of the table
  CHECK(col.pdf[0] == doctest::Approx(1.0 / (8 * 0.01)));
  CHECK(col.pdf_err[0] == doctest::Approx(1.0 / (8 * 0.01)));
  // long-lived (> 0.3 tau): g and j of 8
  CHECK(col.long_fraction == doctest::Approx(2.0 / 8.0));
  CHECK(col.long_fraction_err_binomial == doctest::Approx(std::sqrt(0.25 * 0.75 / 8.0)));
  const double mean = (0.005 + 0.010 + 0.011 + 0.06 + 0.1 + 0.5 + 0.003 + 1.0) / 8.0;
  CHECK(col.mean == doctest::Approx(mean));
}

namespace {

// A run folder the command can read: scene.toml, a dump with a flat
// kinetic energy from the tilt at t = 0 to t = 20 (steady), contacts.h5.
void write_run(const fs::path& dir, const std::vector<Row>& rows) {
  fs::create_directories(dir);
  Scene scene;
  scene.pile_count = 4;
  scene.dt = kDt;
  std::ofstream(dir / "scene.toml") << scene_to_toml(scene);
  Box box{10.0, 10.0};
  H5mdWriter w((dir / "dump.h5").string(), box, 4);
  GrainStore g;
  for (int i = 0; i < 4; ++i) g.add(i + 1, 1.0 + i, 1.0, 1.0, 0.5, 1.0, false);
  const std::vector<double> virial(36, 0.0);
  for (int r = 0; r <= 2000; ++r) {
    const std::int64_t step = 10 * r;
    Observables o;
    o.step = step;
    o.time = step * kDt;
    o.angle_deg = 22.0;
    o.kinetic_translational = 4.0 * (1.0 + 0.01 * std::sin(1.7 * r));
    if (r % 100 == 0) w.write_frame(step, o.time, g, virial);
    w.write_observables(o);
  }
  w.close();
  write_log(dir, rows);
}

}  // namespace

TEST_CASE("contacts command: several runs in one table, window from the steady test or the options") {
  ScratchDir scratch;
  const fs::path a = scratch.path / "A0", b = scratch.path / "A08";
  write_run(a, kRows);
  std::vector<Row> more = kRows;
  more.push_back({"l", 10000, 10700, 80, 80});  // 0.7 tau: one more long-lived contact
  write_run(b, more);

  const auto r = plugflow::testing::run_analyze("contacts " + a.string() + " " + b.string() +
                                                " --from 5 --to 15 --json");
  REQUIRE_MESSAGE(r.status == 0, r.output);
  const nlohmann::json j = nlohmann::json::parse(r.output.substr(r.output.find('{')));
  REQUIRE(j["runs"].size() == 2);
  CHECK(j["runs"][0]["label"] == "A0");
  CHECK(j["runs"][1]["label"] == "A08");
  CHECK(j["runs"][0]["counted"] == 8);
  CHECK(j["runs"][1]["counted"] == 9);
  CHECK(j["first_bin_dropped"] == true);
  CHECK(j["t_lo"].size() == 99);  // common bins up to the longest (1.0 tau), first dropped
  CHECK(j["runs"][1]["count"][69 - 1] == 1);  // bin 69 = (0.69, 0.70]
  CHECK(j["runs"][0]["count"][69 - 1] == 0);

  // The CSV: comment lines, then one header with a column group per run.
  std::ifstream csv(a / "analysis" / "contacts.csv");
  std::string line, header;
  int comments = 0;
  while (std::getline(csv, line)) {
    if (line.rfind("#", 0) == 0) {
      ++comments;
      continue;
    }
    header = line;
    break;
  }
  CHECK(comments >= 3);
  CHECK(header == "t_lo,t_hi,t_mid,A0_count,A0_pdf,A0_pdf_err,A08_count,A08_pdf,A08_pdf_err");

  // Without --from/--to the steady window is taken (the dump's KE is flat).
  const auto steady = plugflow::testing::run_analyze("contacts " + a.string() + " --steady-window 5 --json");
  REQUIRE_MESSAGE(steady.status == 0, steady.output);
  const nlohmann::json js = nlohmann::json::parse(steady.output.substr(steady.output.find('{')));
  CHECK(js["runs"][0]["window_rule"].get<std::string>().find("steady") != std::string::npos);
  CHECK(js["runs"][0]["window"][1].get<double>() == doctest::Approx(20.0));
}

TEST_CASE("contact lifetimes: long-lived fraction error from sub-windows, binomial kept beside") {
  // Window [0, 10], 5 blocks of 2 tau by the censoring time. Long contacts
  // come in bursts (as a jammed cluster does): blocks 0 and 3 all long, the
  // others all short, 100 contacts per block.
  LifetimeSample s;
  s.from = 0;
  s.to = 10;
  for (int b = 0; b < 5; ++b)
    for (int i = 0; i < 100; ++i) {
      s.lifetimes.push_back(b == 0 || b == 3 ? 0.5 : 0.05);
      s.times.push_back(2.0 * b + 0.02 * (i + 1) - 1e-9);  // inside (2b, 2b + 2]
    }
  LifetimeOptions o;
  const LifetimeHistogram h = histogram({s}, o, 1.0, true);
  const auto& c = h.columns[0];
  CHECK(c.long_fraction == doctest::Approx(0.4));
  CHECK(c.long_fraction_err_binomial == doctest::Approx(std::sqrt(0.4 * 0.6 / 500)));
  // Block values 1, 0, 0, 1, 0: std (n - 1) = sqrt(0.3), / sqrt(5).
  REQUIRE(c.blocks == 5);
  CHECK(c.block_long_fraction[3] == 1.0);
  CHECK(c.long_fraction_err == doctest::Approx(std::sqrt(0.3) / std::sqrt(5.0)));
  CHECK(c.long_fraction_err > 5 * c.long_fraction_err_binomial);
  // Block means 0.5, 0.05, 0.05, 0.5, 0.05: std = 0.45 sqrt(0.3).
  CHECK(c.mean_err == doctest::Approx(0.45 * std::sqrt(0.3) / std::sqrt(5.0)));
  // Evenly mixed contacts: block values all 0.4, block error 0.
  LifetimeSample m = s;
  for (std::size_t i = 0; i < m.lifetimes.size(); ++i) m.lifetimes[i] = i % 5 < 2 ? 0.5 : 0.05;
  CHECK(histogram({m}, o, 1.0, true).columns[0].long_fraction_err == doctest::Approx(0.0));
  LifetimeOptions bad;
  bad.blocks = 1;
  CHECK_THROWS_AS(histogram({s}, bad, 1.0, true), InputError);
}

TEST_CASE("contact lifetimes: each counted contact keeps the time its censoring rule used") {
  ScratchDir scratch;
  const std::string log = write_log(scratch.path);
  const LifetimeSample e = sample_lifetimes(log, 20.0, window("end"));
  REQUIRE(e.times.size() == e.lifetimes.size());
  for (double t : e.times) CHECK((t > 5.0 && t <= 15.0));
  CHECK(e.from == 5.0);
  CHECK(e.to == 15.0);
  const LifetimeSample b = sample_lifetimes(log, 20.0, window("begin"));
  REQUIRE(b.times.size() == b.lifetimes.size());
  for (double t : b.times) CHECK((t >= 5.0 && t < 15.0));
  // Contact j (14 -> 15 tau) is in the last of 5 blocks under `end`.
  const LifetimeHistogram h = histogram({e}, window("end"), 1.0, true);
  CHECK(h.columns[0].block_long_fraction.size() == 5);
  CHECK(h.columns[0].block_long_fraction[4] == doctest::Approx(1.0));  // only j ends in (13, 15]; e ends after t1
}

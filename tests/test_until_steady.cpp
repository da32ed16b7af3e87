// run.until_steady (issue 4, SPEC 4-5): the run stops once the steady-state
// test of `plugflow-analyze steady` says the flow has been steady for
// run.sample_time, or that the grains came to rest; the same test on the
// finished run's dump agrees; and a resume decides bit for bit as the
// uninterrupted run.
#include <doctest/doctest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "io/checkpoint.hpp"

using namespace plugflow;
using namespace plugflow::testing;
namespace fs = std::filesystem;

namespace {

// The miniature chute of the restart tests, flowing at 24 degrees (still
// accelerating). With a tolerance of 100 (a relative change of up to 100x
// across a window counts as none) every window passes, so the run is
// "steady" as soon as it has min_windows windows: this pins down where it
// must stop without waiting for a real plateau.
const char* kPermissiveChute = R"(
[box]
lx = 5.0
ly = 5.0
[base]
seed = 11
[pile]
count = 250
seed = 12
settle_time = 0.4
[gravity]
angle_deg = 24.0
[cohesion]
A = 0.5
ell = 0.05
[run]
steps = 4000
until_steady = true
sample_time = 0.2
[steady]
window = 0.1
tolerance = 100.0
blocks = 4
min_windows = 2.0
[output]
dump_every = 500
thermo_every = 50
checkpoint_every = 300
checkpoint_minutes = 0
keep_checkpoints = 100
[contacts]
log = true
)";

// A frictional pile tilted 10 degrees, far below its angle of repose: it
// comes to rest, and the run stops as no_flow long before run.steps.
const char* kRestingPile = R"(
[box]
lx = 5.0
ly = 5.0
[base]
seed = 11
[pile]
count = 250
seed = 12
settle_time = 0.4
[gravity]
angle_deg = 10.0
[contact]
gamma_t = 10.0
[run]
steps = 200000
until_steady = true
[steady]
window = 0.5
rest_energy = 1e-3
[output]
dump_every = 5000
thermo_every = 100
checkpoint_every = 0
checkpoint_minutes = 0
)";

std::int64_t final_step(const fs::path& dir) {
  const std::vector<std::string> c = list_checkpoints(dir.string());
  REQUIRE(!c.empty());
  return read_checkpoint(c.front()).step;
}

nlohmann::json steady_json(const fs::path& dir, const std::string& thresholds) {
  const CommandResult r = run_analyze("steady " + dir.string() + " --json " + thresholds);
  REQUIRE_MESSAGE(r.status == 0, r.output);
  return nlohmann::json::parse(r.output.substr(r.output.find('{')));
}

}  // namespace

TEST_CASE("until_steady: stops at the first check with sample_time of steady flow; the analysis agrees; resume is bitwise") {
  ScratchDir scratch;
  const std::string scene = scratch.file("chute.toml", kPermissiveChute);
  const fs::path run = scratch.path / "run";
  const CommandResult r = run_plugflow("run " + scene + " -o " + run.string() + " --threads 2");
  REQUIRE_MESSAGE(r.status == 0, r.output);
  CHECK(r.output.find("run.until_steady: steady for") != std::string::npos);

  // Where it must stop: the first check step (every 100 steps = 10 rows of
  // 50, a tenth of the 0.1 tau window) at which the flow since the tilt
  // spans min_windows = 2 windows, 0.2 tau = 2000 steps.
  const CheckpointState end = read_checkpoint(list_checkpoints(run.string()).front());
  const std::int64_t tilt = end.settings.tilt_step;
  const std::int64_t stop = end.step;
  CHECK(stop % 100 == 0);
  CHECK(stop - tilt >= 2000);
  CHECK(stop - tilt < 2000 + 100 + 1);
  CHECK(stop < tilt + 4000);  // well before run.steps

  // plugflow-analyze steady with the scene's thresholds says the same.
  const nlohmann::json s =
      steady_json(run, "--window 0.1 --tolerance 100 --blocks 4 --min-windows 2");
  CHECK(s["class"] == "steady");
  CHECK(s["t1"].get<double>() == doctest::Approx(stop * 1e-4).epsilon(1e-12));
  CHECK(s["t1"].get<double>() - s["t0"].get<double>() >= 0.2 - 1e-9);

  SUBCASE("resume from a checkpoint before the stop ends identical") {
    // A crash after checkpoint K: keep the checkpoints up to K and resume;
    // the watch is rebuilt from dump.h5 (cut back to K), not from memory.
    const fs::path copy = scratch.path / "crashed";
    fs::copy(run, copy, fs::copy_options::recursive);
    const std::int64_t k = ((tilt + 1000) / 300) * 300;  // a checkpoint taken while flowing
    REQUIRE(fs::exists(checkpoint_path(copy.string(), k)));
    for (const std::string& c : list_checkpoints(copy.string()))
      if (read_checkpoint(c).step > k) fs::remove(c);
    const CommandResult again = run_plugflow("resume " + copy.string() + " --threads 1");
    REQUIRE_MESSAGE(again.status == 0, again.output);
    CHECK(final_step(copy) == stop);
    CHECK(slurp_file(checkpoint_path(copy.string(), stop)) == slurp_file(checkpoint_path(run.string(), stop)));
    const CommandResult same = run_binary("/usr/bin/python3", std::string(PLUGFLOW_SOURCE_DIR) +
                                                                 "/tests/tools/compare_dumps.py " +
                                                                 (run / "dump.h5").string() + " " +
                                                                 (copy / "dump.h5").string());
    CHECK_MESSAGE(same.status == 0, same.output);
  }
  SUBCASE("resume of the stopped run stops at once") {
    const CommandResult again = run_plugflow("resume " + run.string() + " --threads 1");
    REQUIRE_MESSAGE(again.status == 0, again.output);
    CHECK(again.output.find("run.until_steady") != std::string::npos);
    CHECK(final_step(run) == stop);
  }
}

TEST_CASE("until_steady: a pile below its angle of repose stops as no_flow") {
  ScratchDir scratch;
  const std::string scene = scratch.file("pile.toml", kRestingPile);
  const fs::path run = scratch.path / "run";
  const CommandResult r = run_plugflow("run " + scene + " -o " + run.string() + " --threads 2");
  REQUIRE_MESSAGE(r.status == 0, r.output);
  CHECK(r.output.find("came to rest (no_flow)") != std::string::npos);
  const CheckpointState end = read_checkpoint(list_checkpoints(run.string()).front());
  const std::int64_t flow_steps = end.step - end.settings.tilt_step;
  MESSAGE("stopped after " << flow_steps << " flow steps");
  CHECK(flow_steps >= 10000);    // min_windows = 2 windows of 0.5 tau
  CHECK(flow_steps < 200000);    // long before run.steps
  const nlohmann::json s = steady_json(run, "--window 0.5 --rest-energy 1e-3");
  CHECK(s["class"] == "no_flow");
  CHECK(s["t1"].get<double>() == doctest::Approx(end.step * 1e-4).epsilon(1e-12));
}

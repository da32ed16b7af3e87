// Energy-jump detection (issue 5, Simulation::check_energy): above the
// stability limit velocity Verlet makes the contact springs create energy
// before any overlap runs away; the run must stop with exit status 3 and
// say so, while a stable time step runs to its end.
#include <doctest/doctest.h>

#include <string>

#include "cli_runner.hpp"

using namespace plugflow::testing;

namespace {

// The dense cohesive pile of the restart tests (3300 mobile grains), with
// the paper's cohesion: plugflow check puts its stability limit at
// 8.7841e-4. An observables row every 10 steps.
std::string scene(double dt, int steps) {
  return "[initial]\nlammps_data = \"" + std::string(PLUGFLOW_TEST_DATA) +
         "/restart/dense_pile.lmp\"\nfrozen_types = [2]\n[gravity]\nangle_deg = 24.0\n[cohesion]\nA = 0.8\n"
         "ell = 0.01\n[run]\ndt = " +
         std::to_string(dt) + "\nsteps = " + std::to_string(steps) +
         "\n[output]\ndump_every = 0\nthermo_every = 10\ncheckpoint_every = 0\ncheckpoint_minutes = 0\n";
}

}  // namespace

TEST_CASE("energy jump: 2.3 x the stability limit stops with exit 3 before any overlap runs away") {
  ScratchDir scratch;
  // 2.3 x the limit: measured to create ~4x the gravity work within 0.2 tau
  // while the largest overlap stays below the runaway limit (that one
  // first trips at 2.65 x, bench/results/stability.txt).
  const std::string path = scratch.file("unstable.toml", scene(2.3 * 8.7841e-4, 500));
  const CommandResult r = run_plugflow("run " + path + " -o " + (scratch.path / "run").string() + " --force --threads 2");
  CHECK(r.status == 3);
  CHECK(r.output.find("energy jump") != std::string::npos);
  CHECK(r.output.find("stability limit 0.00087841") != std::string::npos);
}

TEST_CASE("energy jump: a stable time step on the same pile runs to the end") {
  ScratchDir scratch;
  // At the limit itself the springs' energy error stays ~1e-3 of the scale,
  // far below the 0.25 that stops a run.
  const std::string path = scratch.file("stable.toml", scene(8.7e-4, 1200));
  const CommandResult r = run_plugflow("run " + path + " -o " + (scratch.path / "run").string() + " --threads 2");
  CHECK_MESSAGE(r.status == 0, r.output);
}

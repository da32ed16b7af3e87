// The force kernel's block times (PLUGFLOW_BLOCK_TIMES, bench/block_times.sh):
// off by default; on, the run's log gets one line per block of 256 grains
// whose times are real (they add up to the stepping loop's time on the
// threads that ran them) and whose threads are those of the team.
#include <doctest/doctest.h>

#include <sstream>
#include <string>
#include <vector>

#include "cli_runner.hpp"

using namespace plugflow::testing;

namespace {

// The dense cohesive pile of the restart tests: 3424 grains, 14 blocks.
std::string scene() {
  return "[initial]\nlammps_data = \"" + std::string(PLUGFLOW_TEST_DATA) +
         "/restart/dense_pile.lmp\"\nfrozen_types = [2]\n[gravity]\nangle_deg = 24.0\n[run]\ndt = 1e-4\nsteps = 300\n"
         "[output]\ndump_every = 0\nthermo_every = 100\ncheckpoint_every = 0\ncheckpoint_minutes = 0\n";
}

struct Block {
  double us = 0;
  int thread = -1;
  double stolen = -1;
};

}  // namespace

TEST_CASE("block times: none by default; with PLUGFLOW_BLOCK_TIMES a line per block, timed and on the team's threads") {
  ScratchDir dir;
  const std::string file = dir.file("pile.toml", scene());
  const CommandResult plain = run_plugflow("run " + file + " -o " + (dir.path / "plain").string() + " --threads 2");
  REQUIRE_MESSAGE(plain.status == 0, plain.output);
  CHECK(slurp_file(dir.path / "plain" / "log.txt").find("# block times") == std::string::npos);

  const CommandResult timed = run_binary("PLUGFLOW_BLOCK_TIMES=1 " + std::string(PLUGFLOW_BINARY),
                                         "run " + file + " -o " + (dir.path / "timed").string() + " --threads 2");
  REQUIRE_MESSAGE(timed.status == 0, timed.output);
  const std::string log = slurp_file(dir.path / "timed" / "log.txt");
  const std::size_t at = log.find("# block times: ");
  REQUIRE_MESSAGE(at != std::string::npos, log);
  std::istringstream in(log.substr(at + 15));
  std::size_t calls = 0, blocks = 0;
  in >> calls;
  in.ignore(64, 'f');  // "evaluations of"
  in >> blocks;
  CHECK(calls >= 300);          // one per step at least (and the setup's)
  CHECK(blocks == (3424 + 255) / 256);
  std::string line;
  std::getline(in, line);  // the rest of the first header line
  std::getline(in, line);  // the column header
  std::vector<Block> table;
  for (std::size_t b = 0; b < blocks && std::getline(in, line); ++b) {
    std::istringstream row(line);
    std::size_t index = 0;
    Block k;
    row >> index >> k.us >> k.thread >> k.stolen;
    CHECK(index == b);
    table.push_back(k);
  }
  REQUIRE(table.size() == blocks);
  double sum_us = 0;
  bool thread_seen[2] = {false, false};
  for (const Block& k : table) {
    CHECK(k.us > 0.0);
    CHECK((k.thread == 0 || k.thread == 1));
    CHECK((k.stolen >= 0.0 && k.stolen <= 100.0));
    if (k.thread == 0 || k.thread == 1) thread_seen[k.thread] = true;
    sum_us += k.us;
  }
  CHECK(thread_seen[0]);  // every share keeps at least one block (WorkSplit)
  CHECK(thread_seen[1]);
  // The blocks' time against the stepping loop's ("done: N steps in S s"):
  // at most both threads' whole loop, and the kernel is most of a step (a
  // loose floor of 20%: a shared machine may stall either).
  const std::size_t done = log.find("done: ");
  REQUIRE(done != std::string::npos);
  std::istringstream d(log.substr(done + 6));
  std::string word;
  double steps = 0, seconds = 0;
  d >> steps >> word >> word >> seconds;
  REQUIRE(seconds > 0.0);
  const double kernel_seconds = sum_us * 1e-6 * static_cast<double>(calls);
  CHECK(kernel_seconds <= 2.0 * seconds * 1.05);
  CHECK(kernel_seconds >= 0.2 * seconds);
}

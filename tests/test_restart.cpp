// Checkpoint and restart as a user meets them (issue 3): a run interrupted by
// a signal or killed, then resumed, ends bit for bit where the straight run
// ends; damaged, foreign and missing checkpoints are named; a full disk stops
// the run with the previous checkpoint intact.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <memory>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <thread>

#include "cli_runner.hpp"
#include "io/checkpoint.hpp"
#include "io/contact_log_writer.hpp"
#include "io/scene_toml.hpp"

using namespace plugflow;
using namespace plugflow::testing;
namespace fs = std::filesystem;

namespace {

std::string scene(const std::string& name) { return std::string(PLUGFLOW_TEST_DATA) + "/restart/" + name; }

std::string final_checkpoint(const fs::path& dir) {
  const auto all = list_checkpoints(dir.string());
  return all.empty() ? std::string() : read_file(all.front());
}

bool same_hdf5(const fs::path& a, const fs::path& b) {
  const std::string command = "/usr/bin/python3 " + std::string(PLUGFLOW_SOURCE_DIR) + "/tests/tools/compare_dumps.py " +
                              a.string() + " " + b.string() + " > /dev/null";
  return std::system(command.c_str()) == 0;
}

// Bitwise the same end state (final checkpoint: grains, forces, history,
// budget), the same dump (every frame and observables row) and the same
// contact log (every ended contact, none lost or written twice).
void check_same_run(const fs::path& reference, const fs::path& other) {
  INFO("the run in " << other.string());
  CHECK(read_file((other / "run_state").string()) == "finished\n");
  const std::string a = final_checkpoint(reference), b = final_checkpoint(other);
  REQUIRE(!a.empty());
  CHECK(a.size() == b.size());
  CHECK(a == b);
  CHECK(same_hdf5(reference / "dump.h5", other / "dump.h5"));
  REQUIRE(fs::exists(reference / "contacts.h5"));
  CHECK(same_hdf5(reference / "contacts.h5", other / "contacts.h5"));
}

// Starts (or resumes) and stops it with `signal` after `delay`; returns the exit status.
int interrupt(const std::vector<std::string>& args, const fs::path& log, std::chrono::milliseconds delay, int signal) {
  const pid_t pid = spawn_plugflow(args, log.string());
  std::this_thread::sleep_for(delay);
  kill(pid, signal);
  return wait_plugflow(pid);
}

// Resumes until the run has finished (at most `attempts` times).
void resume_to_end(const fs::path& dir, const std::string& threads, int attempts = 3) {
  for (int k = 0; k < attempts && read_file((dir / "run_state").string()) != "finished\n"; ++k)
    CHECK(run_plugflow("resume " + dir.string() + " --threads " + threads).status == 0);
}

double g_reference_seconds = 1.0;  // wall time of the last reference run

// The straight run of a scene, computed once per scene (and timed, so that
// kills can be spread over a run's length on a busy machine too).
const fs::path& reference_run(const std::string& name) {
  static std::map<std::string, std::unique_ptr<ScratchDir>> runs;
  static std::map<std::string, double> seconds;
  auto& slot = runs[name];
  if (!slot) {
    slot = std::make_unique<ScratchDir>();
    const auto start = std::chrono::steady_clock::now();
    REQUIRE(run_plugflow("run " + scene(name) + " -o " + (slot->path / "run").string() + " --threads 2").status == 0);
    seconds[name] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  g_reference_seconds = seconds[name];
  return runs[name]->path;
}

// Half the reference run's wall time: the run is then stepping (a fixed
// delay outlasts the whole run once the engine is fast enough, and comes
// too early on a loaded machine).
std::chrono::milliseconds halfway() {
  return std::chrono::milliseconds(std::max(100, static_cast<int>(500.0 * g_reference_seconds)));
}

}  // namespace

TEST_CASE("restart: SIGTERM, then resume with 1 or 2 threads, ends bitwise like the straight run") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  // The straight run with one thread is the same run too.
  REQUIRE(run_plugflow("run " + scene("dense_pile.toml") + " -o " + (dir.path / "one").string() + " --threads 1").status == 0);
  check_same_run(reference, dir.path / "one");
  for (const std::string threads : {"1", "2"}) {
    const fs::path run = dir.path / ("term" + threads);
    // Halfway by the reference's time; if the run is faster now (the
    // reference was timed under another load) and finishes first, again
    // with half the delay.
    std::string state;
    auto delay = halfway();
    for (int attempt = 0; attempt < 6; ++attempt, delay = std::max(delay / 2, std::chrono::milliseconds(50))) {
      fs::remove_all(run);
      const int status = interrupt({"run", scene("dense_pile.toml"), "-o", run.string(), "--threads", "2"},
                                   dir.path / "log.txt", delay, SIGTERM);
      CHECK(status == 0);
      state = read_file((run / "run_state").string());
      if (state != "finished\n") break;
    }
    CHECK(state == "interrupted\n");
    resume_to_end(run, threads);
    check_same_run(reference, run);
  }
  CHECK(read_file((dir.path / "log.txt").string()).find("plugflow resume") != std::string::npos);
}

TEST_CASE("restart: SIGKILL at random moments, resumed each time, ends bitwise like the straight run") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "killed";
  std::mt19937 rng(std::random_device{}());
  // Kill moments spread over the first half of a run (process start and
  // setup included); if the machine is faster than when the reference was
  // timed and a run finishes unkilled, start over with shorter delays.
  const int run_ms = static_cast<int>(1000.0 * g_reference_seconds);
  double scale = 1.0;
  int kills = 0;
  for (int attempt = 0; attempt < 16 && kills < 3; ++attempt) {
    if (read_file((run / "run_state").string()) == "finished\n") {
      if (kills > 0) break;
      scale /= 2;
      fs::remove_all(run);
    }
    const bool started = !list_checkpoints(run.string()).empty();
    std::vector<std::string> args = started ? std::vector<std::string>{"resume", run.string()}
                                            : std::vector<std::string>{"run", scene("dense_pile.toml"), "-o", run.string(), "--overwrite"};
    args.push_back("--threads");
    args.push_back(attempt % 2 ? "1" : "2");
    std::uniform_int_distribution<int> delay_ms(std::max(20, static_cast<int>(scale * run_ms / 20)),
                                                std::max(40, static_cast<int>(scale * run_ms / 2)));
    const int status = interrupt(args, dir.path / "log.txt", std::chrono::milliseconds(delay_ms(rng)), SIGKILL);
    if (status == -SIGKILL) ++kills;
  }
  MESSAGE("killed " << kills << " times over a run of " << run_ms << " ms");
  CHECK(kills >= 1);
  if (list_checkpoints(run.string()).empty())  // every kill came before the first checkpoint
    CHECK(run_plugflow("run " + scene("dense_pile.toml") + " -o " + run.string() + " --overwrite").status == 0);
  resume_to_end(run, "2", 4);
  check_same_run(reference, run);
}

TEST_CASE("restart: a chute interrupted while settling and while flowing resumes bitwise") {
  const fs::path reference = reference_run("mini_chute.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "chute";
  REQUIRE(run_plugflow("run " + scene("mini_chute.toml") + " -o " + run.string() + " --threads 1").status == 0);
  // Cut the finished run back to a checkpoint taken while the pile settled
  // (before the tilt) and to one taken while it flowed: resume each.
  const auto checkpoints = list_checkpoints(run.string());
  REQUIRE(checkpoints.size() >= 2);
  for (const std::string& keep : {checkpoints.back(), checkpoints[1]}) {
    const CheckpointState state = read_checkpoint(keep);
    for (const auto& c : list_checkpoints(run.string()))
      if (c != keep && read_checkpoint(c).step > state.step) fs::remove(c);
    CHECK(run_plugflow("resume " + run.string() + " --threads 2").status == 0);
    check_same_run(reference, run);
  }
}

TEST_CASE("restart: a damaged newest checkpoint is skipped with a warning") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "damaged";
  fs::copy(reference, run, fs::copy_options::recursive);
  // Drop the final checkpoint and flip a byte in the middle of the next one:
  // the resume must skip it and redo the run from the oldest.
  auto all = list_checkpoints(run.string());
  REQUIRE(all.size() == 3);
  fs::remove(all[0]);  // the final one: the run has to be redone from an earlier one
  {
    std::string bytes = read_file(all[1]);
    bytes[bytes.size() / 2] ^= 0x5a;
    std::ofstream(all[1], std::ios::binary) << bytes;
  }
  std::ofstream((run / "run_state").string()) << "interrupted\n";
  const CommandResult r = run_plugflow("resume " + run.string());
  CHECK(r.status == 0);
  CHECK(r.output.find("warning: skipping") != std::string::npos);
  CHECK(r.output.find("checksum") != std::string::npos);
  check_same_run(reference, run);

  // Truncated too: the same fallback, named as truncation.
  all = list_checkpoints(run.string());
  fs::remove(all[0]);
  fs::resize_file(all[1], fs::file_size(all[1]) / 3);
  const CommandResult t = run_plugflow("resume " + run.string());
  CHECK(t.status == 0);
  CHECK(t.output.find("truncated") != std::string::npos);
  check_same_run(reference, run);
}

TEST_CASE("restart: foreign, mismatched and missing checkpoints are clear errors") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "foreign";
  fs::copy(reference, run, fs::copy_options::recursive);
  const std::string newest = list_checkpoints(run.string()).front();
  std::string bytes = read_file(newest);
  bytes[16] = static_cast<char>(99);  // format version field follows the 16-byte magic
  std::ofstream(newest, std::ios::binary) << bytes;
  CommandResult r = run_plugflow("resume " + run.string());
  CHECK(r.status == 2);
  CHECK(r.output.find("format version 99") != std::string::npos);

  const fs::path other = dir.path / "other";
  fs::copy(reference, other, fs::copy_options::recursive);
  std::string toml = read_file((other / "scene.toml").string());
  toml.replace(toml.find("mu = 0.5"), 8, "mu = 0.4");
  std::ofstream((other / "scene.toml").string()) << toml;
  r = run_plugflow("resume " + other.string());
  CHECK(r.status == 2);
  CHECK(r.output.find("another scene") != std::string::npos);

  const fs::path none = dir.path / "none";
  fs::copy(reference, none, fs::copy_options::recursive);
  fs::remove_all(none / "checkpoints");
  r = run_plugflow("resume " + none.string());
  CHECK(r.status == 2);
  CHECK(r.output.find("no checkpoint") != std::string::npos);
}

TEST_CASE("restart: a disk that fills while checkpointing stops the run; the previous checkpoint is intact") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "full";
  setenv("PLUGFLOW_FAILPOINT_CHECKPOINT_ENOSPC", "2", 1);  // the second checkpoint runs out of space
  const CommandResult r = run_plugflow("run " + scene("dense_pile.toml") + " -o " + run.string());
  unsetenv("PLUGFLOW_FAILPOINT_CHECKPOINT_ENOSPC");
  CHECK(r.status == 1);
  CHECK(r.output.find("No space left on device") != std::string::npos);
  CHECK(r.output.find("is intact") != std::string::npos);
  CHECK(read_file((run / "run_state").string()) == "failed\n");
  const auto left = list_checkpoints(run.string());
  REQUIRE(left.size() == 1);
  CHECK(read_checkpoint(left.front()).step == 1000);
  for (const auto& entry : fs::directory_iterator(run / "checkpoints"))
    CHECK(entry.path().filename().string().find(".tmp") == std::string::npos);  // no debris
  // Once there is space again, the run resumes from it and ends as the straight run.
  CHECK(run_plugflow("resume " + run.string()).status == 0);
  check_same_run(reference, run);
}

TEST_CASE("restart: SIGUSR1 checkpoints and the run carries on") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  ScratchDir dir;
  const fs::path run = dir.path / "usr1";
  const pid_t pid = spawn_plugflow({"run", scene("dense_pile.toml"), "-o", run.string()}, (dir.path / "log").string());
  std::this_thread::sleep_for(halfway());
  kill(pid, SIGUSR1);
  CHECK(wait_plugflow(pid) == 0);
  CHECK(read_file((run / "run_state").string()) == "finished\n");
  CHECK(read_file((run / "log.txt").string()).find("SIGUSR1") != std::string::npos);
  check_same_run(reference, run);
}

TEST_CASE("restart: the contact log holds every ended contact once, with physical lifetimes") {
  const fs::path reference = reference_run("dense_pile.toml") / "run";
  const ContactLogRows log = read_contact_log((reference / "contacts.h5").string());
  REQUIRE(log.id_a.size() > 100);
  std::size_t bouncing = 0;
  for (std::size_t k = 0; k < log.id_a.size(); ++k) {
    CHECK(log.id_a[k] < log.id_b[k]);
    CHECK(log.end_step[k] > log.begin_step[k]);
    CHECK(log.end_time[k] == doctest::Approx(log.end_step[k] * 1e-4));
    // A binary collision lasts t_c = 5e-3 tau (50 steps); none can be shorter than a step.
    if (log.end_step[k] - log.begin_step[k] < 80) ++bouncing;
  }
  CHECK(bouncing > 0);
  // Rows come in the order the contacts ended.
  for (std::size_t k = 1; k < log.end_step.size(); ++k) CHECK(log.end_step[k] >= log.end_step[k - 1]);
}

TEST_CASE("restart: a checkpoint of the previous format (version 2) resumes as the build that wrote it went on") {
  // tests/data/restart/v2_mini_chute: mini_chute.toml run on 2 threads by
  // the last build of format 2 (commit 067a0c4), which wrote these
  // checkpoints at steps 6000 and 7000 (its end). Format 2 has no mean flow
  // and no slot order: the list resumes in build order with V = 0.
  const std::string dir = std::string(PLUGFLOW_TEST_DATA) + "/restart/v2_mini_chute/";
  const CheckpointState at6000 = read_checkpoint(dir + "ckpt_000000006000.pfck");
  const CheckpointState at7000 = read_checkpoint(dir + "ckpt_000000007000.pfck");
  REQUIRE(at6000.step == 6000);
  REQUIRE(at7000.step == 7000);
  CHECK(at6000.slot_order.empty());
  CHECK(at6000.flow.vx.empty());
  CHECK(at6000.settings.list_follows_flow);  // the default: from the next build on
  CHECK_FALSE(at6000.settings.adapt_skin);     // format 4's: the skin stays the scene's
  CHECK(at6000.settings.base_skin == at6000.settings.skin);
  const ContactParams params = parse_scene(at6000.scene_toml, "v2 checkpoint", dir).scene.contact;
  auto by_id = [](const GrainStore& g) {
    std::map<std::int64_t, std::vector<double>> s;
    for (std::size_t i = 0; i < g.size(); ++i)
      s[g.id[i]] = {g.x[i], g.y[i], g.z[i], g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i]};
    return s;
  };
  for (const bool follow : {false, true}) {
    CAPTURE(follow);
    CheckpointState state = at6000;
    state.settings.list_follows_flow = follow;
    Simulation sim = restore_checkpoint(std::move(state), params);
    while (sim.step < 7000) sim.advance();
    if (!follow) {
      // The plain bound rebuilds at the same steps: the forces are the same
      // arithmetic, so the end is the old build's to the last bit. (The
      // files come from an AVX-512 build; a portable build takes its square
      // roots otherwise, simd8.hpp, and agrees to round-off only.)
      // On another CPU the 14-bit estimates may differ in their last bits
      // (Intel specifies their error, not their bits), so bitwise equality
      // is a warning there and the kinetic energy is checked to 1e-6.
      CHECK(sim.list.builds() == at7000.neighbour_builds);
      GrainStore old = at7000.grains;
      CHECK(kinetic_energy(sim.grains).total() == doctest::Approx(kinetic_energy(old).total()).epsilon(1e-6));
#if defined(__AVX512F__)
      WARN(by_id(sim.grains) == by_id(at7000.grains));
#endif
    } else {
      CHECK(sim.list.builds() <= at7000.neighbour_builds);
      const double ke = kinetic_energy(sim.grains).total();
      GrainStore old = at7000.grains;
      CHECK(ke == doctest::Approx(kinetic_energy(old).total()).epsilon(1e-6));
    }
  }
}

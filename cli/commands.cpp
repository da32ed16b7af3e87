#include "cli/commands.hpp"

#include <omp.h>

#include <filesystem>
#include <optional>
#include <fstream>
#include <iostream>
#include <sstream>
#include <system_error>

#include "cli/run_loop.hpp"
#include "cli/scene_checks.hpp"
#include "cli/signals.hpp"
#include "cli/steady_watch.hpp"
#include "engine/force_loop.hpp"
#include "engine/memory_census.hpp"
#include "engine/scene_setup.hpp"
#include "io/build_info.hpp"
#include "io/checkpoint.hpp"
#include "io/contact_log_writer.hpp"
#include "io/h5md_writer.hpp"
#include "io/xdmf_writer.hpp"
#include "io/input_error.hpp"
#include "io/lammps_data.hpp"
#include "io/scene_toml.hpp"

namespace fs = std::filesystem;

namespace plugflow {

namespace {

int thread_count(int requested) {
  if (requested > 0) omp_set_num_threads(requested);
  return omp_get_max_threads();
}

void prepare_output_dir(const std::string& dir, bool overwrite) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) throw InputError(dir + ": exists and is not a directory");
    if (!fs::is_empty(dir, ec) && !overwrite)
      throw InputError(dir + ": output directory is not empty; choose another -o, resume it with `plugflow resume " +
                       dir + "`, or pass --overwrite to replace it");
    if (overwrite)
      for (const auto& entry : fs::directory_iterator(dir)) fs::remove_all(entry.path(), ec);
  }
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir + ": cannot create the output directory: " + ec.message());
}

}  // namespace

int check_command(const std::string& scene_path, bool force) {
  try {
    const SceneReadResult read = read_scene(scene_path);
    const Scene& scene = read.scene;
    std::int64_t imported = 0;
    if (scene.imports_grains()) imported = static_cast<std::int64_t>(read_lammps_data(scene.lammps_data, scene.frozen_types).grains.size());
    const int threads = thread_count(scene.threads);
    const SceneEstimates e = estimate(scene, imported, threads);
    std::cout << "scene           " << scene_path << "\n";
    print_estimates(std::cout, scene, e);
    std::cout << "defaults filled in (" << read.defaulted.size() << "):\n";
    for (const auto& d : read.defaulted) std::cout << "  " << d << "\n";
    if (dt_above_limit(scene, e, std::cerr) && !force) return 2;
    std::cout << "scene is valid\n";
    return 0;
  } catch (const InputError& e) {
    std::cerr << "plugflow check: " << e.what() << "\n";
    return 2;
  }
}

namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs the loop to its end and reports; shared by run and resume.
int drive(Simulation& sim, const Scene& scene, const std::string& scene_toml, const std::string& dir,
          std::ofstream& log, std::unique_ptr<H5mdWriter> dump, std::unique_ptr<ContactLogWriter> contacts,
          std::unique_ptr<SteadyWatch> steady) {
  const double start = wall_seconds();
  const std::int64_t first_step = sim.step;
  RunLoop loop(sim, scene, scene_toml, dir, log, std::move(dump), std::move(contacts), std::move(steady));
  if (loop.run() == RunOutcome::interrupted) return 0;
  const double seconds = wall_seconds() - start, stepping = loop.loop_seconds();
  const Observables obs = sim.observe();
  std::ostringstream done;
  // The rate is that of the stepping loop; the step-0 output and the
  // end-of-run checkpoint are in the second time.
  done << "done: " << sim.step - first_step << " steps in " << stepping << " s, "
       << static_cast<double>(sim.step - first_step) * static_cast<double>(sim.grains.mobile_count()) / stepping
       << " grain-steps/s, " << sim.list.builds() << " neighbour builds, energy budget residual "
       << obs.budget_residual << " (work done by gravity " << obs.work_gravity << "); " << seconds
       << " s with the step-0 output and the end-of-run checkpoint";
  if (sim.settings.skin != sim.settings.base_skin)  // (neighbour.skin_auto)
    done << "; list skin " << sim.settings.skin << " (the scene's " << sim.settings.base_skin
         << ", widened as the lists lived short)";
  const std::string memory = "memory: " + memory_census(sim).line(sim.grains.size());
  if (block_times_on()) log << block_times_table();  // bench/block_times.sh
  std::cerr << done.str() << "\n" << memory << "\n";
  log << done.str() << "\n" << memory << "\n" << std::flush;
  return 0;
}

// Turns the failures of a run into the exit status of SPEC 5 and a line in
// the log and in DIR/run_state.
template <class Body>
int guarded(const char* command, const std::string& dir, std::ofstream& log, Body&& body) {
  auto fail = [&](const std::string& kind, const std::string& what, int status) {
    std::cerr << "plugflow " << command << ": " << kind << what << "\n";
    if (log.is_open()) log << kind << what << "\n" << std::flush;
    if (log.is_open()) write_run_state(dir, "failed");
    return status;
  };
  try {
    return body();
  } catch (const InputError& e) {
    return fail("", e.what(), 2);
  } catch (const NumericalFailure& e) {
    return fail("numerical failure: ", e.what(), 3);
  } catch (const CheckpointWriteError& e) {
    return fail("I/O error: ", e.what(), 1);
  } catch (const std::system_error& e) {
    return fail("I/O error: ", e.what(), 1);
  }
}

}  // namespace

int run_command(const RunOptions& o) {
  std::ofstream log;
  return guarded("run", o.out_dir, log, [&] {
    const Scene scene = read_scene(o.scene_path).scene;
    // --threads is not part of the scene: the same scene on any thread count
    // is the same run, bit for bit, and its checkpoints say so.
    const int threads = thread_count(o.threads >= 0 ? o.threads : scene.threads);
    LammpsData imported;
    if (scene.imports_grains()) imported = read_lammps_data(scene.lammps_data, scene.frozen_types);
    const SceneEstimates e = estimate(scene, static_cast<std::int64_t>(imported.grains.size()), threads);
    if (dt_above_limit(scene, e, std::cerr) && !o.force) return 2;
    prepare_output_dir(o.out_dir, o.overwrite);
    // From here on a stop signal is honoured at the first step (with a
    // checkpoint), even if it arrives while the base is being built.
    signals::install();
    write_run_state(o.out_dir, "running");
    const std::string scene_toml = scene_to_toml(scene);
    std::ofstream(o.out_dir + "/scene.toml") << scene_toml;
    log.open(o.out_dir + "/log.txt");
    log << build_stamp() << "\nscene " << o.scene_path << "\noutput " << o.out_dir << "\nthreads " << threads
        << "\n";
    print_estimates(log, scene, e);
    log << std::flush;
    std::cerr << "plugflow: " << o.scene_path << " -> " << o.out_dir << " on " << threads << " thread(s)\n";
    auto progress = [&](const std::string& line) {
      std::cerr << line << "\n";
      log << line << "\n" << std::flush;
    };
    Simulation sim = scene.imports_grains() ? simulation_from_grains(scene, std::move(imported.grains), imported.box)
                                            : build_chute(scene, progress);
    progress("grains: " + std::to_string(sim.grains.size()) + " (" + std::to_string(sim.grains.mobile_count()) +
             " mobile)");
    sim.setup();
    auto dump = std::make_unique<H5mdWriter>(o.out_dir + "/dump.h5", sim.box, sim.grains.size());
    std::unique_ptr<ContactLogWriter> contacts;
    if (scene.contacts_log)
      contacts = std::make_unique<ContactLogWriter>(o.out_dir + "/contacts.h5", scene.dt, scene.contacts_definition,
                                                    scene.contacts_zmin, scene.contacts_zmax);
    std::unique_ptr<SteadyWatch> steady;
    if (scene.until_steady) steady = std::make_unique<SteadyWatch>(scene);
    return drive(sim, scene, scene_toml, o.out_dir, log, std::move(dump), std::move(contacts), std::move(steady));
  });
}

int resume_command(const std::string& dir, int threads_option) {
  std::ofstream log;
  return guarded("resume", dir, log, [&] {
    const std::string scene_path = dir + "/scene.toml";
    if (!fs::exists(scene_path)) throw InputError(dir + ": not a plugflow run directory (no scene.toml)");
    const Scene scene = read_scene(scene_path).scene;
    const std::string scene_toml = read_text(scene_path);
    const int threads = thread_count(threads_option >= 0 ? threads_option : scene.threads);
    const std::vector<std::string> candidates = list_checkpoints(dir);
    if (candidates.empty())
      throw InputError(dir + "/checkpoints: no checkpoint to resume from (the run was never checkpointed; start it "
                             "again with plugflow run)");
    std::optional<CheckpointState> state;
    for (const std::string& path : candidates) {
      try {
        state = read_checkpoint(path);
        break;
      } catch (const CheckpointError& e) {
        if (e.foreign) throw InputError(e.what());
        std::cerr << "plugflow resume: warning: skipping " << e.what() << "\n";
      }
    }
    if (!state) throw InputError(dir + "/checkpoints: no valid checkpoint (all " + std::to_string(candidates.size()) + " are damaged)");
    const std::string used = checkpoint_path(dir, state->step);
    if (state->scene_toml != scene_toml)
      throw InputError(used + ": the checkpoint was written for another scene than " + scene_path +
                       " (the scene file was changed or the checkpoint comes from another run)");
    signals::install();
    log.open(dir + "/log.txt", std::ios::app);
    log << build_stamp() << "\nresume from " << used << " at step " << state->step << " on " << threads
        << " thread(s)\n" << std::flush;
    std::cerr << "plugflow: resuming " << dir << " from step " << state->step << " (" << used << ") on " << threads
              << " thread(s)\n";
    const std::int64_t step = state->step, contact_rows = state->contact_log_rows;
    Simulation sim = restore_checkpoint(std::move(*state), scene.contact);
    // The watch gets the rows up to the checkpoint before the dump is cut back to them.
    std::unique_ptr<SteadyWatch> steady;
    if (scene.until_steady) {
      steady = std::make_unique<SteadyWatch>(scene);
      steady->load(dir + "/dump.h5", step, sim.grains.mobile_count());
    }
    auto dump = std::make_unique<H5mdWriter>(H5mdWriter::reopen(dir + "/dump.h5", step));
    write_xdmf(dir + "/dump.xmf", "dump.h5", sim.grains.size(), dump->frame_times());
    std::unique_ptr<ContactLogWriter> contacts;
    if (scene.contacts_log)
      contacts = std::make_unique<ContactLogWriter>(ContactLogWriter::reopen(dir + "/contacts.h5", contact_rows));
    return drive(sim, scene, scene_toml, dir, log, std::move(dump), std::move(contacts), std::move(steady));
  });
}

}  // namespace plugflow

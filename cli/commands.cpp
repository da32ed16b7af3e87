#include "cli/commands.hpp"

#include <omp.h>

#include <filesystem>
#include <fstream>
#include <iostream>

#include "cli/run_loop.hpp"
#include "cli/scene_checks.hpp"
#include "engine/scene_setup.hpp"
#include "io/build_info.hpp"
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

int run_command(const RunOptions& o) {
  Scene scene;
  std::ofstream log;
  try {
    scene = read_scene(o.scene_path).scene;
    if (o.threads >= 0) scene.threads = o.threads;
    const int threads = thread_count(scene.threads);
    LammpsData imported;
    if (scene.imports_grains()) imported = read_lammps_data(scene.lammps_data, scene.frozen_types);
    const SceneEstimates e = estimate(scene, static_cast<std::int64_t>(imported.grains.size()), threads);
    if (dt_above_limit(scene, e, std::cerr) && !o.force) return 2;
    prepare_output_dir(o.out_dir, o.overwrite);
    std::ofstream(o.out_dir + "/scene.toml") << scene_to_toml(scene);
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
    const double start = wall_seconds();
    RunLoop loop(sim, scene, o.out_dir, log);
    loop.run();
    const double seconds = wall_seconds() - start;
    const Observables obs = sim.observe();
    std::ostringstream done;
    done << "done: " << sim.step << " steps in " << seconds << " s, "
         << static_cast<double>(sim.step) * static_cast<double>(sim.grains.mobile_count()) / seconds
         << " grain-steps/s, " << sim.list.builds() << " neighbour builds, energy budget residual "
         << obs.budget_residual << " (work done by gravity " << obs.work_gravity << ")";
    progress(done.str());
    return 0;
  } catch (const InputError& e) {
    std::cerr << "plugflow run: " << e.what() << "\n";
    if (log.is_open()) log << "error: " << e.what() << "\n";
    return 2;
  } catch (const NumericalFailure& e) {
    std::cerr << "plugflow run: numerical failure: " << e.what() << "\n";
    if (log.is_open()) log << "numerical failure: " << e.what() << "\n";
    return 3;
  }
}

}  // namespace plugflow

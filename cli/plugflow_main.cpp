// plugflow: run, resume and check chute-flow scenes (SPEC 5).
#include <CLI/CLI.hpp>

#include <iostream>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "cli/commands.hpp"
#include "io/build_info.hpp"

int main(int argc, char** argv) {
#if defined(__GLIBC__)
  // Blocks of 256 KiB or more in their own mappings, given back to the
  // system when freed. glibc's default threshold rises to the largest block
  // freed so far (up to 32 MiB): after the data file's text is freed, the
  // store's and the list's temporaries would be carved from the heap, and
  // freed ones stay resident there (9 MB on the 125000-grain slab,
  // bench/memory.sh).
  mallopt(M_MMAP_THRESHOLD, 256 << 10);
#endif
  CLI::App app{"plugflow: DEM of cohesive granular flow down a rough incline"};
  app.set_version_flag("--version", plugflow::build_stamp());
  app.require_subcommand(1);

  plugflow::RunOptions run;
  auto* run_cmd = app.add_subcommand("run", "run a scene into an output directory");
  run_cmd->add_option("scene", run.scene_path, "scene file (TOML)")->required();
  run_cmd->add_option("-o,--output", run.out_dir, "output directory")->required();
  run_cmd->add_option("--threads", run.threads, "OpenMP threads (default: run.threads or OMP_NUM_THREADS)")
      ->check(CLI::PositiveNumber);
  run_cmd->add_flag("--force", run.force, "run even if dt is above the stability limit");
  run_cmd->add_flag("--overwrite", run.overwrite, "replace a non-empty output directory");

  std::string resume_dir;
  int resume_threads = -1;
  auto* resume_cmd = app.add_subcommand("resume", "continue a run from its newest valid checkpoint");
  resume_cmd->add_option("dir", resume_dir, "run directory")->required();
  resume_cmd->add_option("--threads", resume_threads, "OpenMP threads (may differ from the first run)")
      ->check(CLI::PositiveNumber);

  std::string check_scene;
  bool check_force = false;
  auto* check_cmd = app.add_subcommand("check", "validate a scene and print estimates without running");
  check_cmd->add_option("scene", check_scene, "scene file (TOML)")->required();
  check_cmd->add_flag("--force", check_force, "exit 0 even if dt is above the stability limit");

  plugflow::ExportOptions export_options;
  auto* export_cmd = app.add_subcommand("export-lammps", "write a run's state as a LAMMPS data file (atom_style sphere)");
  export_cmd->add_option("dir", export_options.run_dir, "run directory")->required();
  export_cmd->add_option("-o,--output", export_options.out_file, "data file to write")->required();
  export_cmd->add_option("--frame", export_options.frame,
                         "checkpoint: the newest valid checkpoint (default); last: the last complete dump frame");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int status = app.exit(e);
    return status == 0 ? 0 : 2;
  }
  if (*run_cmd) return plugflow::run_command(run);
  if (*check_cmd) return plugflow::check_command(check_scene, check_force);
  if (*resume_cmd) return plugflow::resume_command(resume_dir, resume_threads);
  if (*export_cmd) return plugflow::export_lammps_command(export_options);
  return 2;
}

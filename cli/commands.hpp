#pragma once
// The plugflow subcommands. Each returns the process exit status:
// 0 success, 2 bad input, 3 numerical failure (SPEC 5).
#include <string>

namespace plugflow {

struct RunOptions {
  std::string scene_path, out_dir;
  int threads = -1;  // -1: from the scene
  bool force = false, overwrite = false;
};

int run_command(const RunOptions& options);
int check_command(const std::string& scene_path, bool force);
int resume_command(const std::string& run_dir, int threads);

struct ExportOptions {
  std::string run_dir, out_file;
  std::string frame = "checkpoint";  // or "last": the last complete dump frame
};

// A run's state as a LAMMPS data file (cli/export_command.cpp).
int export_lammps_command(const ExportOptions& options);

}  // namespace plugflow

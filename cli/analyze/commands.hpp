#pragma once
// plugflow-analyze subcommands (SPEC 5). Each is one file in cli/analyze/
// and one line in the table of analyze_main.cpp. Each returns the exit
// status: 0 success, 2 bad input (missing or unreadable file, a dump without
// the needed fields, a window with no frames, no steady state when needed).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <functional>
#include <string>
#include <vector>

namespace plugflow::analyze {

// Options every subcommand has.
struct CommonOptions {
  std::vector<std::string> dirs;  // run directories
  bool json = false;              // one JSON object on stdout
};

// A subcommand adds its own options to `cmd` and returns the function to run.
using Command = std::function<int(const CommonOptions&)>;
Command add_profiles(CLI::App& cmd);
Command add_steady(CLI::App& cmd);
Command add_plug(CLI::App& cmd);
Command add_rheology(CLI::App& cmd);
Command add_contacts(CLI::App& cmd);
Command add_phase(CLI::App& cmd);

// Shared helper: a command not built yet says so (exit 2).
int not_implemented(const char* name);

// A number as the CSV files write it (%.10g).
std::string format_number(double v);

}  // namespace plugflow::analyze

#include "analysis/steady_state.hpp"

namespace plugflow::analyze {
// The steady-state test's options (steady_command.cpp), for every command
// that classifies runs: --window, --sigmas, ... each after `prefix` (e.g.
// "steady-" gives --steady-window where the plain names are taken).
// Defaults per run directory: the run's own thresholds, DIR/scene.toml
// [steady] (what run.until_steady applied; SteadyTest{} when DIR has no
// scene.toml, and a scene without a [steady] table has the same defaults),
// with only the options given on the command line overriding them. So
// `plugflow-analyze steady DIR` repeats the engine's verdict by default.
struct SteadyTestOptions {
  analysis::SteadyTest given;  // the command-line values (only those with count() > 0 are used)
  CLI::Option *window = nullptr, *sigmas = nullptr, *tolerance = nullptr, *rest_energy = nullptr,
              *blocks = nullptr, *min_windows = nullptr, *accel_ratio = nullptr;
  // The test for the run in `dir`: its scene's [steady] values, overridden
  // by the options given. InputError on a bad scene.toml.
  analysis::SteadyTest for_run(const std::string& dir) const;
};
void add_steady_test_options(CLI::App& cmd, SteadyTestOptions& options, const std::string& prefix = "");

}  // namespace plugflow::analyze

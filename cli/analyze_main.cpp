// plugflow-analyze: a run's files -> the paper's results (SPEC 4, 5).
#include <CLI/CLI.hpp>

#include <iostream>

#include "cli/analyze/commands.hpp"
#include "io/build_info.hpp"

namespace plugflow::analyze {
int not_implemented(const char* name) {
  std::cerr << "plugflow-analyze " << name << ": not implemented yet\n";
  return 2;
}

std::string format_number(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}
}  // namespace plugflow::analyze

int main(int argc, char** argv) {
  using namespace plugflow::analyze;
  CLI::App app{"plugflow-analyze: profiles, steady state, plug width, rheology, contact lifetimes, phase diagram"};
  app.set_version_flag("--version", plugflow::build_stamp());
  app.require_subcommand(1);
  struct Entry {
    const char* name;
    const char* help;
    Command (*add)(CLI::App&);
  };
  const Entry table[] = {
      {"profiles", "volume fraction, velocity, shear rate, temperature, coordination, stress against height", add_profiles},
      {"steady", "classify the run (no_flow, steady, unstable) and give the steady window", add_steady},
      {"plug", "plug width from the volume-fraction step and the shear rate, against the prediction", add_plug},
      {"rheology", "Bagnold and modified-Bagnold fits of the flowing layer", add_rheology},
      {"contacts", "contact-lifetime histogram from contacts.h5", add_contacts},
      {"phase", "one row per run: theta, A, H, class, mean velocity", add_phase},
  };
  CommonOptions common;
  std::vector<std::pair<CLI::App*, Command>> commands;
  for (const Entry& e : table) {
    CLI::App* cmd = app.add_subcommand(e.name, e.help);
    cmd->add_option("dirs", common.dirs, "run directories")->required()->check(CLI::ExistingDirectory);
    cmd->add_flag("--json", common.json, "print one JSON object on stdout");
    commands.emplace_back(cmd, e.add(*cmd));
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int status = app.exit(e);
    return status == 0 ? 0 : 2;
  }
  for (auto& [cmd, run] : commands)
    if (*cmd) return run(common);
  return 2;
}

#pragma once
// Runs the plugflow binary as a user would and captures what it says.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

namespace plugflow::testing {

struct CommandResult {
  int status = -1;
  std::string output;  // stdout and stderr
};

inline CommandResult run_plugflow(const std::string& args) {
  const auto out = std::filesystem::temp_directory_path() /
                   ("plugflow_cli_" + std::to_string(std::random_device{}()) + ".txt");
  const std::string command = std::string(PLUGFLOW_BINARY) + " " + args + " > " + out.string() + " 2>&1";
  const int raw = std::system(command.c_str());
  CommandResult r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  std::ifstream in(out);
  std::stringstream ss;
  ss << in.rdbuf();
  r.output = ss.str();
  std::filesystem::remove(out);
  return r;
}

// A scratch folder removed when the object goes away.
struct ScratchDir {
  std::filesystem::path path;
  ScratchDir() {
    path = std::filesystem::temp_directory_path() / ("plugflow_scratch_" + std::to_string(std::random_device{}()));
    std::filesystem::create_directories(path);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::string file(const std::string& name, const std::string& text) const {
    std::ofstream(path / name) << text;
    return (path / name).string();
  }
};

}  // namespace plugflow::testing

#pragma once
// Runs the plugflow binary as a user would and captures what it says.
#include <fcntl.h>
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
  std::string output;             // stdout, then stderr
  std::string stdout_text, stderr_text;
};

inline std::string slurp_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs `binary args` through the shell and captures its exit status and output.
inline CommandResult run_binary(const std::string& binary, const std::string& args) {
  const auto base = std::filesystem::temp_directory_path() / ("plugflow_cli_" + std::to_string(std::random_device{}()));
  const auto out = base.string() + ".out", err = base.string() + ".err";
  const int raw = std::system((binary + " " + args + " > " + out + " 2> " + err).c_str());
  CommandResult r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  r.stdout_text = slurp_file(out);
  r.stderr_text = slurp_file(err);
  r.output = r.stdout_text + r.stderr_text;
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return r;
}

inline CommandResult run_plugflow(const std::string& args) { return run_binary(PLUGFLOW_BINARY, args); }
inline CommandResult run_analyze(const std::string& args) { return run_binary(PLUGFLOW_ANALYZE_BINARY, args); }

// A scratch folder removed when the object goes away.
struct ScratchDir {
  std::filesystem::path path;
  ScratchDir() {
    path = std::filesystem::temp_directory_path() / ("plugflow_scratch_" + std::to_string(std::random_device{}()));
    std::filesystem::create_directories(path);
  }
  ~ScratchDir() {
    if (std::getenv("PLUGFLOW_KEEP_SCRATCH")) return;  // to look at a failed test's files
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  // Writes `text` to the file `name` in the folder; returns its path.
  std::string file(const std::string& name, const std::string& text) const {
    std::ofstream(path / name) << text;
    return (path / name).string();
  }
  std::string path_of(const std::string& name) const { return (path / name).string(); }
  std::string str() const { return path.string(); }
};

}  // namespace plugflow::testing

#include <spawn.h>
#include <csignal>
#include <vector>

extern char** environ;

namespace plugflow::testing {

// Starts plugflow in the background (output to log_path); returns its pid.
inline pid_t spawn_plugflow(const std::vector<std::string>& args, const std::string& log_path) {
  std::vector<std::string> argv_s{PLUGFLOW_BINARY};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

// Waits for a spawned process; returns its exit status, or -signal if killed.
inline int wait_plugflow(pid_t pid) {
  int raw = 0;
  waitpid(pid, &raw, 0);
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : -WTERMSIG(raw);
}

inline std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace plugflow::testing

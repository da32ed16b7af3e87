// plugflow-analyze profiles (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_profiles(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("profiles"); };
}
}  // namespace plugflow::analyze

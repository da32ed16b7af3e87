// plugflow-analyze phase (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_phase(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("phase"); };
}
}  // namespace plugflow::analyze

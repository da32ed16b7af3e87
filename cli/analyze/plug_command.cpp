// plugflow-analyze plug (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_plug(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("plug"); };
}
}  // namespace plugflow::analyze

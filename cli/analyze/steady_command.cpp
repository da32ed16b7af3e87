// plugflow-analyze steady (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_steady(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("steady"); };
}
}  // namespace plugflow::analyze

// plugflow-analyze rheology (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_rheology(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("rheology"); };
}
}  // namespace plugflow::analyze

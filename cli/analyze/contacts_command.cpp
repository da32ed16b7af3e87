// plugflow-analyze contacts (placeholder until its issue-4 step lands).
#include "cli/analyze/commands.hpp"

namespace plugflow::analyze {
Command add_contacts(CLI::App&) {
  return [](const CommonOptions&) { return not_implemented("contacts"); };
}
}  // namespace plugflow::analyze

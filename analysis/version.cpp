#include "analysis/analysis.hpp"

namespace plugflow::analysis {
const char* library_name() { return "plugflow-analysis"; }
}  // namespace plugflow::analysis

// Placeholder translation unit until the first measurement lands, so the
// analysis library always has a source.
#include "analysis/analysis.hpp"

#include "io/build_info.hpp"

#include "plugflow_git.h"  // generated at build time (cmake/git_stamp.cmake)

namespace plugflow {
std::string build_stamp() {
  return std::string("plugflow ") + PLUGFLOW_VERSION + " (git " + PLUGFLOW_GIT + ", " + __VERSION__ + ")";
}
}  // namespace plugflow

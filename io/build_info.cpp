#include "io/build_info.hpp"

namespace plugflow {
std::string build_stamp() {
  return std::string("plugflow ") + PLUGFLOW_VERSION + " (git " + PLUGFLOW_GIT + ", " + __VERSION__ + ")";
}
}  // namespace plugflow

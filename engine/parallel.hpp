#pragma once
// Below this many grains a loop runs on one thread: forking a team costs more
// than the loop, and an oversubscribed machine makes it far worse. Results do
// not depend on it (every reduction is summed in fixed blocks); tests set it
// to 0 to exercise the threaded paths on small systems.
#include <cstddef>

namespace plugflow {
inline std::size_t& parallel_threshold() {
  static std::size_t grains = 2048;
  return grains;
}
}  // namespace plugflow

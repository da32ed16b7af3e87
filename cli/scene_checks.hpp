#pragma once
// Estimates and limits that both `check` and `run` print or enforce.
#include <cstdint>
#include <ostream>

#include "engine/scene.hpp"
#include "engine/stability.hpp"

namespace plugflow {

struct SceneEstimates {
  CollisionEstimates collision;
  std::int64_t grains = 0;        // base + pile (base estimated), or imported
  double pile_height = 0;         // settled height H, d (estimate for piles)
  double plug_width = 0;          // paper eq. 10, d (0 without cohesion)
  std::int64_t settle_steps = 0;  // at most
  double bytes_per_grain = 0, memory_bytes = 0;
  double grain_steps = 0, seconds_estimate = 0;
  double rate_per_thread = 0;  // grain-steps/s the estimate assumes
  int threads = 1;
};

SceneEstimates estimate(const Scene& scene, std::int64_t imported_grains, int threads);
void print_estimates(std::ostream& out, const Scene& scene, const SceneEstimates& e);
// True (and a message on err) when dt exceeds the stability limit.
bool dt_above_limit(const Scene& scene, const SceneEstimates& e, std::ostream& err);

}  // namespace plugflow

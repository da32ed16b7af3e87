// Block averaging over time (see block_average.hpp).
#include "analysis/block_average.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace plugflow::analysis {

std::size_t block_count(std::size_t n, std::size_t wanted) {
  if (n == 0) return 0;
  return std::clamp<std::size_t>(wanted, 1, n);
}

std::size_t block_of(std::size_t i, std::size_t n, std::size_t blocks) {
  if (n == 0 || blocks == 0) return 0;
  return std::min(blocks - 1, i * blocks / n);
}

double block_error(const std::vector<double>& v) {
  double sum = 0.0;
  std::size_t b = 0;
  for (double x : v)
    if (std::isfinite(x)) {
      sum += x;
      ++b;
    }
  if (b < 2) return std::numeric_limits<double>::quiet_NaN();
  const double mean = sum / static_cast<double>(b);
  double ss = 0.0;
  for (double x : v)
    if (std::isfinite(x)) ss += (x - mean) * (x - mean);
  const double bd = static_cast<double>(b);
  return std::sqrt(ss / (bd - 1.0)) / std::sqrt(bd);
}

BlockStats block_average(const std::vector<double>& series, std::size_t wanted_blocks) {
  BlockStats s;
  const std::size_t n = series.size();
  s.blocks = block_count(n, wanted_blocks);
  if (n == 0) {
    s.mean = s.error = std::numeric_limits<double>::quiet_NaN();
    return s;
  }
  std::vector<double> sums(s.blocks, 0.0), counts(s.blocks, 0.0);
  double total = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t b = block_of(i, n, s.blocks);
    sums[b] += series[i];
    counts[b] += 1.0;
    total += series[i];
  }
  for (std::size_t b = 0; b < s.blocks; ++b) sums[b] /= counts[b];
  s.mean = total / static_cast<double>(n);
  s.error = block_error(sums);
  return s;
}

}  // namespace plugflow::analysis

#pragma once
// Block averaging over time (SPEC 4 error bars): the frames of a window are
// split into B consecutive blocks of (nearly) equal length; a quantity is
// estimated from each block on its own, and its standard error is the
// sample standard deviation of the B block estimates over sqrt(B).
#include <cstddef>
#include <vector>

namespace plugflow::analysis {

// Blocks used for n frames when `wanted` are asked for: min(wanted, n), at
// least 1 (0 frames: 0 blocks).
std::size_t block_count(std::size_t n, std::size_t wanted);

// Block of frame i (0 <= i < n) when n frames are split into `blocks`
// consecutive blocks whose sizes differ by at most one.
std::size_t block_of(std::size_t i, std::size_t n, std::size_t blocks);

// Standard error from block estimates: sample standard deviation (divisor
// B - 1) over sqrt(B), over the finite values only; NaN if fewer than 2.
double block_error(const std::vector<double>& block_estimates);

struct BlockStats {
  double mean = 0.0;   // mean of the whole series
  double error = 0.0;  // block_error of the block means
  std::size_t blocks = 0;
};
// Mean and block error of a scalar time series (equal weight per entry).
BlockStats block_average(const std::vector<double>& series, std::size_t wanted_blocks);

}  // namespace plugflow::analysis

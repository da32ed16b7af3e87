#include "engine/flow_reference.hpp"

#include <algorithm>
#include <cmath>

namespace plugflow {

void FlowReference::reset(std::size_t n, double reach_of_pairs) {
  z_min = 0.0;
  layer = 1.0;
  vx.assign(1, 0.0);
  vy.assign(1, 0.0);
  vz.assign(1, 0.0);
  slope = speed = 0.0;
  pair_reach = reach_of_pairs;
  drifts = reorder_every = next_reorder = 0;
  grain_vx.assign(n, 0.0f);
  grain_vy.assign(n, 0.0f);
  grain_vz.assign(n, 0.0f);
}

void FlowReference::fit(const GrainStore& g, double thickness) {
  const std::size_t n = g.size();
  if (n == 0 || !(thickness > 0.0)) return;
  const auto [lo, hi] = std::minmax_element(g.z_built.begin(), g.z_built.end());
  if (!std::isfinite(*hi - *lo)) return;  // a broken state: V = 0 stays (the run's health check stops it)
  z_min = *lo;
  layer = std::max(thickness, (*hi - *lo) / 4096.0);  // at most about 4096 layers, however tall the scene
  const std::size_t nodes = static_cast<std::size_t>(std::floor((*hi - z_min) / layer)) + 1;
  // Sums in fixed point (2^-40 d/tau), exact whatever the order: the
  // profile does not depend on the storage order.
  using Sum = __int128;
  constexpr double kUnit = 0x1p40;
  auto fixed = [&](double v) { return static_cast<Sum>(std::nearbyint(v * kUnit)); };
  std::vector<Sum> sum_x(nodes, 0), sum_y(nodes, 0), sum_z(nodes, 0);
  std::vector<double> count(nodes, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t k = std::min(nodes - 1, static_cast<std::size_t>(std::floor((g.z_built[i] - z_min) / layer)));
    count[k] += 1.0;
    if (g.frozen[i]) continue;
    const double v_max = std::max({std::fabs(g.vx[i]), std::fabs(g.vy[i]), std::fabs(g.vz[i])});
    if (!(v_max < 1e15)) return;  // a broken state (or absurd speeds): V = 0 stays
    sum_x[k] += fixed(g.vx[i]);
    sum_y[k] += fixed(g.vy[i]);
    sum_z[k] += fixed(g.vz[i]);
  }
  vx.assign(nodes, 0.0);
  vy.assign(nodes, 0.0);
  vz.assign(nodes, 0.0);
  for (std::size_t k = 0; k < nodes; ++k) {
    if (count[k] == 0.0) continue;
    vx[k] = static_cast<double>(sum_x[k]) / kUnit / count[k];
    vy[k] = static_cast<double>(sum_y[k]) / kUnit / count[k];
    vz[k] = static_cast<double>(sum_z[k]) / kUnit / count[k];
  }
  // Empty layers (never the first or the last): on the line between the
  // nearest filled ones, which leaves the slope as it was.
  for (std::size_t k = 0; k < nodes;) {
    if (count[k] > 0.0) {
      ++k;
      continue;
    }
    std::size_t next = k;
    while (count[next] == 0.0) ++next;
    const std::size_t before = k - 1;
    for (std::size_t m = k; m < next; ++m) {
      const double f = static_cast<double>(m - before) / static_cast<double>(next - before);
      vx[m] = vx[before] + f * (vx[next] - vx[before]);
      vy[m] = vy[before] + f * (vy[next] - vy[before]);
      vz[m] = vz[before] + f * (vz[next] - vz[before]);
    }
    k = next;
  }
  slope = speed = 0.0;
  for (std::size_t k = 0; k < nodes; ++k) {
    speed = std::max(speed, std::sqrt(vx[k] * vx[k] + vy[k] * vy[k] + vz[k] * vz[k]));
    if (k + 1 == nodes) break;
    const double dx = vx[k + 1] - vx[k], dy = vy[k + 1] - vy[k], dz = vz[k + 1] - vz[k];
    // Rounded up a little: the bound must not be below the true slope.
    slope = std::max(slope, std::sqrt(dx * dx + dy * dy + dz * dz) / layer * (1.0 + 1e-12));
  }
  assign(g);
}

void FlowReference::velocity_at(double z, double& ux, double& uy, double& uz) const {
  const std::size_t nodes = vx.size();
  if (nodes < 2) {
    ux = nodes ? vx[0] : 0.0;
    uy = nodes ? vy[0] : 0.0;
    uz = nodes ? vz[0] : 0.0;
    return;
  }
  const double t = (z - z_min) / layer - 0.5;
  const double k_real = std::clamp(std::floor(t), 0.0, static_cast<double>(nodes - 2));
  const auto k = static_cast<std::size_t>(k_real);
  const double f = std::clamp(t - k_real, 0.0, 1.0);
  ux = vx[k] + f * (vx[k + 1] - vx[k]);
  uy = vy[k] + f * (vy[k + 1] - vy[k]);
  uz = vz[k] + f * (vz[k + 1] - vz[k]);
}

void FlowReference::assign(const GrainStore& g) {
  const std::size_t n = g.size();
  grain_vx.resize(n);
  grain_vy.resize(n);
  grain_vz.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    double ux, uy, uz;
    velocity_at(g.z_built[i], ux, uy, uz);
    grain_vx[i] = static_cast<float>(ux);
    grain_vy[i] = static_cast<float>(uy);
    grain_vz[i] = static_cast<float>(uz);
  }
}

}  // namespace plugflow

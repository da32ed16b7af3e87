#include "engine/flow_reference.hpp"
#include "engine/parallel.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>

namespace plugflow {

void FlowReference::reset(std::size_t n, double reach_of_pairs) {
  z_min = 0.0;
  layer = 1.0;
  for (std::vector<double>* v : {&vx, &vy, &vz, &ax, &ay, &az}) v->assign(1, 0.0);
  slope = speed = slope_a = speed_a = 0.0;
  pair_reach = reach_of_pairs;
  drifts = reorder_every = next_reorder = 0;
  for (AlignedVector<float>* v : {&grain_vx, &grain_vy, &grain_vz, &grain_ax, &grain_ay, &grain_az}) v->assign(n, 0.0f);
}

FlowReference FlowReference::take_profile() {
  FlowReference p;
  p.z_min = z_min;
  p.layer = layer;
  p.vx = std::move(vx);
  p.vy = std::move(vy);
  p.vz = std::move(vz);
  p.drifts = drifts;
  return p;
}

void FlowReference::fit(const GrainStore& g, double thickness, const FlowReference& previous, double age) {
  const std::size_t n = g.size();
  if (n == 0 || !(thickness > 0.0)) return;
  const auto [lo, hi] = std::minmax_element(g.z_built.begin(), g.z_built.end());
  if (!std::isfinite(*hi - *lo)) return;  // a broken state: V = 0 stays (the run's health check stops it)
  z_min = *lo;
  layer = std::max(thickness, (*hi - *lo) / 4096.0);  // at most about 4096 layers, however tall the scene
  const std::size_t nodes = static_cast<std::size_t>(std::floor((*hi - z_min) / layer)) + 1;
  // Sums in fixed point (2^-40 d/tau), exact whatever the order: the
  // profile depends neither on the storage order nor on the threads (each
  // sums its share of the grains, then the shares are added).
  __extension__ typedef __int128 Sum;
  constexpr double kUnit = 0x1p40;
  auto fixed = [&](double v) { return static_cast<Sum>(std::nearbyint(v * kUnit)); };
  const std::size_t threads = n > parallel_threshold() ? static_cast<std::size_t>(omp_get_max_threads()) : 1;
  // Thread t's sums of x, y, z from sum_stride * t, its counts from
  // count_stride * t (a cache line apart: no line shared).
  const std::size_t sum_stride = 3 * nodes + 4, count_stride = nodes + 8;
  std::vector<Sum> sums(sum_stride * threads, 0);
  std::vector<std::int64_t> counts(count_stride * threads, 0);
  bool broken = false;
#pragma omp parallel num_threads(static_cast<int>(threads)) if (threads > 1)
  {
    const std::size_t t = static_cast<std::size_t>(omp_get_thread_num());
    Sum* sum = sums.data() + sum_stride * t;
    std::int64_t* in_layer = counts.data() + count_stride * t;
    bool bad = false;
#pragma omp for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t k = std::min(nodes - 1, static_cast<std::size_t>(std::floor((g.z_built[i] - z_min) / layer)));
      ++in_layer[k];
      if (g.frozen[i]) continue;
      const double v_max = std::max({std::fabs(g.vx[i]), std::fabs(g.vy[i]), std::fabs(g.vz[i])});
      if (!(v_max < 1e15)) bad = true;  // a broken state (or absurd speeds)
      if (bad) continue;
      sum[k] += fixed(g.vx[i]);
      sum[nodes + k] += fixed(g.vy[i]);
      sum[2 * nodes + k] += fixed(g.vz[i]);
    }
    if (bad) {
#pragma omp atomic write
      broken = true;
    }
  }
  if (broken) return;  // V = 0 stays (the run's health check stops it)
  std::vector<Sum> sum_x(nodes, 0), sum_y(nodes, 0), sum_z(nodes, 0);
  std::vector<double> count(nodes, 0.0);
  for (std::size_t t = 0; t < threads; ++t) {
    for (std::size_t k = 0; k < nodes; ++k) {
      sum_x[k] += sums[sum_stride * t + k];
      sum_y[k] += sums[sum_stride * t + nodes + k];
      sum_z[k] += sums[sum_stride * t + 2 * nodes + k];
      count[k] += static_cast<double>(counts[count_stride * t + k]);
    }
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
  // A: how V changed at each node since the previous build.
  for (std::vector<double>* v : {&ax, &ay, &az}) v->assign(nodes, 0.0);
  if (age > 0.0) {
    for (std::size_t k = 0; k < nodes; ++k) {
      double px, py, pz;
      previous.velocity_at(z_min + (static_cast<double>(k) + 0.5) * layer, px, py, pz);
      ax[k] = (vx[k] - px) / age;
      ay[k] = (vy[k] - py) / age;
      az[k] = (vz[k] - pz) / age;
    }
  }
  // Slopes rounded up a little: the bound must not be below the true one.
  auto slope_and_speed = [&](const std::vector<double>& px, const std::vector<double>& py,
                             const std::vector<double>& pz, double& slope_of, double& speed_of) {
    slope_of = speed_of = 0.0;
    for (std::size_t k = 0; k < nodes; ++k) {
      speed_of = std::max(speed_of, std::sqrt(px[k] * px[k] + py[k] * py[k] + pz[k] * pz[k]) * (1.0 + 1e-12));
      if (k + 1 == nodes) break;
      const double dx = px[k + 1] - px[k], dy = py[k + 1] - py[k], dz = pz[k + 1] - pz[k];
      slope_of = std::max(slope_of, std::sqrt(dx * dx + dy * dy + dz * dz) / layer * (1.0 + 1e-12));
    }
  };
  slope_and_speed(vx, vy, vz, slope, speed);
  slope_and_speed(ax, ay, az, slope_a, speed_a);
  assign(g);
}

void FlowReference::at(const std::vector<double>& px, const std::vector<double>& py, const std::vector<double>& pz,
                       double z, double& ux, double& uy, double& uz) const {
  const std::size_t nodes = px.size();
  if (nodes < 2) {
    ux = nodes ? px[0] : 0.0;
    uy = nodes ? py[0] : 0.0;
    uz = nodes ? pz[0] : 0.0;
    return;
  }
  const double t = (z - z_min) / layer - 0.5;
  const double k_real = std::clamp(std::floor(t), 0.0, static_cast<double>(nodes - 2));
  const auto k = static_cast<std::size_t>(k_real);
  const double f = std::clamp(t - k_real, 0.0, 1.0);
  ux = px[k] + f * (px[k + 1] - px[k]);
  uy = py[k] + f * (py[k + 1] - py[k]);
  uz = pz[k] + f * (pz[k + 1] - pz[k]);
}

void FlowReference::release_grain_flow() {
  for (AlignedVector<float>* v : {&grain_vx, &grain_vy, &grain_vz, &grain_ax, &grain_ay, &grain_az})
    AlignedVector<float>().swap(*v);
}

void FlowReference::assign(const GrainStore& g) {
  const std::size_t n = g.size();
  for (AlignedVector<float>* v : {&grain_vx, &grain_vy, &grain_vz, &grain_ax, &grain_ay, &grain_az}) v->resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    double ux, uy, uz;
    velocity_at(g.z_built[i], ux, uy, uz);
    grain_vx[i] = static_cast<float>(ux);
    grain_vy[i] = static_cast<float>(uy);
    grain_vz[i] = static_cast<float>(uz);
    acceleration_at(g.z_built[i], ux, uy, uz);
    grain_ax[i] = static_cast<float>(ux);
    grain_ay[i] = static_cast<float>(uy);
    grain_az[i] = static_cast<float>(uz);
  }
}

}  // namespace plugflow

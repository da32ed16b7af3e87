#include "engine/integrator.hpp"
#include "engine/parallel.hpp"

#include <algorithm>
#include <vector>

namespace plugflow {

namespace {
constexpr double kInertiaFactor = 0.4;  // solid sphere
constexpr std::size_t kBlock = 4096;
}

void kick_and_drift(GrainStore& g, double dt) {
  const double half_dt = 0.5 * dt;
  const std::size_t n = g.size();
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    if (g.frozen[i]) continue;
    const double kick_m = half_dt / g.mass[i];
    g.vx[i] += kick_m * g.fx[i];
    g.vy[i] += kick_m * g.fy[i];
    g.vz[i] += kick_m * g.fz[i];
    g.x[i] += dt * g.vx[i];
    g.y[i] += dt * g.vy[i];
    g.z[i] += dt * g.vz[i];
    const double kick_i = half_dt / kInertiaFactor / (g.radius[i] * g.radius[i] * g.mass[i]);
    g.wx[i] += kick_i * g.tx[i];
    g.wy[i] += kick_i * g.ty[i];
    g.wz[i] += kick_i * g.tz[i];
  }
}

void kick(GrainStore& g, double dt) {
  const double half_dt = 0.5 * dt;
  const std::size_t n = g.size();
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    if (g.frozen[i]) continue;
    const double kick_m = half_dt / g.mass[i];
    g.vx[i] += kick_m * g.fx[i];
    g.vy[i] += kick_m * g.fy[i];
    g.vz[i] += kick_m * g.fz[i];
    const double kick_i = half_dt / kInertiaFactor / (g.radius[i] * g.radius[i] * g.mass[i]);
    g.wx[i] += kick_i * g.tx[i];
    g.wy[i] += kick_i * g.ty[i];
    g.wz[i] += kick_i * g.tz[i];
  }
}

KineticEnergy kinetic_energy(const GrainStore& g) {
  // Block sums in a fixed order: the result does not depend on the thread count.
  const std::size_t n = g.size();
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<KineticEnergy> partial(blocks);
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t b = 0; b < blocks; ++b) {
    KineticEnergy e;
    for (std::size_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i) {
      if (g.frozen[i]) continue;
      const double m = g.mass[i];
      e.translational += 0.5 * m * (g.vx[i] * g.vx[i] + g.vy[i] * g.vy[i] + g.vz[i] * g.vz[i]);
      const double inertia = kInertiaFactor * m * g.radius[i] * g.radius[i];
      e.rotational += 0.5 * inertia * (g.wx[i] * g.wx[i] + g.wy[i] * g.wy[i] + g.wz[i] * g.wz[i]);
    }
    partial[b] = e;
  }
  KineticEnergy total;
  for (const auto& e : partial) {
    total.translational += e.translational;
    total.rotational += e.rotational;
  }
  return total;
}

}  // namespace plugflow

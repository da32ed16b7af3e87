#include "engine/integrator.hpp"
#include "engine/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace plugflow {

namespace {
constexpr std::size_t kBlock = 4096;
}

namespace {
// Raw views for the update loops: restrict lets them vectorise (every array
// is a double, so without it each store could alias every load).
struct Motion {
  double* __restrict x;
  double* __restrict y;
  double* __restrict z;
  double* __restrict vx;
  double* __restrict vy;
  double* __restrict vz;
  double* __restrict wx;
  double* __restrict wy;
  double* __restrict wz;
  const double* __restrict fx;
  const double* __restrict fy;
  const double* __restrict fz;
  const double* __restrict tx;
  const double* __restrict ty;
  const double* __restrict tz;
  const double* __restrict mass;
  const double* __restrict radius;
  const std::uint8_t* __restrict frozen;
  explicit Motion(GrainStore& g)
      : x(g.x.data()), y(g.y.data()), z(g.z.data()), vx(g.vx.data()), vy(g.vy.data()), vz(g.vz.data()),
        wx(g.wx.data()), wy(g.wy.data()), wz(g.wz.data()), fx(g.fx.data()), fy(g.fy.data()), fz(g.fz.data()),
        tx(g.tx.data()), ty(g.ty.data()), tz(g.tz.data()), mass(g.mass.data()), radius(g.radius.data()),
        frozen(g.frozen.data()) {}
};

}  // namespace

DriftExtent kick_and_drift(GrainStore& g, FlowReference& flow, double dt, double skin) {
  const std::size_t n = g.size();
  const Motion m(g);
  double* __restrict x = m.x;
  double* __restrict y = m.y;
  double* __restrict z = m.z;
  double* __restrict vx = m.vx;
  double* __restrict vy = m.vy;
  double* __restrict vz = m.vz;
  double* __restrict wx = m.wx;
  double* __restrict wy = m.wy;
  double* __restrict wz = m.wz;
  const double* __restrict fx = m.fx;
  const double* __restrict fy = m.fy;
  const double* __restrict fz = m.fz;
  const double* __restrict tx = m.tx;
  const double* __restrict ty = m.ty;
  const double* __restrict tz = m.tz;
  const double* __restrict mass = m.mass;
  const double* __restrict radius = m.radius;
  const double* __restrict x_built = g.x_built.data();
  const double* __restrict y_built = g.y_built.data();
  const double* __restrict z_built = g.z_built.data();
  const std::uint8_t* __restrict frozen = m.frozen;
  const float* __restrict ux = flow.grain_vx.data();
  const float* __restrict uy = flow.grain_vy.data();
  const float* __restrict uz = flow.grain_vz.data();
  const float* __restrict ax = flow.grain_ax.data();
  const float* __restrict ay = flow.grain_ay.data();
  const float* __restrict az = flow.grain_az.data();
  // FlowReference's cv and ca since the build, after this drift.
  const double cv = FlowReference::since_build_v(flow.drifts + 1, dt), ca = FlowReference::since_build_a(flow.drifts + 1, dt);
  int exceeded = 0;
  double off_sq = 0.0;
#pragma omp parallel for simd schedule(static) reduction(| : exceeded) reduction(max : off_sq) \
    if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    if (frozen[i]) {  // where it was built; V need not vanish there
      off_sq = std::max(off_sq, FlowReference::off_sq(0.0, 0.0, 0.0, double{ux[i]}, double{uy[i]}, double{uz[i]},
                                                      double{ax[i]}, double{ay[i]}, double{az[i]}, cv, ca));
      continue;
    }
    const double kick_m = half_kick_per_force(dt, mass[i]);
    vx[i] = std::fma(kick_m, fx[i], vx[i]);
    vy[i] = std::fma(kick_m, fy[i], vy[i]);
    vz[i] = std::fma(kick_m, fz[i], vz[i]);
    x[i] = std::fma(dt, vx[i], x[i]);
    y[i] = std::fma(dt, vy[i], y[i]);
    z[i] = std::fma(dt, vz[i], z[i]);
    const double kick_i = half_kick_per_torque(dt, mass[i], radius[i]);
    wx[i] = std::fma(kick_i, tx[i], wx[i]);
    wy[i] = std::fma(kick_i, ty[i], wy[i]);
    wz[i] = std::fma(kick_i, tz[i], wz[i]);
    const double dx = x[i] - x_built[i], dy = y[i] - y_built[i], dz = z[i] - z_built[i];
    exceeded |= beyond_skin(dx, dy, dz, skin) ? 1 : 0;
    off_sq = std::max(off_sq, FlowReference::off_sq(dx, dy, dz, double{ux[i]}, double{uy[i]}, double{uz[i]},
                                                    double{ax[i]}, double{ay[i]}, double{az[i]}, cv, ca));
  }
  ++flow.drifts;
  return {exceeded != 0, std::sqrt(off_sq)};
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
      const double inertia = moment_of_inertia(m, g.radius[i]);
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

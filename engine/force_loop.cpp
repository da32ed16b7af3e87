#include "engine/force_loop.hpp"
#include "engine/parallel.hpp"

#include <cmath>

#include "engine/laws/gaussian_cohesion.hpp"
#include "engine/laws/normal_hooke.hpp"
#include "engine/laws/tangential_history.hpp"

namespace plugflow {

namespace {

constexpr std::size_t kBlock = 512;  // grains per reduction block

struct Laws {
  laws::NormalHooke normal;
  laws::GaussianCohesion cohesion;
  double kt, gamma_t, mu, reach;
};

template <class Cohesion, bool kDamped, bool kMeasure, bool kVirial>
EnergyTally force_kernel(GrainStore& g, NeighbourList& list, const Box& box, const Laws& laws_in,
                         const ForceRequest& req) {
  const Cohesion cohesion = [&] {
    if constexpr (Cohesion::enabled) return laws_in.cohesion;
    else return Cohesion{};
  }();
  const laws::NormalHooke normal = laws_in.normal;
  const laws::TangentialHistory<kDamped> tangential{laws_in.kt, laws_in.gamma_t, laws_in.mu};
  const double reach = laws_in.reach;
  const bool cohesive_contacts = req.cohesive_contacts;
  (void)cohesive_contacts;  // unused without cohesion
  const double dt = req.dt;
  const bool setup = !req.advance_history;
  const std::size_t n = g.size();
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<EnergyTally> partial(blocks);
  std::vector<std::vector<ContactEnd>> ended(req.ended ? blocks : 0);
  double* virial = kVirial ? req.virial->data() : nullptr;

#pragma omp parallel for schedule(dynamic, 1) if (n > parallel_threshold())
  for (std::size_t b = 0; b < blocks; ++b) {
    EnergyTally t;
    const std::size_t end = std::min(n, (b + 1) * kBlock);
    for (std::size_t i = b * kBlock; i < end; ++i) {
      if constexpr (kVirial) for (int k = 0; k < 9; ++k) virial[9 * i + k] = 0.0;
      if (g.frozen[i]) {
        g.fx[i] = g.fy[i] = g.fz[i] = 0.0;
        g.tx[i] = g.ty[i] = g.tz[i] = 0.0;
        continue;
      }
      const double xi = g.x[i], yi = g.y[i], zi = g.z[i];
      const double vxi = g.vx[i], vyi = g.vy[i], vzi = g.vz[i];
      const double wxi = g.wx[i], wyi = g.wy[i], wzi = g.wz[i];
      const double ri = g.radius[i], mi = g.mass[i];
      const std::int64_t idi = g.id[i];
      double spring[3] = {0, 0, 0}, damping[3] = {0, 0, 0}, cohesive[3] = {0, 0, 0};
      double friction[3] = {0, 0, 0}, torque[3] = {0, 0, 0};

      for (std::size_t s = list.offset[i]; s < list.offset[i + 1]; ++s) {
        const std::uint32_t j = list.neighbour[s];
        const bool i_is_a = idi < g.id[j];
        const double sign = i_is_a ? 1.0 : -1.0;
        // Pair vectors in the orientation a -> b (a = smaller id): identical on both sides.
        const double dx = box.image_x(sign * (xi - g.x[j]));
        const double dy = box.image_y(sign * (yi - g.y[j]));
        const double dz = sign * (zi - g.z[j]);
        const double rsq = dx * dx + dy * dy + dz * dz;
        const double rj = g.radius[j];
        const double radsum = ri + rj;
        const bool owner = i_is_a || g.frozen[j];  // counts the pair once
        const double interact = radsum + reach;
        if (rsq >= interact * interact) {
          if (list.begin_step[s] >= 0) {
            if (owner && req.ended) {
              const double zb = i_is_a ? g.z[j] : zi, rb = i_is_a ? rj : ri;
              const double r = std::sqrt(rsq);
              ended[b].push_back({std::min(idi, g.id[j]), std::max(idi, g.id[j]), list.begin_step[s], req.step,
                                  list.begin_height[s], zb + (rb - 0.5 * (radsum - r)) * dz / r});
            }
            list.ux[s] = list.uy[s] = list.uz[s] = 0.0;
            list.begin_step[s] = -1;
          }
          continue;
        }
        const double r = std::sqrt(rsq);
        const double rinv = 1.0 / r;
        const double nx = dx * rinv, ny = dy * rinv, nz = dz * rinv;
        const double overlap = radsum - r;
        const bool touching = overlap > 0.0;
        const double zb = i_is_a ? g.z[j] : zi;
        const double contact_height = zb + (i_is_a ? rj : ri) * nz - 0.5 * overlap * nz;

        double f_coh = 0.0;
        if constexpr (Cohesion::enabled) {
          if (cohesion.in_range(overlap)) f_coh = cohesion.force(overlap);
          if (kMeasure && owner && cohesion.in_range(overlap)) t.energy_cohesion += cohesion.energy(overlap);
        }
        double fab[3] = {f_coh * nx, f_coh * ny, f_coh * nz};
        if constexpr (Cohesion::enabled) {
          cohesive[0] += sign * fab[0];
          cohesive[1] += sign * fab[1];
          cohesive[2] += sign * fab[2];
        }

        // In contact for the log: overlapping, or inside the well when the
        // scene counts cohesive contacts (u stays zero until they touch).
        bool engaged = touching;
        if constexpr (Cohesion::enabled) engaged = touching || (cohesive_contacts && cohesion.in_range(overlap));
        if (engaged && list.begin_step[s] < 0) {
          list.begin_step[s] = req.step;
          list.begin_height[s] = contact_height;
        }
        if (touching) {
          const double mj = g.mass[j];
          const double meff = g.frozen[j] ? mi : mi * mj / (mi + mj);
          const double vx = sign * (vxi - g.vx[j]);
          const double vy = sign * (vyi - g.vy[j]);
          const double vz = sign * (vzi - g.vz[j]);
          const double vn = vx * nx + vy * ny + vz * nz;
          const double f_spring = normal.spring(overlap);
          const double f_damp = normal.damping(meff, vn);
          // R_a w_a + R_b w_b summed in the a, b order on both sides.
          const double ra = i_is_a ? ri : rj, rb = i_is_a ? rj : ri;
          const double wax = i_is_a ? wxi : g.wx[j], way = i_is_a ? wyi : g.wy[j], waz = i_is_a ? wzi : g.wz[j];
          const double wbx = i_is_a ? g.wx[j] : wxi, wby = i_is_a ? g.wy[j] : wyi, wbz = i_is_a ? g.wz[j] : wzi;
          const double sx = ra * wax + rb * wbx, sy = ra * way + rb * wby, sz = ra * waz + rb * wbz;
          const double vtr[3] = {vx - vn * nx - (sy * nz - sz * ny), vy - vn * ny - (sz * nx - sx * nz),
                                 vz - vn * nz - (sx * ny - sy * nx)};
          const double normal_dir[3] = {nx, ny, nz};
          double u[3] = {list.ux[s], list.uy[s], list.uz[s]};
          double ft[3];
          tangential.apply(normal_dir, vtr, meff, f_spring + f_damp + f_coh, dt, req.advance_history, u, ft);
          list.ux[s] = u[0];
          list.uy[s] = u[1];
          list.uz[s] = u[2];

          spring[0] += sign * f_spring * nx;
          spring[1] += sign * f_spring * ny;
          spring[2] += sign * f_spring * nz;
          damping[0] += sign * f_damp * nx;
          damping[1] += sign * f_damp * ny;
          damping[2] += sign * f_damp * nz;
          friction[0] += sign * ft[0];
          friction[1] += sign * ft[1];
          friction[2] += sign * ft[2];
          torque[0] -= ri * (ny * ft[2] - nz * ft[1]);
          torque[1] -= ri * (nz * ft[0] - nx * ft[2]);
          torque[2] -= ri * (nx * ft[1] - ny * ft[0]);
          const double fn = f_spring + f_damp;
          fab[0] += fn * nx + ft[0];
          fab[1] += fn * ny + ft[1];
          fab[2] += fn * nz + ft[2];
          if (overlap > t.max_overlap) t.max_overlap = overlap;
          if constexpr (kMeasure) {
            if (owner) {
              ++t.contacts;
              t.energy_normal_spring += normal.energy(overlap);
              t.energy_tangential_spring += tangential.energy(u);
            }
          }
        } else if (list.begin_step[s] >= 0) {
          list.ux[s] = list.uy[s] = list.uz[s] = 0.0;  // the tangential spring lives while they touch
          if (!engaged) {
            if (owner && req.ended)
              ended[b].push_back({std::min(idi, g.id[j]), std::max(idi, g.id[j]), list.begin_step[s], req.step,
                                  list.begin_height[s], contact_height});
            list.begin_step[s] = -1;
          }
        }
        if constexpr (kVirial) {
          // r_ij (x) F_ij = r_ab (x) F_ab: each grain holds half of each pair.
          const double d[3] = {dx, dy, dz};
          for (int a = 0; a < 3; ++a)
            for (int c = 0; c < 3; ++c) virial[9 * i + 3 * a + c] += 0.5 * d[a] * fab[c];
        }
      }

      const double gx = mi * req.gravity[0], gy = mi * req.gravity[1], gz = mi * req.gravity[2];
      const double fx = spring[0] + damping[0] + cohesive[0] + friction[0] + gx;
      const double fy = spring[1] + damping[1] + cohesive[1] + friction[1] + gy;
      const double fz = spring[2] + damping[2] + cohesive[2] + friction[2] + gz;
      g.fx[i] = fx;
      g.fy[i] = fy;
      g.fz[i] = fz;
      g.tx[i] = torque[0];
      g.ty[i] = torque[1];
      g.tz[i] = torque[2];

      // Energy budget: work of each part over the trapezoid halves that meet at
      // this evaluation, 1/2 F_k . (dx_{k-1} + dx_k) with dx_k = dt v_{k+1/2}.
      // Before the first step only the half ahead counts, and v is v_0.
      const double inertia = 0.4 * mi * ri * ri;
      const double half = setup ? 0.5 : 1.0;
      const double dxw = half * (dt * vxi + dt * dt / (2 * mi) * fx);
      const double dyw = half * (dt * vyi + dt * dt / (2 * mi) * fy);
      const double dzw = half * (dt * vzi + dt * dt / (2 * mi) * fz);
      const double dax = half * (dt * wxi + dt * dt / (2 * inertia) * torque[0]);
      const double day = half * (dt * wyi + dt * dt / (2 * inertia) * torque[1]);
      const double daz = half * (dt * wzi + dt * dt / (2 * inertia) * torque[2]);
      t.work_gravity += gx * dxw + gy * dyw + gz * dzw;
      t.work_normal_spring += spring[0] * dxw + spring[1] * dyw + spring[2] * dzw;
      t.work_normal_damping += damping[0] * dxw + damping[1] * dyw + damping[2] * dzw;
      t.work_tangential += friction[0] * dxw + friction[1] * dyw + friction[2] * dzw + torque[0] * dax +
                           torque[1] * day + torque[2] * daz;
      if constexpr (Cohesion::enabled)
        t.work_cohesion += cohesive[0] * dxw + cohesive[1] * dyw + cohesive[2] * dzw;
      const double next = setup ? 0.5 : 1.0;  // pending half: 1/2 F . dt (v + c dt F / m)
      t.pending += 0.5 * (fx * (dt * vxi + next * dt * dt / mi * fx) + fy * (dt * vyi + next * dt * dt / mi * fy) +
                          fz * (dt * vzi + next * dt * dt / mi * fz)) +
                   0.5 * (torque[0] * (dt * wxi + next * dt * dt / inertia * torque[0]) +
                          torque[1] * (dt * wyi + next * dt * dt / inertia * torque[1]) +
                          torque[2] * (dt * wzi + next * dt * dt / inertia * torque[2]));
      t.telescoping += dt * dt / (8 * mi) * (fx * fx + fy * fy + fz * fz) +
                       dt * dt / (8 * inertia) * (torque[0] * torque[0] + torque[1] * torque[1] + torque[2] * torque[2]);
    }
    partial[b] = t;
  }

  EnergyTally total;
  for (const EnergyTally& p : partial) total.add(p);
  if (req.ended)
    for (auto& e : ended) req.ended->insert(req.ended->end(), e.begin(), e.end());
  return total;
}

template <class Cohesion, bool kDamped>
EnergyTally dispatch_measure(GrainStore& g, NeighbourList& l, const Box& b, const Laws& laws_in,
                             const ForceRequest& r) {
  const bool virial = r.virial != nullptr;
  if (r.measure && virial) return force_kernel<Cohesion, kDamped, true, true>(g, l, b, laws_in, r);
  if (r.measure) return force_kernel<Cohesion, kDamped, true, false>(g, l, b, laws_in, r);
  if (virial) return force_kernel<Cohesion, kDamped, false, true>(g, l, b, laws_in, r);
  return force_kernel<Cohesion, kDamped, false, false>(g, l, b, laws_in, r);
}

}  // namespace

EnergyTally compute_forces(GrainStore& grains, NeighbourList& list, const Box& box, const ContactParams& p,
                           const ForceRequest& request) {
  if (request.virial) request.virial->assign(9 * grains.size(), 0.0);
  const Laws laws_in{{p.kn, p.gamma_n},
                     {p.cohesion_A, 1.0 / (p.cohesion_ell * p.cohesion_ell), -p.cohesion_ell * p.cohesion_cutoff},
                     p.kt,
                     p.gamma_t,
                     p.mu,
                     p.cohesion_reach()};
  // Kernels are specialised so that a scene without cohesion or tangential
  // damping runs code that does not evaluate them at all.
  if (p.has_cohesion()) {
    if (p.has_tangential_damping())
      return dispatch_measure<laws::GaussianCohesion, true>(grains, list, box, laws_in, request);
    return dispatch_measure<laws::GaussianCohesion, false>(grains, list, box, laws_in, request);
  }
  if (p.has_tangential_damping())
    return dispatch_measure<laws::NoCohesion, true>(grains, list, box, laws_in, request);
  return dispatch_measure<laws::NoCohesion, false>(grains, list, box, laws_in, request);
}

}  // namespace plugflow

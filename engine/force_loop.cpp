#include "engine/force_loop.hpp"
#include "engine/parallel.hpp"

#include <cmath>
#include <type_traits>

#include "engine/laws/gaussian_cohesion.hpp"
#include "engine/laws/normal_hooke.hpp"
#include "engine/laws/tangential_history.hpp"

namespace plugflow {

namespace {

constexpr std::size_t kBlock = 512;  // grains per reduction block

// Per-call buffers kept between calls, so that a step allocates nothing.
struct ForceScratch {
  std::vector<EnergyTally> partial;               // per block
  std::vector<std::vector<ContactEnd>> ended;     // per block
};

struct Laws {
  laws::NormalHooke normal;
  laws::GaussianCohesion cohesion;
  double kt, gamma_t, mu, reach;
};

// Two passes over fixed blocks of kBlock grains (so that sums never depend
// on the thread count):
//  1. pairs: each pair once, by its owner, in the a -> b orientation
//     (a = smaller id); it advances the history, logs contact ends and
//     measures energies, and leaves the force parts in list.forces.
//  2. gather: each mobile grain sums the parts of its pairs in neighbour-id
//     order (sign +1 where it is a), writes its own force and torque, and
//     books the work of each part for the energy budget.
template <class Cohesion, bool kDamped, bool kMeasure, bool kVirial>
EnergyTally force_kernel(GrainStore& g, NeighbourList& list, const Box& box, const Laws& laws_in,
                         const ForceRequest& req, ForceScratch& scratch) {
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
  const bool advance = req.advance_history;
  const std::size_t n = g.size();
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  scratch.partial.assign(blocks, EnergyTally{});
  if (req.ended) {
    if (scratch.ended.size() < blocks) scratch.ended.resize(blocks);
    for (std::size_t b = 0; b < blocks; ++b) scratch.ended[b].clear();
  }
  PairForces& pf = list.forces;
  if constexpr (kVirial) {
    pf.dx.resize(list.pair_count());
    pf.dy.resize(list.pair_count());
    pf.dz.resize(list.pair_count());
  }
  double* __restrict virial = kVirial ? req.virial->data() : nullptr;
  // Raw views: restrict tells the compiler that no store aliases another
  // array (the uint8_t state would otherwise alias everything).
  const double* __restrict px = g.x.data();
  const double* __restrict py = g.y.data();
  const double* __restrict pz = g.z.data();
  const double* __restrict pvx = g.vx.data();
  const double* __restrict pvy = g.vy.data();
  const double* __restrict pvz = g.vz.data();
  const double* __restrict pwx = g.wx.data();
  const double* __restrict pwy = g.wy.data();
  const double* __restrict pwz = g.wz.data();
  const double* __restrict prad = g.radius.data();
  const double* __restrict pmass = g.mass.data();
  const std::int64_t* __restrict pid = g.id.data();
  const auto* __restrict pfrozen = g.frozen.data();
  double* __restrict pfx = g.fx.data();
  double* __restrict pfy = g.fy.data();
  double* __restrict pfz = g.fz.data();
  double* __restrict ptx_ = g.tx.data();
  double* __restrict pty_ = g.ty.data();
  double* __restrict ptz_ = g.tz.data();
  const std::size_t* __restrict poff = list.pair_offset.data();
  const std::uint32_t* __restrict pa = list.pair_a.data();
  const std::uint32_t* __restrict pb = list.pair_b.data();
  const double* __restrict pmeff = list.pair_meff.data();
  double* __restrict hux = list.ux.data();
  double* __restrict huy = list.uy.data();
  double* __restrict huz = list.uz.data();
  std::int64_t* __restrict hbegin = list.begin_step.data();
  double* __restrict hheight = list.begin_height.data();
  const std::size_t* __restrict soff = list.offset.data();
  const std::uint32_t* __restrict spair = list.slot_pair.data();
  std::uint8_t* __restrict st = pf.state.data();
  double* __restrict fsp = pf.f_spring.data();
  double* __restrict fdp = pf.f_damp.data();
  double* __restrict fcp = pf.f_cohesion.data();
  double* __restrict pnx = pf.nx.data();
  double* __restrict pny = pf.ny.data();
  double* __restrict pnz = pf.nz.data();
  double* __restrict povl = pf.overlap.data();
  double* __restrict pftx = pf.ftx.data();
  double* __restrict pfty = pf.fty.data();
  double* __restrict pftz = pf.ftz.data();
  double* __restrict pdx = kVirial ? pf.dx.data() : nullptr;
  double* __restrict pdy = kVirial ? pf.dy.data() : nullptr;
  double* __restrict pdz = kVirial ? pf.dz.data() : nullptr;

#pragma omp parallel if (n > parallel_threshold())
  {
#pragma omp for schedule(dynamic, 1)
    for (std::size_t b = 0; b < blocks; ++b) {
      const std::size_t p0 = poff[b * kBlock], p1 = poff[std::min(n, (b + 1) * kBlock)];
      // 1a. Geometry of every pair of the block, branch-free (vectorised).
#pragma omp simd
      for (std::size_t p = p0; p < p1; ++p) {
        const std::uint32_t a = pa[p], bb = pb[p];
        const double dx = box.image_near_x(px[a] - px[bb]);
        const double dy = box.image_near_y(py[a] - py[bb]);
        const double dz = pz[a] - pz[bb];
        const double rsq = dx * dx + dy * dy + dz * dz;
        const double radsum = prad[a] + prad[bb];
        const double interact = radsum + reach;
        const double r = std::sqrt(rsq);
        const double rinv = 1.0 / r;
        pnx[p] = dx * rinv;
        pny[p] = dy * rinv;
        pnz[p] = dz * rinv;
        const double overlap = radsum - r;
        povl[p] = overlap;
        st[p] = rsq >= interact * interact ? 0 : (overlap > 0.0 ? 2 : 1);
        if constexpr (kVirial) {
          pdx[p] = dx;
          pdy[p] = dy;
          pdz[p] = dz;
        }
      }
      // 1b. Cohesion (scalar: exp does not vectorise bit for bit).
      if constexpr (Cohesion::enabled) {
        for (std::size_t p = p0; p < p1; ++p)
          fcp[p] = st[p] != 0 && cohesion.in_range(povl[p]) ? cohesion.force(povl[p]) : 0.0;
      }
      // 1c. Normal and tangential forces and the history of every pair,
      //     branch-free (vectorised); pairs that do not touch get u = 0.
      auto forces_and_history = [&](auto kAdvance) {
  #pragma omp simd
        for (std::size_t p = p0; p < p1; ++p) {
          const std::uint32_t a = pa[p], bb = pb[p];
          const double nx = pnx[p], ny = pny[p], nz = pnz[p];
          const double overlap = povl[p];
          const double meff = pmeff[p];
          const double vx = pvx[a] - pvx[bb];
          const double vy = pvy[a] - pvy[bb];
          const double vz = pvz[a] - pvz[bb];
          const double vn = vx * nx + vy * ny + vz * nz;
          const double f_spring = normal.spring(overlap);
          const double f_damp = normal.damping(meff, vn);
          const double f_coh = Cohesion::enabled ? fcp[p] : 0.0;
          // R_a w_a + R_b w_b in the a, b order.
          const double ra = prad[a], rb = prad[bb];
          const double sx = ra * pwx[a] + rb * pwx[bb], sy = ra * pwy[a] + rb * pwy[bb],
                       sz = ra * pwz[a] + rb * pwz[bb];
          const double vt0 = vx - vn * nx - (sy * nz - sz * ny), vt1 = vy - vn * ny - (sz * nx - sx * nz),
                       vt2 = vz - vn * nz - (sx * ny - sy * nx);
          double u0 = hux[p], u1 = huy[p], u2 = huz[p];
          double ft0, ft1, ft2;
          tangential.template apply_branch_free<decltype(kAdvance)::value>(nx, ny, nz, vt0, vt1, vt2, meff,
                                                                          f_spring + f_damp + f_coh, dt, u0, u1, u2,
                                                                          ft0, ft1, ft2);
          const bool touching = overlap > 0.0;  // = (state == 2): out of reach means overlap <= -reach
          hux[p] = touching ? u0 : 0.0;
          huy[p] = touching ? u1 : 0.0;
          huz[p] = touching ? u2 : 0.0;
          fsp[p] = f_spring;
          fdp[p] = f_damp;
          pftx[p] = ft0;
          pfty[p] = ft1;
          pftz[p] = ft2;
        }
      };
      if (advance) forces_and_history(std::true_type{});
      else forces_and_history(std::false_type{});
      // 1d. Contact begin and end (rare), measurements, in pair order.
      EnergyTally t;
      std::vector<ContactEnd>* ended = req.ended ? &scratch.ended[b] : nullptr;
      for (std::size_t p = p0; p < p1; ++p) {
        const std::uint8_t state = st[p];
        const double overlap = povl[p];
        bool engaged = state == 2;
        if constexpr (Cohesion::enabled)
          engaged = engaged || (cohesive_contacts && state == 1 && cohesion.in_range(overlap));
        if (engaged != (hbegin[p] >= 0)) {
          const std::uint32_t a = pa[p], bb = pb[p];
          double height;
          if (state == 0) {
            const double dx = box.image_near_x(px[a] - px[bb]);
            const double dy = box.image_near_y(py[a] - py[bb]);
            const double dz = pz[a] - pz[bb];
            const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
            const double radsum = prad[a] + prad[bb];
            height = pz[bb] + (prad[bb] - 0.5 * (radsum - r)) * dz / r;
          } else {
            height = pz[bb] + prad[bb] * pnz[p] - 0.5 * overlap * pnz[p];
          }
          if (engaged) {
            hbegin[p] = req.step;
            hheight[p] = height;
          } else {
            if (ended) ended->push_back({pid[a], pid[bb], hbegin[p], req.step, hheight[p], height});
            hbegin[p] = -1;
          }
        }
        if constexpr (Cohesion::enabled)
          if (kMeasure && state != 0 && cohesion.in_range(overlap)) t.energy_cohesion += cohesion.energy(overlap);
        if (state == 2) {
          if (overlap > t.max_overlap) t.max_overlap = overlap;
          if constexpr (kMeasure) {
            ++t.contacts;
            t.energy_normal_spring += normal.energy(overlap);
            const double u[3] = {hux[p], huy[p], huz[p]};
            t.energy_tangential_spring += tangential.energy(u);
          }
        }
      }
      scratch.partial[b] = t;
    }

#pragma omp for schedule(dynamic, 1)
    for (std::size_t b = 0; b < blocks; ++b) {
      EnergyTally t;
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t i = b * kBlock; i < end; ++i) {
        if constexpr (kVirial) for (int k = 0; k < 9; ++k) virial[9 * i + k] = 0.0;
        if (pfrozen[i]) {
          pfx[i] = pfy[i] = pfz[i] = 0.0;
          ptx_[i] = pty_[i] = ptz_[i] = 0.0;
          continue;
        }
        const double vxi = pvx[i], vyi = pvy[i], vzi = pvz[i];
        const double wxi = pwx[i], wyi = pwy[i], wzi = pwz[i];
        const double ri = prad[i], mi = pmass[i];
        double spring[3] = {0, 0, 0}, damping[3] = {0, 0, 0}, cohesive[3] = {0, 0, 0};
        double friction[3] = {0, 0, 0}, torque[3] = {0, 0, 0};
        for (std::size_t s = soff[i]; s < soff[i + 1]; ++s) {
          const std::uint32_t slot = spair[s];
          const std::uint32_t p = slot & ~NeighbourList::kSlotIsB;
          const std::uint8_t state = st[p];
          if (state == 0) continue;
          const double sign = (slot & NeighbourList::kSlotIsB) ? -1.0 : 1.0;
          const double nx = pnx[p], ny = pny[p], nz = pnz[p];
          const double f_coh = fcp[p];
          if constexpr (Cohesion::enabled) {
            cohesive[0] += sign * (f_coh * nx);
            cohesive[1] += sign * (f_coh * ny);
            cohesive[2] += sign * (f_coh * nz);
          }
          double fab[3] = {f_coh * nx, f_coh * ny, f_coh * nz};
          if (state == 2) {
            const double f_spring = fsp[p], f_damp = fdp[p];
            const double ft[3] = {pftx[p], pfty[p], pftz[p]};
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
          }
          if constexpr (kVirial) {
            // r_ij (x) F_ij = r_ab (x) F_ab: each grain holds half of each pair.
            const double d[3] = {pdx[p], pdy[p], pdz[p]};
            for (int a = 0; a < 3; ++a)
              for (int c = 0; c < 3; ++c) virial[9 * i + 3 * a + c] += 0.5 * d[a] * fab[c];
          }
        }

        const double gx = mi * req.gravity[0], gy = mi * req.gravity[1], gz = mi * req.gravity[2];
        const double fx = spring[0] + damping[0] + cohesive[0] + friction[0] + gx;
        const double fy = spring[1] + damping[1] + cohesive[1] + friction[1] + gy;
        const double fz = spring[2] + damping[2] + cohesive[2] + friction[2] + gz;
        pfx[i] = fx;
        pfy[i] = fy;
        pfz[i] = fz;
        ptx_[i] = torque[0];
        pty_[i] = torque[1];
        ptz_[i] = torque[2];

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
      scratch.partial[b].add(t);  // the work fields; pass 1 filled the others
    }
  }

  EnergyTally total;
  for (const EnergyTally& p : scratch.partial) total.add(p);
  if (req.ended)
    for (std::size_t b = 0; b < blocks; ++b)
      req.ended->insert(req.ended->end(), scratch.ended[b].begin(), scratch.ended[b].end());
  return total;
}

template <class Cohesion, bool kDamped>
EnergyTally dispatch_measure(GrainStore& g, NeighbourList& l, const Box& b, const Laws& laws_in,
                             const ForceRequest& r) {
  static thread_local ForceScratch scratch;
  const bool virial = r.virial != nullptr;
  if (r.measure && virial) return force_kernel<Cohesion, kDamped, true, true>(g, l, b, laws_in, r, scratch);
  if (r.measure) return force_kernel<Cohesion, kDamped, true, false>(g, l, b, laws_in, r, scratch);
  if (virial) return force_kernel<Cohesion, kDamped, false, true>(g, l, b, laws_in, r, scratch);
  return force_kernel<Cohesion, kDamped, false, false>(g, l, b, laws_in, r, scratch);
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

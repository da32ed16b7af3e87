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
  std::vector<EnergyTally> partial;            // per block
  std::vector<std::vector<ContactEnd>> ended;  // per block
  std::vector<double> dx, dy, dz, dax, day, daz;  // per grain: trapezoid displacements (pass 2 -> 3)
};

struct Laws {
  laws::NormalHooke normal;
  laws::GaussianCohesion cohesion;
  double kt, gamma_t, mu, reach;
};

// Three passes over fixed blocks of kBlock grains (so that no sum depends
// on the thread count):
//  1. pairs: each pair once, in the a -> b orientation (a = smaller id), in
//     branch-free loops that vectorise: geometry, cohesion, normal and
//     tangential forces, the history, the pair force F_ab on a and the
//     torque direction n x ft; then a scalar pass logs contact begins and
//     ends and measures energies.
//  2. grains: each mobile grain sums F_ab (sign +1 where it is a) and
//     -R n x ft over its pairs in neighbour-id order, writes its own force
//     and torque, and its trapezoid displacements dx, dtheta for pass 3.
//  3. pairs again: the work of each force part for the energy budget,
//     F_part . (dx_a - dx_b) (the sum over grains of F_i . dx_i, pair by pair).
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
  const double gravity[3] = {req.gravity[0], req.gravity[1], req.gravity[2]};
  const std::size_t n = g.size();
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  scratch.partial.assign(blocks, EnergyTally{});
  if (req.ended) {
    if (scratch.ended.size() < blocks) scratch.ended.resize(blocks);
    for (std::size_t b = 0; b < blocks; ++b) scratch.ended[b].clear();
  }
  scratch.dx.resize(n);
  scratch.dy.resize(n);
  scratch.dz.resize(n);
  scratch.dax.resize(n);
  scratch.day.resize(n);
  scratch.daz.resize(n);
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
  double* __restrict pFx = pf.fx.data();
  double* __restrict pFy = pf.fy.data();
  double* __restrict pFz = pf.fz.data();
  double* __restrict pTx = pf.tx.data();
  double* __restrict pTy = pf.ty.data();
  double* __restrict pTz = pf.tz.data();
  double* __restrict pdx = kVirial ? pf.dx.data() : nullptr;
  double* __restrict pdy = kVirial ? pf.dy.data() : nullptr;
  double* __restrict pdz = kVirial ? pf.dz.data() : nullptr;
  double* __restrict sdx = scratch.dx.data();
  double* __restrict sdy = scratch.dy.data();
  double* __restrict sdz = scratch.dz.data();
  double* __restrict sax = scratch.dax.data();
  double* __restrict say = scratch.day.data();
  double* __restrict saz = scratch.daz.data();

#pragma omp parallel if (n > parallel_threshold())
  {
#pragma omp for schedule(dynamic, 1)
    for (std::size_t b = 0; b < blocks; ++b) {
      const std::size_t p0 = poff[b * kBlock], p1 = poff[std::min(n, (b + 1) * kBlock)];
      // 1a. Geometry of every pair of the block.
      double max_overlap = 0.0;
#pragma omp simd reduction(max : max_overlap)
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
        max_overlap = overlap > max_overlap ? overlap : max_overlap;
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
      // 1c. Normal and tangential forces, the history, F_ab and n x ft of
      //     every pair; pairs that do not touch get u = 0 and only cohesion.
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
          const double fs = touching ? f_spring : 0.0, fd = touching ? f_damp : 0.0;
          ft0 = touching ? ft0 : 0.0;
          ft1 = touching ? ft1 : 0.0;
          ft2 = touching ? ft2 : 0.0;
          fsp[p] = fs;
          fdp[p] = fd;
          pftx[p] = ft0;
          pfty[p] = ft1;
          pftz[p] = ft2;
          const double fn = fs + fd + f_coh;  // f_coh is 0 out of reach
          pFx[p] = fn * nx + ft0;
          pFy[p] = fn * ny + ft1;
          pFz[p] = fn * nz + ft2;
          pTx[p] = ny * ft2 - nz * ft1;
          pTy[p] = nz * ft0 - nx * ft2;
          pTz[p] = nx * ft1 - ny * ft0;
        }
      };
      if (advance) forces_and_history(std::true_type{});
      else forces_and_history(std::false_type{});
      // 1d. Contact begin and end (rare) and measurements, in pair order.
      EnergyTally t;
      t.max_overlap = max_overlap;
      std::vector<ContactEnd>* ended = req.ended ? &scratch.ended[b] : nullptr;
      for (std::size_t p = p0; p < p1; ++p) {
        const std::uint8_t state = st[p];
        bool engaged = state == 2;
        if constexpr (Cohesion::enabled)
          engaged = engaged || (cohesive_contacts && state == 1 && cohesion.in_range(povl[p]));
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
            height = pz[bb] + prad[bb] * pnz[p] - 0.5 * povl[p] * pnz[p];
          }
          if (engaged) {
            hbegin[p] = req.step;
            hheight[p] = height;
          } else {
            if (ended) ended->push_back({pid[a], pid[bb], hbegin[p], req.step, hheight[p], height});
            hbegin[p] = -1;
          }
        }
        if constexpr (kMeasure) {
          const double overlap = povl[p];
          if constexpr (Cohesion::enabled)
            if (state != 0 && cohesion.in_range(overlap)) t.energy_cohesion += cohesion.energy(overlap);
          if (state == 2) {
            ++t.contacts;
            t.energy_normal_spring += normal.energy(overlap);
            const double u[3] = {hux[p], huy[p], huz[p]};
            t.energy_tangential_spring += tangential.energy(u);
          }
        }
      }
      scratch.partial[b] = t;
    }

    // 2. Each grain's force and torque, and its trapezoid displacements.
#pragma omp for schedule(dynamic, 1)
    for (std::size_t b = 0; b < blocks; ++b) {
      double work_gravity = 0.0, pending = 0.0, telescoping = 0.0;
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t i = b * kBlock; i < end; ++i) {
        if constexpr (kVirial) for (int k = 0; k < 9; ++k) virial[9 * i + k] = 0.0;
        if (pfrozen[i]) {
          pfx[i] = pfy[i] = pfz[i] = 0.0;
          ptx_[i] = pty_[i] = ptz_[i] = 0.0;
          sdx[i] = sdy[i] = sdz[i] = sax[i] = say[i] = saz[i] = 0.0;
          continue;
        }
        double fx = 0, fy = 0, fz = 0, tx = 0, ty = 0, tz = 0;
        for (std::size_t s = soff[i]; s < soff[i + 1]; ++s) {
          const std::uint32_t slot = spair[s];
          const std::uint32_t p = slot & ~NeighbourList::kSlotIsB;
          const double sign = (slot & NeighbourList::kSlotIsB) ? -1.0 : 1.0;
          fx += sign * pFx[p];
          fy += sign * pFy[p];
          fz += sign * pFz[p];
          tx += pTx[p];
          ty += pTy[p];
          tz += pTz[p];
          if constexpr (kVirial) {
            // r_ij (x) F_ij = r_ab (x) F_ab: each grain holds half of each pair.
            const double d[3] = {pdx[p], pdy[p], pdz[p]};
            const double f[3] = {pFx[p], pFy[p], pFz[p]};
            for (int a = 0; a < 3; ++a)
              for (int c = 0; c < 3; ++c) virial[9 * i + 3 * a + c] += 0.5 * d[a] * f[c];
          }
        }
        const double mi = pmass[i], ri = prad[i];
        const double gx = mi * gravity[0], gy = mi * gravity[1], gz = mi * gravity[2];
        fx += gx;
        fy += gy;
        fz += gz;
        tx *= -ri;  // torque -R_i n x ft on both grains of a pair
        ty *= -ri;
        tz *= -ri;
        pfx[i] = fx;
        pfy[i] = fy;
        pfz[i] = fz;
        ptx_[i] = tx;
        pty_[i] = ty;
        ptz_[i] = tz;

        // Energy budget: work over the trapezoid halves that meet at this
        // evaluation, 1/2 F_k . (dx_{k-1} + dx_k) with dx_k = dt v_{k+1/2};
        // before the first step only the half ahead counts, and v is v_0.
        const double vxi = pvx[i], vyi = pvy[i], vzi = pvz[i];
        const double wxi = pwx[i], wyi = pwy[i], wzi = pwz[i];
        const double inv_m = 1.0 / mi, inv_i = 1.0 / (0.4 * mi * ri * ri);
        const double half = setup ? 0.5 : 1.0;
        const double cm = 0.5 * dt * dt * inv_m, ci = 0.5 * dt * dt * inv_i;
        const double dxw = half * (dt * vxi + cm * fx), dyw = half * (dt * vyi + cm * fy),
                     dzw = half * (dt * vzi + cm * fz);
        sdx[i] = dxw;
        sdy[i] = dyw;
        sdz[i] = dzw;
        sax[i] = half * (dt * wxi + ci * tx);
        say[i] = half * (dt * wyi + ci * ty);
        saz[i] = half * (dt * wzi + ci * tz);
        work_gravity += gx * dxw + gy * dyw + gz * dzw;
        const double next = setup ? 0.5 : 1.0;  // pending half: 1/2 F . dt (v + c dt F / m)
        const double nm = next * dt * dt * inv_m, ni = next * dt * dt * inv_i;
        pending += 0.5 * (fx * (dt * vxi + nm * fx) + fy * (dt * vyi + nm * fy) + fz * (dt * vzi + nm * fz)) +
                   0.5 * (tx * (dt * wxi + ni * tx) + ty * (dt * wyi + ni * ty) + tz * (dt * wzi + ni * tz));
        telescoping += 0.125 * dt * dt * (inv_m * (fx * fx + fy * fy + fz * fz) + inv_i * (tx * tx + ty * ty + tz * tz));
      }
      scratch.partial[b].work_gravity = work_gravity;
      scratch.partial[b].pending = pending;
      scratch.partial[b].telescoping = telescoping;
    }

    // 3. The work of each contact force part, pair by pair.
#pragma omp for schedule(dynamic, 1)
    for (std::size_t b = 0; b < blocks; ++b) {
      const std::size_t p0 = poff[b * kBlock], p1 = poff[std::min(n, (b + 1) * kBlock)];
      double w_spring = 0.0, w_damp = 0.0, w_coh = 0.0, w_tan = 0.0;
#pragma omp simd reduction(+ : w_spring, w_damp, w_coh, w_tan)
      for (std::size_t p = p0; p < p1; ++p) {
        const std::uint32_t a = pa[p], bb = pb[p];
        const double ddx = sdx[a] - sdx[bb], ddy = sdy[a] - sdy[bb], ddz = sdz[a] - sdz[bb];
        const double along = pnx[p] * ddx + pny[p] * ddy + pnz[p] * ddz;
        w_spring += fsp[p] * along;
        w_damp += fdp[p] * along;
        if constexpr (Cohesion::enabled) w_coh += fcp[p] * along;
        // Torque -R (n x ft) on each grain: its work -(n x ft) . (R_a dth_a + R_b dth_b).
        const double ra = prad[a], rb = prad[bb];
        const double rx = ra * sax[a] + rb * sax[bb], ry = ra * say[a] + rb * say[bb], rz = ra * saz[a] + rb * saz[bb];
        w_tan += pftx[p] * ddx + pfty[p] * ddy + pftz[p] * ddz - (pTx[p] * rx + pTy[p] * ry + pTz[p] * rz);
      }
      scratch.partial[b].work_normal_spring = w_spring;
      scratch.partial[b].work_normal_damping = w_damp;
      scratch.partial[b].work_cohesion = w_coh;
      scratch.partial[b].work_tangential = w_tan;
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

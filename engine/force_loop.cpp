#include "engine/force_loop.hpp"
#include "engine/integrator.hpp"
#include "engine/parallel.hpp"

#include <omp.h>

#include <cmath>
#include <type_traits>
#include <utility>

#include "engine/laws/gaussian_cohesion.hpp"
#include "engine/laws/normal_hooke.hpp"
#include "engine/laws/tangential_history.hpp"

namespace plugflow {

namespace {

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

// The sweep over blocks of kSweepBlock grains in store order, each block
// through three stages:
//  1. pairs: each pair it owns once, in the a -> b orientation (a = smaller
//     id), in branch-free loops that vectorise: geometry, cohesion, normal
//     and tangential forces, the history, the pair force F_ab on a and the
//     torque direction n x ft; then a scalar pass logs contact begins and
//     ends and measures energies.
//  2. gather: each mobile grain sums F_ab (sign +1 where it is a) and
//     -R n x ft over its pairs in neighbour-id order, writes its own force
//     and torque, its trapezoid displacements dx, dtheta for stage 3 and,
//     if asked, takes the closing half kick.
//  3. works: the work of each force part for the energy budget,
//     F_part . (dx_a - dx_b) over its pairs (the sum over grains of
//     F_i . dx_i, pair by pair).
// Pairs are owned by the smaller store index, so a grain's gather waits only
// for blocks up to its own (NeighbourList::sweep says which). The threads
// take contiguous ranges of blocks of about equal work and walk them in
// order, running 1 and 2 and every 3 whose partners are gathered while the
// data is still in cache; a block that waits on another thread's range runs
// after a barrier instead. Each block's arithmetic is the same whichever
// thread runs it and whenever, and sums are kept per block and added in
// block order: nothing depends on the thread count.
// kUniform: every grain has the radius list.uniform_radius() (the paper's
// monodisperse grains): a constant instead of a gather, the same arithmetic.
template <class Cohesion, bool kDamped, bool kMeasure, bool kVirial, bool kUniform>
class Sweep {
 public:
  Sweep(GrainStore& g, NeighbourList& list, const Box& box, const Laws& laws_in, const ForceRequest& req,
        ForceScratch& scratch)
      : g_(g), list_(list), box_(box), req_(req), scratch_(scratch),
        normal_(laws_in.normal),
        tangential_{laws_in.kt, laws_in.gamma_t, laws_in.mu},
        reach_(laws_in.reach),
        uniform_radius_(list.uniform_radius()) {
    if constexpr (Cohesion::enabled) cohesion_ = laws_in.cohesion;
  }

  EnergyTally run() {
    const std::size_t n = g_.size();
    const std::size_t blocks = list_.sweep.size();
    scratch_.partial.assign(blocks, EnergyTally{});
    if (req_.ended) {
      if (scratch_.ended.size() < blocks) scratch_.ended.resize(blocks);
      for (std::size_t b = 0; b < blocks; ++b) scratch_.ended[b].clear();
    }
    if constexpr (Cohesion::enabled) list_.forces.f_cohesion.resize(list_.pair_count());
    for (std::vector<double>* v : {&scratch_.dx, &scratch_.dy, &scratch_.dz, &scratch_.dax, &scratch_.day, &scratch_.daz})
      v->resize(n);
#pragma omp parallel if (n > parallel_threshold())
    {
      const auto [start, end] = range_of_thread(omp_get_thread_num(), omp_get_num_threads());
      const std::vector<SweepBlock>& sweep = list_.sweep;
      auto works_inline = [&](std::size_t b) {
        return sweep[b].partners_lo >= start && sweep[b].partners_hi < end && sweep[b].gather_lo >= start;
      };
      std::size_t next_works = start;
      for (std::size_t b = start; b < end; ++b) {
        pairs(b);
        if (sweep[b].first_owner < start) continue;  // gathered after the barrier
        gather(b);
        for (; next_works <= b; ++next_works) {
          if (!works_inline(next_works)) continue;
          if (sweep[next_works].partners_hi > b) break;
          works(next_works);
        }
      }
      for (; next_works < end; ++next_works)
        if (works_inline(next_works)) works(next_works);
#pragma omp barrier
      for (std::size_t b = start; b < end; ++b)
        if (sweep[b].first_owner < start) gather(b);
#pragma omp barrier
      for (std::size_t b = start; b < end; ++b)
        if (!works_inline(b)) works(b);
    }
    EnergyTally total;
    for (const EnergyTally& p : scratch_.partial) total.add(p);
    if (req_.ended)
      for (std::size_t b = 0; b < blocks; ++b)
        req_.ended->insert(req_.ended->end(), scratch_.ended[b].begin(), scratch_.ended[b].end());
    return total;
  }

 private:
  // Blocks [start, end) of thread t of `threads`: contiguous, about equal work.
  std::pair<std::size_t, std::size_t> range_of_thread(int t, int threads) const {
    const std::vector<SweepBlock>& sweep = list_.sweep;
    double total = 0.0;
    for (const SweepBlock& b : sweep) total += b.work;
    auto boundary = [&](int k) {
      if (k <= 0) return std::size_t{0};
      if (k >= threads) return sweep.size();
      const double target = total * k / threads;
      double acc = 0.0;
      for (std::size_t b = 0; b < sweep.size(); ++b) {
        if (acc >= target) return b;
        acc += sweep[b].work;
      }
      return sweep.size();
    };
    return {boundary(t), boundary(t + 1)};
  }

  // r_ab = x_a - x_b at the nearest periodic image (grains move less than
  // the skin between list builds): the pair pass, the contact events and
  // the virial all use this one.
  void separation(const double* px, const double* py, const double* pz, std::uint32_t a, std::uint32_t b,
                  double& dx, double& dy, double& dz) const {
    dx = box_.image_near_x(px[a] - px[b]);
    dy = box_.image_near_y(py[a] - py[b]);
    dz = pz[a] - pz[b];
  }

  std::size_t pair_begin(std::size_t b) const { return list_.pair_offset[b * kSweepBlock]; }
  std::size_t pair_end(std::size_t b) const { return list_.pair_offset[std::min(g_.size(), (b + 1) * kSweepBlock)]; }

  // Stage 1 for the pairs block b owns.
  __attribute__((noinline)) void pairs(std::size_t b) {
    GrainStore& g = g_;
    NeighbourList& list = list_;
    PairForces& pf = list.forces;
    const auto normal = normal_;
    const auto tangential = tangential_;
    const auto cohesion = cohesion_;
    const double reach = reach_;
    const double dt = req_.dt;
    const bool cohesive_contacts = req_.cohesive_contacts;
    (void)cohesive_contacts;  // unused without cohesion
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
    const std::int64_t* __restrict pid = g.id.data();
    const std::uint32_t* __restrict pa = list.pair_a.data();
    const std::uint32_t* __restrict pb = list.pair_b.data();
    const double* __restrict pmeff = list.pair_meff.data();
    double* __restrict hux = list.ux.data();
    double* __restrict huy = list.uy.data();
    double* __restrict huz = list.uz.data();
    std::int64_t* __restrict hbegin = list.begin_step.data();
    double* __restrict hheight = list.begin_height.data();
    std::uint8_t* __restrict st = pf.state.data();
    double* __restrict fdp = pf.f_damp.data();
    double* __restrict fcp = pf.f_cohesion.data();
    double* __restrict pnx = pf.nx.data();
    double* __restrict pny = pf.ny.data();
    double* __restrict pnz = pf.nz.data();
    double* __restrict povl = pf.overlap.data();
    double* __restrict pFx = pf.fx.data();
    double* __restrict pFy = pf.fy.data();
    double* __restrict pFz = pf.fz.data();
    double* __restrict pTx = pf.tx.data();
    double* __restrict pTy = pf.ty.data();
    double* __restrict pTz = pf.tz.data();
    const double uniform_radius = uniform_radius_;
    auto radius = [&](std::uint32_t i) { return kUniform ? uniform_radius : prad[i]; };
    const std::size_t p0 = pair_begin(b), p1 = pair_end(b);
    double max_overlap = 0.0;
    // Geometry of pair p: the unit normal n (a from b), the overlap, the state.
    auto geometry = [&](std::size_t p, double& nx, double& ny, double& nz, double& overlap) {
      const std::uint32_t a = pa[p], bb = pb[p];
      double dx, dy, dz;
      separation(px, py, pz, a, bb, dx, dy, dz);
      const double rsq = dx * dx + dy * dy + dz * dz;
      const double radsum = radius(a) + radius(bb);
      const double interact = radsum + reach;
      const double r = std::sqrt(rsq);
      const double rinv = 1.0 / r;
      nx = dx * rinv;
      ny = dy * rinv;
      nz = dz * rinv;
      overlap = radsum - r;
      pnx[p] = nx;
      pny[p] = ny;
      pnz[p] = nz;
      povl[p] = overlap;
      st[p] = rsq >= interact * interact ? 0 : (overlap > 0.0 ? 2 : 1);
    };
    // Normal and tangential forces, the history, F_ab and n x ft of pair p;
    // pairs that do not touch get u = 0 and only cohesion.
    auto contact = [&](std::size_t p, double nx, double ny, double nz, double overlap, double f_coh,
                       auto kAdvance) {
      const std::uint32_t a = pa[p], bb = pb[p];
      const double meff = pmeff[p];
      const double vx = pvx[a] - pvx[bb];
      const double vy = pvy[a] - pvy[bb];
      const double vz = pvz[a] - pvz[bb];
      const double vn = vx * nx + vy * ny + vz * nz;
      const double f_spring = normal.spring(overlap);
      const double f_damp = normal.damping(meff, vn);
      // R_a w_a + R_b w_b in the a, b order.
      const double ra = radius(a), rb = radius(bb);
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
      fdp[p] = fd;
      const double fn = fs + fd + f_coh;  // f_coh is 0 out of reach
      pFx[p] = fn * nx + ft0;
      pFy[p] = fn * ny + ft1;
      pFz[p] = fn * nz + ft2;
      pTx[p] = ny * ft2 - nz * ft1;
      pTy[p] = nz * ft0 - nx * ft2;
      pTz[p] = nx * ft1 - ny * ft0;
    };
    // In chunks that stay in L1: 1a. geometry; 1b. cohesion (scalar: exp
    // does not vectorise bit for bit); 1c. the contact forces. (One loop
    // for all three spills registers: it is slower.)
    auto forces_and_history = [&](auto kAdvance) {
      constexpr std::size_t kChunk = 128;
      for (std::size_t c0 = p0; c0 < p1; c0 += kChunk) {
        const std::size_t c1 = std::min(p1, c0 + kChunk);
#pragma omp simd reduction(max : max_overlap)
        for (std::size_t p = c0; p < c1; ++p) {
          double nx, ny, nz, overlap;
          geometry(p, nx, ny, nz, overlap);
          max_overlap = overlap > max_overlap ? overlap : max_overlap;
        }
        if constexpr (Cohesion::enabled) {
          for (std::size_t p = c0; p < c1; ++p)
            fcp[p] = st[p] != 0 && cohesion.in_range(povl[p]) ? cohesion.force(povl[p]) : 0.0;
        }
#pragma omp simd
        for (std::size_t p = c0; p < c1; ++p)
          contact(p, pnx[p], pny[p], pnz[p], povl[p], Cohesion::enabled ? fcp[p] : 0.0, kAdvance);
      }
    };
    if (req_.advance_history) forces_and_history(std::true_type{});
    else forces_and_history(std::false_type{});
    // 1d. Contact begin and end (rare) and measurements, in pair order.
    EnergyTally t;
    t.max_overlap = max_overlap;
    std::vector<ContactEnd>* ended = req_.ended ? &scratch_.ended[b] : nullptr;
    for (std::size_t p = p0; p < p1; ++p) {
      const std::uint8_t state = st[p];
      bool engaged = state == 2;
      if constexpr (Cohesion::enabled)
        engaged = engaged || (cohesive_contacts && state == 1 && cohesion.in_range(povl[p]));
      if (engaged != (hbegin[p] >= 0)) {
        const std::uint32_t a = pa[p], bb = pb[p];
        double height;
        if (state == 0) {
          double dx, dy, dz;
          separation(px, py, pz, a, bb, dx, dy, dz);
          const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
          const double radsum = prad[a] + prad[bb];
          height = pz[bb] + (prad[bb] - 0.5 * (radsum - r)) * dz / r;
        } else {
          height = pz[bb] + prad[bb] * pnz[p] - 0.5 * povl[p] * pnz[p];
        }
        if (engaged) {
          hbegin[p] = req_.step;
          hheight[p] = height;
        } else {
          if (ended) ended->push_back({pid[a], pid[bb], hbegin[p], req_.step, hheight[p], height});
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
    scratch_.partial[b] = t;
  }

  // Stage 2 for the grains of block b.
  __attribute__((noinline)) void gather(std::size_t b) {
    GrainStore& g = g_;
    const NeighbourList& list = list_;
    const PairForces& pf = list.forces;
    const double dt = req_.dt;
    const bool setup = !req_.advance_history;
    const bool kick = req_.kick;
    const double gravity[3] = {req_.gravity[0], req_.gravity[1], req_.gravity[2]};
    double* __restrict virial = kVirial ? req_.virial->data() : nullptr;
    double* __restrict pvx = g.vx.data();
    double* __restrict pvy = g.vy.data();
    double* __restrict pvz = g.vz.data();
    double* __restrict pwx = g.wx.data();
    double* __restrict pwy = g.wy.data();
    double* __restrict pwz = g.wz.data();
    const double* __restrict prad = g.radius.data();
    const double* __restrict pmass = g.mass.data();
    const auto* __restrict pfrozen = g.frozen.data();
    double* __restrict pfx = g.fx.data();
    double* __restrict pfy = g.fy.data();
    double* __restrict pfz = g.fz.data();
    double* __restrict ptx_ = g.tx.data();
    double* __restrict pty_ = g.ty.data();
    double* __restrict ptz_ = g.tz.data();
    const std::size_t* __restrict soff = list.offset.data();
    const std::uint32_t* __restrict spair = list.slot_pair.data();
    const double* __restrict pFx = pf.fx.data();
    const double* __restrict pFy = pf.fy.data();
    const double* __restrict pFz = pf.fz.data();
    const double* __restrict pTx = pf.tx.data();
    const double* __restrict pTy = pf.ty.data();
    const double* __restrict pTz = pf.tz.data();
    const std::uint32_t* __restrict pa = list.pair_a.data();
    const std::uint32_t* __restrict pb = list.pair_b.data();
    const double* __restrict px = g.x.data();
    const double* __restrict py = g.y.data();
    const double* __restrict pz = g.z.data();
    double* __restrict sdx = scratch_.dx.data();
    double* __restrict sdy = scratch_.dy.data();
    double* __restrict sdz = scratch_.dz.data();
    double* __restrict sax = scratch_.dax.data();
    double* __restrict say = scratch_.day.data();
    double* __restrict saz = scratch_.daz.data();
    const std::size_t begin = b * kSweepBlock, end = std::min(g.size(), (b + 1) * kSweepBlock);
    // 2a. The sums over slots, in neighbour-id order.
    for (std::size_t i = begin; i < end; ++i) {
      if constexpr (kVirial) for (int k = 0; k < 9; ++k) virial[9 * i + k] = 0.0;
      double fx = 0, fy = 0, fz = 0, tx = 0, ty = 0, tz = 0;
      for (std::size_t s = soff[i]; s < soff[i + 1]; ++s) {  // frozen grains have no slots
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
          // r_ij (x) F_ij = r_ab (x) F_ab: each grain holds half of each
          // pair. r_ab as the pair pass computed it (positions have not moved).
          double d[3];
          separation(px, py, pz, pa[p], pb[p], d[0], d[1], d[2]);
          const double f[3] = {pFx[p], pFy[p], pFz[p]};
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) virial[9 * i + 3 * r + c] += 0.5 * d[r] * f[c];
        }
      }
      pfx[i] = fx;
      pfy[i] = fy;
      pfz[i] = fz;
      ptx_[i] = tx;
      pty_[i] = ty;
      ptz_[i] = tz;
    }
    // 2b. Gravity, the torque -R_i n x ft (the same on both grains of a
    //     pair), the energy terms and the kick, grain by grain in a vector
    //     loop; frozen grains get no force, torque or displacement.
    double work_gravity = 0.0, pending = 0.0, telescoping = 0.0;
#pragma omp simd reduction(+ : work_gravity, pending, telescoping)
    for (std::size_t i = begin; i < end; ++i) {
      const bool live = !pfrozen[i];
      const double mi = pmass[i], ri = prad[i];
      const double gx = live ? mi * gravity[0] : 0.0, gy = live ? mi * gravity[1] : 0.0,
                   gz = live ? mi * gravity[2] : 0.0;
      const double fx = pfx[i] + gx, fy = pfy[i] + gy, fz = pfz[i] + gz;
      const double tx = ptx_[i] * -ri, ty = pty_[i] * -ri, tz = ptz_[i] * -ri;
      pfx[i] = fx;
      pfy[i] = fy;
      pfz[i] = fz;
      ptx_[i] = tx;
      pty_[i] = ty;
      ptz_[i] = tz;
      // Energy budget: work over the trapezoid halves that meet at this
      // evaluation, 1/2 F_k . (dx_{k-1} + dx_k) with dx_k = dt v_{k+1/2};
      // before the first step only the half ahead counts, and v is v_0.
      const double vxi = live ? pvx[i] : 0.0, vyi = live ? pvy[i] : 0.0, vzi = live ? pvz[i] : 0.0;
      const double wxi = live ? pwx[i] : 0.0, wyi = live ? pwy[i] : 0.0, wzi = live ? pwz[i] : 0.0;
      const double inv_m = 1.0 / mi, inv_i = 1.0 / moment_of_inertia(mi, ri);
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
      if (kick && live) {  // the closing half kick of velocity Verlet
        const double kick_m = half_kick_per_force(dt, mi), kick_i = half_kick_per_torque(dt, mi, ri);
        pvx[i] = vxi + kick_m * fx;
        pvy[i] = vyi + kick_m * fy;
        pvz[i] = vzi + kick_m * fz;
        pwx[i] = wxi + kick_i * tx;
        pwy[i] = wyi + kick_i * ty;
        pwz[i] = wzi + kick_i * tz;
      }
    }
    scratch_.partial[b].work_gravity = work_gravity;
    scratch_.partial[b].pending = pending;
    scratch_.partial[b].telescoping = telescoping;
  }

  // Stage 3 for the pairs block b owns.
  __attribute__((noinline)) void works(std::size_t b) {
    const GrainStore& g = g_;
    const NeighbourList& list = list_;
    const PairForces& pf = list.forces;
    const double* __restrict prad = g.radius.data();
    const std::uint32_t* __restrict pa = list.pair_a.data();
    const std::uint32_t* __restrict pb = list.pair_b.data();
    const double* __restrict povl = pf.overlap.data();
    const auto normal = normal_;
    const double* __restrict fdp = pf.f_damp.data();
    const double* __restrict fcp = pf.f_cohesion.data();
    const double* __restrict pnx = pf.nx.data();
    const double* __restrict pny = pf.ny.data();
    const double* __restrict pnz = pf.nz.data();
    const double* __restrict pFx = pf.fx.data();
    const double* __restrict pFy = pf.fy.data();
    const double* __restrict pFz = pf.fz.data();
    const double* __restrict pTx = pf.tx.data();
    const double* __restrict pTy = pf.ty.data();
    const double* __restrict pTz = pf.tz.data();
    const double* __restrict sdx = scratch_.dx.data();
    const double* __restrict sdy = scratch_.dy.data();
    const double* __restrict sdz = scratch_.dz.data();
    const double* __restrict sax = scratch_.dax.data();
    const double* __restrict say = scratch_.day.data();
    const double* __restrict saz = scratch_.daz.data();
    const double uniform_radius = uniform_radius_;
    const std::size_t p0 = pair_begin(b), p1 = pair_end(b);
    double w_spring = 0.0, w_damp = 0.0, w_coh = 0.0, w_tan = 0.0;
#pragma omp simd reduction(+ : w_spring, w_damp, w_coh, w_tan)
    for (std::size_t p = p0; p < p1; ++p) {
      const std::uint32_t a = pa[p], bb = pb[p];
      const double ddx = sdx[a] - sdx[bb], ddy = sdy[a] - sdy[bb], ddz = sdz[a] - sdz[bb];
      const double nx = pnx[p], ny = pny[p], nz = pnz[p];
      const double along = nx * ddx + ny * ddy + nz * ddz;
      // The spring force as the pair pass had it (kn overlap where touching).
      const double fs = povl[p] > 0.0 ? normal.spring(povl[p]) : 0.0, fd = fdp[p], fc = Cohesion::enabled ? fcp[p] : 0.0;
      w_spring += fs * along;
      w_damp += fd * along;
      if constexpr (Cohesion::enabled) w_coh += fc * along;
      // The tangential force ft = F_ab - fn n (to round-off), and the torque
      // -R (n x ft) on each grain: its work -(n x ft) . (R_a dth_a + R_b dth_b).
      const double fn = fs + fd + fc;
      const double ftx = pFx[p] - fn * nx, fty = pFy[p] - fn * ny, ftz = pFz[p] - fn * nz;
      const double ra = kUniform ? uniform_radius : prad[a], rb = kUniform ? uniform_radius : prad[bb];
      const double rx = ra * sax[a] + rb * sax[bb], ry = ra * say[a] + rb * say[bb], rz = ra * saz[a] + rb * saz[bb];
      w_tan += ftx * ddx + fty * ddy + ftz * ddz - (pTx[p] * rx + pTy[p] * ry + pTz[p] * rz);
    }
    EnergyTally& t = scratch_.partial[b];
    t.work_normal_spring = w_spring;
    t.work_normal_damping = w_damp;
    t.work_cohesion = w_coh;
    t.work_tangential = w_tan;
  }

  GrainStore& g_;
  NeighbourList& list_;
  const Box& box_;
  const ForceRequest& req_;
  ForceScratch& scratch_;
  laws::NormalHooke normal_;
  laws::TangentialHistory<kDamped> tangential_;
  Cohesion cohesion_{};
  double reach_;
  double uniform_radius_;
};

// with_flags(f, b1, b2, ...) calls f(std::bool_constant<b1>{}, std::bool_constant<b2>{}, ...).
template <class F>
EnergyTally with_flags(F&& f) {
  return f();
}
template <class F, class... Bools>
EnergyTally with_flags(F&& f, bool first, Bools... rest) {
  if (first) return with_flags([&](auto... tail) { return f(std::true_type{}, tail...); }, rest...);
  return with_flags([&](auto... tail) { return f(std::false_type{}, tail...); }, rest...);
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
  // Kernels are specialised so that a scene without cohesion, tangential
  // damping or size dispersion runs code that does not evaluate them at all.
  static thread_local ForceScratch scratch;
  return with_flags(
      [&](auto cohesive, auto damped, auto measure, auto virial, auto uniform) {
        using Cohesion = std::conditional_t<decltype(cohesive)::value, laws::GaussianCohesion, laws::NoCohesion>;
        return Sweep<Cohesion, decltype(damped)::value, decltype(measure)::value, decltype(virial)::value,
                     decltype(uniform)::value>(grains, list, box, laws_in, request, scratch)
            .run();
      },
      p.has_cohesion(), p.has_tangential_damping(), request.measure, request.virial != nullptr,
      list.uniform_radius() > 0.0);
}

}  // namespace plugflow

#include "engine/neighbour_list.hpp"
#include "engine/huge_page_arena.hpp"
#include "engine/parallel.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <numeric>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

namespace plugflow {
using V = simd8::V;

namespace {
int clamp_index(double t, int n) {
  const int k = static_cast<int>(std::floor(t));
  return std::clamp(k, 0, n - 1);
}
constexpr int kMaxCells = 1 << 24;

// The grains' smallest and largest id; dense: as files and scenes number
// grains (1 .. N, give or take), so that a build finds grains by id
// through an array over the ids (NeighbourList::lay_out_and_fill; else
// through the grains sorted by id).
struct IdRange {
  std::int64_t lo = 0, hi = -1;
  bool dense = false;
};
IdRange id_range(const GrainStore& grains) {
  if (grains.size() == 0) return {};
  const auto [lo, hi] = std::minmax_element(grains.id.begin(), grains.id.end());
  return {*lo, *hi, *hi - *lo + 1 <= 4 * static_cast<std::int64_t>(grains.size()) + 1024};
}

// Minimum image of a coordinate difference: one compare for the grains of
// a build (wrapped into the box, |d| < length), Box::image otherwise.
inline double near_image(double d, double length) {
  if (__builtin_expect(std::fabs(d) >= 1.5 * length, 0)) return Box::image(d, length);
  return Box::image_near(d, length);
}

// r_ij^2 as the search and the fill both take it (the same arithmetic:
// the fill orders partners by it).
inline double squared_distance(double xi, double yi, double zi, double xj, double yj, double zj, double lx,
                               double ly) {
  const double dx = near_image(xi - xj, lx);
  const double dy = near_image(yi - yj, ly);
  const double dz = zi - zj;
  return dx * dx + dy * dy + dz * dz;
}

// The order of a grain's partners in its list: the smallest gap first
// (the distance beyond touching, r_ij - R_i - R_j), then the nearer, then
// the smaller id. With one radius that is nearest first; with several it
// still puts each grain's touching partners (and those in the cohesive
// reach) in its first slots whatever their sizes, so that the kernel's
// full path stops at the shallowest row it can (nearest first by centre
// distance listed a small touching partner after a large one that does
// not touch: bench/README.md, session 25).
struct PartnerOrder {
  double gap, rsq;
  std::uint32_t j;
  static PartnerOrder of(double rsq, double radius_sum, std::uint32_t j) { return {std::sqrt(rsq) - radius_sum, rsq, j}; }
  // By gap, then distance, then the partners' ids (`id`: of a partner).
  template <class Id>
  static bool before(const PartnerOrder& a, const PartnerOrder& b, Id&& id) {
    if (a.gap != b.gap) return a.gap < b.gap;
    return a.rsq != b.rsq ? a.rsq < b.rsq : id(a.j) < id(b.j);
  }
};

// Calls visit(s0, s1) for the slot ranges of the 27 cells around the cell
// of (x, y, z) (periodic in x and y); with 3 or more cells across, the 3
// cells of each x-row are one range.
template <class F>
void for_each_range_near(const CellGrid& grid, double x, double y, double z, F&& visit) {
  const int c = grid.cell_of(x, y, z);
  const int nx = grid.nx, ny = grid.ny, cx = c % nx, cy = (c / nx) % ny, cz = c / (nx * ny);
  const std::uint32_t* start = grid.cell_start.data();
  if (nx < 3 || ny < 3) {  // the periodic wrap can visit a cell twice: distinct cells one by one
    int cells[27];
    const int ncells = grid.neighbour_cells(cx, cy, cz, cells);
    for (int k = 0; k < ncells; ++k) visit(start[cells[k]], start[cells[k] + 1]);
    return;
  }
  for (int zc = std::max(cz - 1, 0); zc <= std::min(cz + 1, grid.nz - 1); ++zc) {
    for (int dy = -1; dy <= 1; ++dy) {
      const int row = (zc * ny + (cy + dy + ny) % ny) * nx;
      if (cx == 0) {
        visit(start[row], start[row + 2]);
        visit(start[row + nx - 1], start[row + nx]);
      } else if (cx == nx - 1) {
        visit(start[row + nx - 2], start[row + nx]);
        visit(start[row], start[row + 1]);
      } else {
        visit(start[row + cx - 1], start[row + cx + 2]);
      }
    }
  }
}

// Puts up to kMost partners in order of gap by rank, without a branch
// per comparison: each one's place is the number of gaps below its own,
// counted 8 at a time. A grain lists 10 to 20 partners, and a sort of so
// few spent its time on mispredicted branches (the fill's partners took
// 2.5 ms a build on 20000 grains; bench/README.md, session 25). Where
// the ranks cannot say (two partners at exactly one gap, a lattice; more
// than kMost partners; no AVX-512), std::sort with PartnerOrder::before
// decides, so the order is the same either way. `id`: a partner's id.
class RankByGap {
 public:
  static constexpr std::size_t kMost = 32;
  // The pairs themselves in order (the fill).
  template <class Id>
  void sort(PartnerOrder* pairs, std::size_t n, Id&& id) {
    if (!rank(pairs, n))
      return std::sort(pairs, pairs + n, [&](const PartnerOrder& a, const PartnerOrder& b) {
        return PartnerOrder::before(a, b, id);
      });
    for (std::size_t k = 0; k < n; ++k) sorted_[rank_[k]] = pairs[k];
    std::copy(sorted_, sorted_ + n, pairs);
  }
  // Where each place's pair was: pairs[from[r]] is the r-th (a reorder,
  // which moves the slots' other fields with them).
  template <class Id>
  void order(const PartnerOrder* pairs, std::size_t n, std::uint32_t* from, Id&& id) {
    if (!rank(pairs, n)) {
      std::iota(from, from + n, std::uint32_t{0});
      return std::sort(from, from + n, [&](std::uint32_t a, std::uint32_t b) {  // the keys are distinct
        return PartnerOrder::before(pairs[a], pairs[b], id);
      });
    }
    for (std::size_t k = 0; k < n; ++k) from[rank_[k]] = static_cast<std::uint32_t>(k);
  }

 private:
  bool rank(const PartnerOrder* pairs, std::size_t n) {
#if defined(__AVX512F__)
    if (n > kMost) return false;
    const std::size_t vectors = (n + simd8::kLanes - 1) / simd8::kLanes;
    for (std::size_t k = 0; k < vectors * simd8::kLanes; ++k) key_[k] = k < n ? pairs[k].gap : kFar;
    __m512d keys[kMost / simd8::kLanes];
    for (std::size_t v = 0; v < vectors; ++v) keys[v] = _mm512_load_pd(key_ + v * simd8::kLanes);
    for (std::size_t k = 0; k < n; ++k) {
      const __m512d mine = _mm512_set1_pd(key_[k]);
      unsigned below = 0, level = 0;
      for (std::size_t v = 0; v < vectors; ++v) {
        below += static_cast<unsigned>(__builtin_popcount(_mm512_cmp_pd_mask(keys[v], mine, _CMP_LT_OQ)));
        level += static_cast<unsigned>(__builtin_popcount(_mm512_cmp_pd_mask(keys[v], mine, _CMP_EQ_OQ)));
      }
      if (level != 1) return false;
      rank_[k] = static_cast<std::uint8_t>(below);
    }
    return true;
#else
    (void)pairs;
    (void)n;
    return false;
#endif
  }
  static constexpr double kFar = std::numeric_limits<double>::infinity();  // padding: below nothing
  alignas(64) double key_[kMost];
  std::uint8_t rank_[kMost];
  PartnerOrder sorted_[kMost];
};

}  // namespace

void CellGrid::build(const GrainStore& grains, const Box& box, double min_cell_size) {
  const std::size_t n = grains.size();
  nx = std::max(1, static_cast<int>(std::floor(box.lx / min_cell_size)));
  ny = std::max(1, static_cast<int>(std::floor(box.ly / min_cell_size)));
  size_x = box.lx / nx;
  size_y = box.ly / ny;
  double z_lo = 0.0, z_hi = 0.0;
  if (n > 0) {
    const auto [lo, hi] = std::minmax_element(grains.z.begin(), grains.z.end());
    z_lo = *lo;
    z_hi = *hi;
  }
  z_min = z_lo;
  size_z = min_cell_size;
  // Grains far above the rest (ejected) share the top cell rather than
  // inflating the grid; distances are still checked, so nothing is missed.
  const long columns = static_cast<long>(nx) * ny;
  const long max_nz = std::max(1L, std::min<long>(kMaxCells / columns, 4 * static_cast<long>(n) / columns + 4));
  nz = static_cast<int>(std::clamp<long>(static_cast<long>(std::floor((z_hi - z_lo) / size_z)) + 1, 1, max_nz));

  const std::size_t cells = static_cast<std::size_t>(nx) * ny * nz;
  cell_start.assign(cells + 1, 0);
  // The cells in parallel (three divisions a grain), the counting sort in
  // store order on one thread (the order within a cell is the grains'),
  // the slot copies in parallel again.
  std::vector<std::uint32_t> cell_of_grain(n);
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i)
    cell_of_grain[i] = static_cast<std::uint32_t>(cell_of(grains.x[i], grains.y[i], grains.z[i]));
  for (std::size_t i = 0; i < n; ++i) ++cell_start[cell_of_grain[i] + 1];
  std::partial_sum(cell_start.begin(), cell_start.end(), cell_start.begin());
  grain_of_slot.resize(n);
  std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
  for (std::size_t i = 0; i < n; ++i) grain_of_slot[fill[cell_of_grain[i]]++] = static_cast<std::uint32_t>(i);
  for (AlignedVector<double>* v : {&slot_x, &slot_y, &slot_z, &slot_r}) v->assign(n + simd8::kLanes, 0.0);
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t s = 0; s < n; ++s) {
    const std::uint32_t i = grain_of_slot[s];
    slot_x[s] = grains.x[i];
    slot_y[s] = grains.y[i];
    slot_z[s] = grains.z[i];
    slot_r[s] = grains.radius[i];
  }
}

int CellGrid::cell_of(double x, double y, double z) const {
  const int cx = clamp_index(x / size_x, nx);
  const int cy = clamp_index(y / size_y, ny);
  const int cz = clamp_index((z - z_min) / size_z, nz);
  return (cz * ny + cy) * nx + cx;
}

int CellGrid::neighbour_cells(int cx, int cy, int cz, int out[27]) const {
  const bool distinct = nx >= 3 && ny >= 3;  // else the periodic wrap can visit a cell twice (z does not wrap)
  int count = 0;
  for (int dz = -1; dz <= 1; ++dz) {
    const int z = cz + dz;
    if (z < 0 || z >= nz) continue;
    for (int dy = -1; dy <= 1; ++dy) {
      const int y = (cy + dy + ny) % ny;
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = (cx + dx + nx) % nx;
        const int c = (z * ny + y) * nx + x;
        if (distinct || std::find(out, out + count, c) == out + count) out[count++] = c;
      }
    }
  }
  return count;
}

void NeighbourList::build(const GrainStore& grains, const Box& box, double reach, double skin,
                          ContactTable history) {
  free_slots();
  Found found;
  {
    CellGrid grid;
    grid.build(grains, box, cell_size(grains, reach, skin));
    search(grains, box, grid, reach, skin, nullptr, found);
  }
  lay_out_and_fill(grains, box, found, {}, {}, history);
  flow.reset(grains.size(), cell_size(grains, reach, skin));
}

void NeighbourList::build_balanced(GrainStore& grains, const Box& box, double reach, double skin,
                                   ContactTable history) {
  const std::size_t n = grains.size();
  free_slots();
  Found found;
  std::vector<std::uint32_t> in_reach;
  {
    CellGrid grid;
    grid.build(grains, box, cell_size(grains, reach, skin));
    search(grains, box, grid, reach, skin, &in_reach, found);
  }
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  const std::size_t window = balance_window(grains, box);
  const std::size_t windows = (n + window - 1) / window;
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t w = 0; w < windows; ++w)  // each window on its own: the same order on any number of threads
    std::stable_sort(order.begin() + w * window, order.begin() + std::min(n, (w + 1) * window),
                     [&](std::size_t a, std::size_t b) {
                       return in_reach[a] != in_reach[b] ? in_reach[a] > in_reach[b] : count[a] > count[b];
                     });
  grains.permute(order);
  AlignedVector<std::uint32_t> counted(n);
  for (std::size_t k = 0; k < n; ++k) counted[k] = count[order[k]];
  count.swap(counted);
  AlignedVector<std::uint32_t>().swap(counted);  // not kept through the fill
  std::vector<std::uint32_t>().swap(in_reach);
  std::vector<std::uint32_t> new_of(n);
  for (std::size_t k = 0; k < n; ++k) new_of[order[k]] = static_cast<std::uint32_t>(k);
  lay_out_and_fill(grains, box, found, order, new_of, history);
  flow.reset(n, cell_size(grains, reach, skin));
}

std::size_t NeighbourList::balance_window(const GrainStore& grains, const Box& box) {
  // The mobile grains' mean diameter and volume (all grains' if none moves).
  double diameters = 0.0, volumes = 0.0;
  std::size_t counted = 0;
  const bool any_mobile = grains.mobile_count() > 0;
  for (std::size_t i = 0; i < grains.size(); ++i) {
    if (any_mobile && grains.frozen[i]) continue;
    const double r = grains.radius[i];
    diameters += 2.0 * r;
    volumes += 4.0 / 3.0 * std::numbers::pi * r * r * r;
    ++counted;
  }
  if (counted == 0 || !(volumes > 0.0)) return kMaxBalanceWindow;
  constexpr double kVolumeFraction = 0.6;
  const double layer = kBalanceLayer * diameters / static_cast<double>(counted);
  const double per_layer = kVolumeFraction * box.lx * box.ly * layer / (volumes / static_cast<double>(counted));
  std::size_t window = kMinBalanceWindow;  // the nearest power of two (in log), within the bounds
  while (window < kMaxBalanceWindow && per_layer >= std::sqrt(2.0) * static_cast<double>(window)) window *= 2;
  return window;
}

double NeighbourList::cell_size(const GrainStore& grains, double reach, double skin) {
  const double max_radius = grains.size() ? *std::max_element(grains.radius.begin(), grains.radius.end()) : 0.5;
  return 2.0 * max_radius + reach + skin;
}

void NeighbourList::free_slots() {
  slots_before_ = padded_slot_count();
  AlignedVector<std::uint32_t>().swap(neighbour);
  AlignedVector<double>().swap(meff);
  AlignedVector<std::uint32_t>().swap(history_row);
  history_blocks.release();
  AlignedVector<std::uint8_t>().swap(flags);
  AlignedVector<double>().swap(clear_until);
  std::vector<std::int64_t>().swap(begin_step);
  std::vector<double>().swap(begin_height);
}

void NeighbourList::search(const GrainStore& grains, const Box& box, const CellGrid& grid, double reach, double skin,
                           std::vector<std::uint32_t>* in_reach, Found& found) {
  const std::size_t n = grains.size();
  const std::size_t expected = slots_before_ > 0 ? slots_before_ : 12 * n;  // the list before is a good guess
  count.assign(n, 0);
  if (in_reach) in_reach->assign(n, 0);
  const std::size_t pieces = (n + Found::kSearchPiece - 1) / Found::kSearchPiece;
  found.thread_of.assign(pieces, 0);
  found.first.assign(n, 0);
  found.partners.clear();
  // Each thread's partners in one array in the arena (not malloc's heap,
  // whose freed pages would stay resident beside the history that follows),
  // grown in a vector of the thread's own and moved into `found` at the
  // end: the threads' vectors side by side in found.partners share a cache
  // line, and an insert per grain into them had the two cores pass it to
  // and fro (two threads searched no faster than one; bench/README.md,
  // session 25).
#pragma omp parallel if (n > parallel_threshold())
  {
#pragma omp single
    found.partners.resize(omp_get_num_threads());
    AlignedVector<std::uint32_t> partners;
    partners.reserve(expected * 5 / 4 / found.partners.size() + 64);
    std::vector<std::uint32_t> seen(256);  // a grain's candidates, the near ones first
#pragma omp for schedule(dynamic, 1)
    for (std::size_t p = 0; p < pieces; ++p) {
      found.thread_of[p] = static_cast<std::uint32_t>(omp_get_thread_num());
      for (std::size_t i = p * Found::kSearchPiece; i < std::min(n, (p + 1) * Found::kSearchPiece); ++i) {
        found.first[i] = static_cast<std::uint32_t>(partners.size());
        if (grains.frozen[i]) continue;
        std::uint32_t interacting = 0, near_ones = 0;
        const double xi = grains.x[i], yi = grains.y[i], zi = grains.z[i], radius_i = grains.radius[i];
        // Partner j is near within R_i + R_j + reach + skin, interacting
        // within R_i + R_j + reach; eight candidates at a time.
        const V vxi = simd8::broadcast(xi), vyi = simd8::broadcast(yi), vzi = simd8::broadcast(zi);
        const V listed_reach = simd8::broadcast(radius_i + reach + skin), reach_i = simd8::broadcast(radius_i + reach);
        const V lx = simd8::broadcast(box.lx), half_x = simd8::broadcast(0.5 * box.lx),
                neg_half_x = simd8::broadcast(-0.5 * box.lx), far_x = simd8::broadcast(1.5 * box.lx);
        const V ly = simd8::broadcast(box.ly), half_y = simd8::broadcast(0.5 * box.ly),
                neg_half_y = simd8::broadcast(-0.5 * box.ly), far_y = simd8::broadcast(1.5 * box.ly);
        auto keep = [&](std::uint32_t j, bool interacts) {
          if (j == i) return;
          if (near_ones == seen.size()) seen.resize(2 * seen.size());
          seen[near_ones++] = j;
          interacting += interacts ? 1 : 0;
        };
        for_each_range_near(grid, xi, yi, zi, [&](std::uint32_t s0, std::uint32_t s1) {
          for (std::uint32_t s = s0; s < s1; s += simd8::kLanes) {
            const unsigned valid = s1 - s >= simd8::kLanes ? 0xffu : (1u << (s1 - s)) - 1u;
            const V rj = simd8::load(grid.slot_r.data() + s);
            const V ex = vxi - simd8::load(grid.slot_x.data() + s), ey = vyi - simd8::load(grid.slot_y.data() + s);
            const V dz = vzi - simd8::load(grid.slot_z.data() + s);
            if (simd8::bits((simd8::abs(ex) >= far_x) | (simd8::abs(ey) >= far_y)) & valid) {
              // A grain not wrapped into the box (far from it): one at a time.
              for (std::uint32_t t = s; t < std::min(s1, s + static_cast<std::uint32_t>(simd8::kLanes)); ++t) {
                const std::uint32_t j = grid.grain_of_slot[t];
                const double rsq = squared_distance(xi, yi, zi, grains.x[j], grains.y[j], grains.z[j], box.lx, box.ly);
                const double range = radius_i + reach + skin + grains.radius[j], interact = radius_i + reach + grains.radius[j];
                if (rsq < range * range) keep(j, rsq < interact * interact);
              }
              continue;
            }
            const V dx = Box::image_near(ex, lx, half_x, neg_half_x), dy = Box::image_near(ey, ly, half_y, neg_half_y);
            const V rsq = dx * dx + dy * dy + dz * dz;
            const V range = listed_reach + rj, interact = reach_i + rj;
            unsigned near = simd8::bits(rsq < range * range) & valid;
            const unsigned interacts = simd8::bits(rsq < interact * interact);
#if defined(__AVX512F__) && defined(__AVX512VL__)
            // The near ones but grain i itself, in lane order (as keep()
            // takes them one by one below), packed into `seen` by one
            // compress: no branch per partner.
            if (near_ones + simd8::kLanes > seen.size()) seen.resize(2 * seen.size());
            const __mmask8 lanes = static_cast<__mmask8>(near);
            const __m256i js = _mm256_maskz_loadu_epi32(lanes, grid.grain_of_slot.data() + s);
            const unsigned kept =
                lanes & ~_mm256_mask_cmpeq_epi32_mask(lanes, js, _mm256_set1_epi32(static_cast<int>(i)));
            _mm256_storeu_si256(reinterpret_cast<__m256i*>(seen.data() + near_ones),
                                _mm256_maskz_compress_epi32(static_cast<__mmask8>(kept), js));
            near_ones += static_cast<std::uint32_t>(__builtin_popcount(kept));
            interacting += static_cast<std::uint32_t>(__builtin_popcount(kept & interacts));
#else
            while (near != 0) {  // one or two of eight
              const int l = __builtin_ctz(near);
              near &= near - 1;
              keep(grid.grain_of_slot[s + l], (interacts >> l) & 1u);
            }
#endif
          }
        });
        partners.insert(partners.end(), seen.begin(), seen.begin() + near_ones);
        count[i] = near_ones;
        if (in_reach) (*in_reach)[i] = interacting;
      }
    }
    found.partners[omp_get_thread_num()] = std::move(partners);
  }
}

void NeighbourList::lay_out_and_fill(const GrainStore& grains, const Box& box, Found& found,
                                     const std::vector<std::size_t>& old_of, const std::vector<std::uint32_t>& new_of,
                                     ContactTable& history) {
  const std::size_t n = grains.size();
  const double max_radius = n ? *std::max_element(grains.radius.begin(), grains.radius.end()) : 0.5;

  // Grain i's partners from the search, smallest gap first (PartnerOrder).
  auto candidates = [&](std::size_t i, std::vector<PartnerOrder>& out, RankByGap& order) {
    const std::size_t at_search = old_of.empty() ? i : old_of[i], listed = count[i];
    const std::uint32_t* partner = found.of(at_search);
    if (out.size() < listed) out.resize(listed);
    for (std::size_t k = 0; k < listed; ++k) {
      const std::uint32_t j = new_of.empty() ? partner[k] : new_of[partner[k]];
      out[k] = PartnerOrder::of(
          squared_distance(grains.x[i], grains.y[i], grains.z[i], grains.x[j], grains.y[j], grains.z[j], box.lx, box.ly),
          grains.radius[i] + grains.radius[j], j);
    }
    order.sort(out.data(), listed, [&](std::uint32_t j) { return grains.id[j]; });
    return listed;
  };

  // The counts are in; lay out the groups, then fill them.
  const std::size_t group_count = (n + kGroupSize - 1) / kGroupSize;
  group_offset.assign(group_count + 1, 0);
  max_depth_ = 0;
  for (std::size_t G = 0; G < group_count; ++G) {
    std::uint32_t deepest = 0;
    for (std::size_t i = G * kGroupSize; i < std::min(n, (G + 1) * kGroupSize); ++i) deepest = std::max(deepest, count[i]);
    group_offset[G + 1] = group_offset[G] + kGroupSize * deepest;
    max_depth_ = std::max<std::size_t>(max_depth_, deepest);
  }
  const std::size_t slots = group_offset[group_count];
  min_radius_ = n > 0 ? *std::min_element(grains.radius.begin(), grains.radius.end()) : 0.0;
  uniform_radius_ = n > 0 && max_radius == min_radius_ ? min_radius_ : 0.0;
  const auto [lightest, heaviest] = std::minmax_element(grains.mass.begin(), grains.mass.end());
  uniform_mass_ = n > 0 && *lightest == *heaviest ? *lightest : 0.0;
  const bool one_kind = this->one_kind();  // the kernel computes meff then

  // First the partners, smallest gap first, and what follows from them alone...
  neighbour.assign(slots, 0);
  if (one_kind) AlignedVector<double>().swap(meff);
  else meff.assign(slots, 0.0);
  flags.assign(slots, 0);
  forget_clearances();
#pragma omp parallel if (n > parallel_threshold())
  {
    std::vector<PartnerOrder> nearest;
    RankByGap order;
#pragma omp for schedule(dynamic, 32)
    for (std::size_t G = 0; G < group_count; ++G) {
      for (std::size_t i = G * kGroupSize; i < std::min(n, (G + 1) * kGroupSize); ++i) {
        if (grains.frozen[i]) continue;
        const std::size_t listed = candidates(i, nearest, order);
        for (std::size_t k = 0; k < listed; ++k) {
          const std::size_t s = slot(i, k);
          const std::uint32_t j = nearest[k].j;
          neighbour[s] = j;
          const double mi = grains.mass[i], mj = grains.mass[j];
          if (!one_kind) meff[s] = grains.frozen[j] ? mi : mi * mj / (mi + mj);
          const bool speaks = grains.frozen[j] || grains.id[i] < grains.id[j];
          flags[s] = (speaks ? kSpeaks : 0) | (grains.frozen[j] ? kPartnerFrozen : 0);
        }
      }
    }
  }
  found = Found{};  // ...then the history, in the search's memory
  const std::size_t rows = slots / kGroupSize;
  history_row.assign(rows, HistoryPool::kZero);
  history_blocks.reset(rows, omp_get_max_threads());
  if (track_begins) {
    begin_step.assign(slots, -1);
    begin_height.assign(slots, 0.0);
  } else {
    std::vector<std::int64_t>().swap(begin_step);
    std::vector<double>().swap(begin_height);
  }
  // Each record's two slots (one against a frozen grain) take its history:
  // first the flags and the begins, then a block for each row where some
  // lane holds (in row order), then the values (sign: +1 on the smaller
  // id's slot).
  ContactRecords& records = history.records_to_consume();
  auto put_flags = [&](std::size_t s, const ContactRecord& rec, double) {
    if (rec.ux != 0.0 || rec.uy != 0.0 || rec.uz != 0.0) flags[s] |= kHeld;
    if (flags[s] & kSpeaks) {  // every record is a contact in progress
      flags[s] |= kEngaged;
      if (track_begins) {
        begin_step[s] = rec.begin_step;
        begin_height[s] = rec.begin_height;
      }
    }
  };
  // The values go in from the records whose u is not zero, packed at the
  // front of the table as their slots and u alone (Placed, 32 B of the 56
  // of a record), whose tail then goes back to the system: the history
  // blocks the rows take next would otherwise come on top of the whole
  // table, the peak of the 125000-grain slab's run (bench/README.md,
  // session 32).
  struct Placed {
    std::uint32_t slot_a, slot_b;  // kNoSlot: not listed
    double ux, uy, uz;
  };
  static_assert(sizeof(Placed) <= sizeof(ContactRecord));
  constexpr std::uint32_t kNoSlot = ~std::uint32_t{0};
  auto put_values = [&](std::size_t s, const Placed& rec, double sign) {
    HistoryBlock& b = history_blocks.block(history_row[s / kGroupSize]);
    if (!(flags[s] & kHeld)) return;  // (every Placed has u != 0, so put_flags held it: a guard of block 0, the zeros rows share)
    const std::size_t lane = s % kGroupSize;
    b.u[0][lane] = sign * rec.ux;
    b.u[1][lane] = sign * rec.uy;
    b.u[2][lane] = sign * rec.uz;
  };
  auto take_blocks = [&] {  // (a row beyond takes its block when it first holds, and compaction puts it in order)
    for (std::size_t r = 0; r < rows; ++r) {
      if (!row_holds(r)) continue;
      history_row[r] = history_blocks.take(0);
      std::memset(&history_blocks.block(history_row[r]), 0, sizeof(HistoryBlock));
    }
  };
  // From the records, through an index of the grains by id: an array over
  // the ids where they are dense (as files and scenes number grains), else
  // the grains sorted by id, searched (a tiled or cut state, ids far apart).
  // Each slot is written by the one record of its pair.
  constexpr std::uint32_t kNone = ~std::uint32_t{0};
  const IdRange ids = id_range(grains);
  std::vector<std::uint32_t> index_of;                        // dense: grain of id lo + k
  std::vector<std::pair<std::int64_t, std::uint32_t>> by_id;  // sparse: (id, grain), by id
  if (ids.dense) {
    index_of.assign(static_cast<std::size_t>(ids.hi - ids.lo + 1), kNone);
    for (std::size_t i = 0; i < n; ++i) index_of[static_cast<std::size_t>(grains.id[i] - ids.lo)] = static_cast<std::uint32_t>(i);
  } else {
    by_id.resize(n);
    for (std::size_t i = 0; i < n; ++i) by_id[i] = {grains.id[i], static_cast<std::uint32_t>(i)};
    std::sort(by_id.begin(), by_id.end());
  }
  auto grain = [&](std::int64_t id) -> std::uint32_t {
    if (id < ids.lo || id > ids.hi) return kNone;
    if (ids.dense) return index_of[static_cast<std::size_t>(id - ids.lo)];
    const auto at = std::lower_bound(by_id.begin(), by_id.end(), std::pair{id, std::uint32_t{0}});
    return at != by_id.end() && at->first == id ? at->second : kNone;
  };
  auto slot_of = [&](std::uint32_t i, std::uint32_t j) {  // grain i's slot of partner j, if listed
    for (std::size_t k = 0; k < count[i]; ++k)
      if (neighbour[slot(i, k)] == j) return slot(i, k);
    return ~std::size_t{0};
  };
  // Flags and begins; each record keeps its two slots (in its begin step,
  // read by then).
  if (neighbour.size() >= kNoSlot)
    throw std::length_error("NeighbourList: " + std::to_string(neighbour.size()) + " slots, more than 32-bit slot numbers hold");
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t r = 0; r < records.size(); ++r) {
    ContactRecord& rec = records[r];
    const std::uint32_t a = grain(rec.id_a), b = grain(rec.id_b);
    std::size_t sa = ~std::size_t{0}, sb = ~std::size_t{0};
    if (a != kNone && b != kNone) {
      sa = slot_of(a, b);
      sb = slot_of(b, a);
    }
    if (sa != ~std::size_t{0}) put_flags(sa, rec, 1.0);
    if (sb != ~std::size_t{0}) put_flags(sb, rec, -1.0);
    const std::uint64_t slot_a = sa == ~std::size_t{0} ? kNoSlot : sa, slot_b = sb == ~std::size_t{0} ? kNoSlot : sb;
    rec.begin_step = static_cast<std::int64_t>(slot_a | slot_b << 32);
  }
  // Packed in place, in order: a record is read whole before its Placed
  // is written, and a Placed never reaches past its own record's bytes.
  unsigned char* const table = reinterpret_cast<unsigned char*>(records.data());
  std::size_t kept = 0;
  for (std::size_t r = 0; r < records.size(); ++r) {
    const ContactRecord rec = records[r];
    const auto packed = static_cast<std::uint64_t>(rec.begin_step);
    const Placed p{static_cast<std::uint32_t>(packed), static_cast<std::uint32_t>(packed >> 32), rec.ux, rec.uy, rec.uz};
    if ((p.slot_a == kNoSlot && p.slot_b == kNoSlot) || (rec.ux == 0.0 && rec.uy == 0.0 && rec.uz == 0.0)) continue;
    std::memcpy(table + kept * sizeof(Placed), &p, sizeof p);
    ++kept;
  }
  huge_pages::drop(table + kept * sizeof(Placed), records.size() * sizeof(ContactRecord) - kept * sizeof(Placed));
  take_blocks();
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t k = 0; k < kept; ++k) {
    Placed p;
    std::memcpy(&p, table + k * sizeof(Placed), sizeof p);
    if (p.slot_a != kNoSlot) put_values(p.slot_a, p, 1.0);
    if (p.slot_b != kNoSlot) put_values(p.slot_b, p, -1.0);
  }
  history = ContactTable{};  // its values are in the slots: freed before the flow's per-grain arrays are sized
  AlignedVector<std::uint32_t>().swap(reader_first);  // (found when the kernel first needs them: find_readers)
  AlignedVector<std::uint32_t>().swap(reader_last);
  std::vector<std::uint32_t>().swap(partner_blocks_begin);  // (likewise: find_partner_blocks)
  std::vector<std::uint32_t>().swap(partner_blocks);
  std::vector<std::uint32_t>().swap(window_front);
  ++builds_;
  reordered_ = false;
}

void NeighbourList::find_readers() {
  const std::size_t n = count.size(), group_count = groups();
  reader_first.resize(group_count);
  reader_last.resize(group_count);
  for (std::size_t G = 0; G < group_count; ++G) reader_first[G] = reader_last[G] = static_cast<std::uint32_t>(G);
  // Serial: 1.6 million slots on the 125000-grain slab, a few ms a build.
  for (std::size_t i = 0; i < n; ++i) {
    const auto reader = static_cast<std::uint32_t>(i / kGroupSize);
    for (std::size_t k = 0; k < count[i]; ++k) {
      const std::size_t read = neighbour[slot(i, k)] / kGroupSize;
      reader_first[read] = std::min(reader_first[read], reader);
      reader_last[read] = std::max(reader_last[read], reader);
    }
  }
  readers_ahead = 0;
  for (std::size_t G = 0; G < group_count; ++G) readers_ahead = std::max<std::size_t>(readers_ahead, reader_last[G] - G);
}

void NeighbourList::find_partner_blocks() {
  const std::size_t n = count.size(), block_count = blocks(), block_grains = kBlockGroups * kGroupSize;
  partner_blocks_begin.assign(block_count + 1, 0);
  partner_blocks.clear();
  window_front.assign(block_count, 0);
  std::vector<std::uint32_t> seen(block_count, ~std::uint32_t{0});  // the last block that named each
  std::uint32_t front = 0;
  // Serial, as find_readers: one pass over the slots, once a build.
  for (std::size_t b = 0; b < block_count; ++b) {
    for (std::size_t i = b * block_grains; i < std::min(n, (b + 1) * block_grains); ++i)
      for (std::size_t k = 0; k < count[i]; ++k) {
        const std::uint32_t j = neighbour[slot(i, k)];
        front = std::max(front, j + 1);
        const std::size_t c = j / block_grains;
        if (seen[c] == b) continue;
        seen[c] = static_cast<std::uint32_t>(b);
        partner_blocks.push_back(static_cast<std::uint32_t>(c));
      }
    partner_blocks_begin[b + 1] = static_cast<std::uint32_t>(partner_blocks.size());
    window_front[b] = front;
  }
}

std::size_t NeighbourList::slot_count() const {
  std::size_t total = 0;
  for (std::uint32_t c : count) total += c;
  return total;
}

std::size_t NeighbourList::held_count(std::size_t first, std::size_t last) const {
  std::size_t held = 0;
  for (std::size_t i = first; i < last; ++i)
    for (std::size_t k = 0; k < count[i]; ++k) held += holds(slot(i, k)) ? 1 : 0;
  return held;
}

ContactRecords NeighbourList::held_records(const GrainStore& grains) const {
  // In store order, as for_each_held: each block of grains counts its
  // contacts, then writes them from its offset (in parallel: a list build
  // takes this on every rebuild).
  const std::size_t n = count.size();
  constexpr std::size_t kBlock = 1024;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::size_t> offset(blocks + 1, 0);
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t b = 0; b < blocks; ++b) offset[b + 1] = held_count(b * kBlock, std::min(n, (b + 1) * kBlock));
  for (std::size_t b = 0; b < blocks; ++b) offset[b + 1] += offset[b];
  ContactRecords records(offset[blocks]);  // exactly: 56 B per contact, no growth slack
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
  for (std::size_t b = 0; b < blocks; ++b) {
    std::size_t at = offset[b];
    for_each_held(grains, b * kBlock, std::min(n, (b + 1) * kBlock), [&](const ContactRecord& r) { records[at++] = r; });
  }
  return records;
}

ContactTable NeighbourList::extract_history(const GrainStore& grains) const {
  // The build goes through the records one by one (lay_out_and_fill),
  // whatever the ids: no order needed.
  return ContactTable(held_records(grains));
}

std::vector<std::size_t> cell_sort_order(const GrainStore& grains, const Box& box, double cell_size) {
  CellGrid grid;
  grid.build(grains, box, cell_size);
  const std::size_t n = grains.size();
  const std::uint64_t layer = static_cast<std::uint64_t>(grid.nx) * static_cast<std::uint64_t>(grid.ny);
  const std::uint64_t slices = static_cast<std::uint64_t>(grid.nz) * kSortSlicesPerCell;
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    // The grid's cell, its layer cut into kSortSlicesPerCell slices by height.
    const std::uint64_t cell = static_cast<std::uint64_t>(grid.cell_of(grains.x[i], grains.y[i], grains.z[i]));
    const double height = (grains.z[i] - grid.z_min) / grid.size_z * kSortSlicesPerCell;
    const std::uint64_t slice = static_cast<std::uint64_t>(  // (the grid's top cell takes what lies above it)
        height > 0.0 ? std::min(height, static_cast<double>(slices - 1)) : 0.0);
    key[i] = (grains.frozen[i] ? 0ULL : (1ULL << 62)) + slice * layer + cell % layer;
  }
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return key[a] != key[b] ? key[a] < key[b] : grains.id[a] < grains.id[b];
  });
  return order;
}

void NeighbourList::permute_slots(std::size_t i, const std::uint32_t* from, double (*u)[kGroupSize]) {
  const std::size_t listed = count[i];
  auto permute = [&](auto&& at) {
    using T = std::decay_t<decltype(at(0))>;
    T held[64];  // a step allocates nothing (more slots than that: only with very unequal sizes)
    std::vector<T> spill;
    T* copy = listed <= 64 ? held : (spill.resize(listed), spill.data());
    for (std::size_t k = 0; k < listed; ++k) copy[k] = at(from[k]);
    for (std::size_t k = 0; k < listed; ++k) at(k) = copy[k];
  };
  auto field = [&](auto& f) {
    permute([&](std::size_t k) -> decltype(f[0])& { return f[slot(i, k)]; });
  };
  field(neighbour);
  field(flags);
  if (!meff.empty()) field(meff);
  if (track_begins) {
    field(begin_step);
    field(begin_height);
  }
  const std::size_t lane = i % kGroupSize;
  for (std::size_t c = 0; c < 3; ++c) permute([&](std::size_t k) -> double& { return u[3 * k + c][lane]; });
}

void NeighbourList::get_group_history(std::size_t G, double (*u)[kGroupSize]) const {
  const std::size_t row0 = group_offset[G] / kGroupSize;
  for (std::size_t k = 0; k < depth(G); ++k) {
    const HistoryBlock& b = history_blocks.block(history_row[row0 + k]);
    for (std::size_t c = 0; c < 3; ++c) std::memcpy(u[3 * k + c], b.u[c], sizeof b.u[c]);
  }
}

void NeighbourList::put_group_history(std::size_t G, const double (*u)[kGroupSize], int thread) {
  const std::size_t row0 = group_offset[G] / kGroupSize, rows = depth(G);
  // The group's blocks go to its rows that hold, in row order; any left
  // over are given back, any missing taken.
  std::uint32_t spare[64];
  std::vector<std::uint32_t> spill;
  std::uint32_t* own = rows <= 64 ? spare : (spill.resize(rows), spill.data());
  std::size_t owned = 0, used = 0;
  for (std::size_t k = 0; k < rows; ++k)
    if (history_row[row0 + k] != HistoryPool::kZero) own[owned++] = history_row[row0 + k];
  for (std::size_t k = 0; k < rows; ++k) {
    std::uint32_t& b = history_row[row0 + k];
    if (!row_holds(row0 + k)) {
      b = HistoryPool::kZero;
      continue;
    }
    b = used < owned ? own[used++] : history_blocks.take(thread);
    HistoryBlock& block = history_blocks.block(b);
    for (std::size_t c = 0; c < 3; ++c) std::memcpy(block.u[c], u[3 * k + c], sizeof block.u[c]);
  }
  for (; used < owned; ++used) history_blocks.give(thread, own[used]);
}

void NeighbourList::compact_history() {
  const std::size_t rows = history_row.size();
  for (std::size_t r = 0; r < rows; ++r)
    if (!row_holds(r)) history_row[r] = HistoryPool::kZero;  // u = 0 in every lane
  history_blocks.compact(history_row.data(), rows);
}

void NeighbourList::set_history(std::size_t s, double ux, double uy, double uz) {
  const std::size_t G = std::upper_bound(group_offset.begin(), group_offset.end(), s) - group_offset.begin() - 1;
  std::vector<double> u(3 * depth(G) * kGroupSize);
  auto* rows = reinterpret_cast<double (*)[kGroupSize]>(u.data());
  get_group_history(G, rows);
  const std::size_t k = (s - group_offset[G]) / kGroupSize, lane = s % kGroupSize;
  rows[3 * k][lane] = ux;
  rows[3 * k + 1][lane] = uy;
  rows[3 * k + 2][lane] = uz;
  if (ux != 0.0 || uy != 0.0 || uz != 0.0) flags[s] |= kHeld;
  put_group_history(G, rows, 0);
  history_blocks.settle();
}

namespace {

// A group's history as permute_slots() wants it, on the stack where the
// group is at most 64 deep (a step allocates nothing).
class GroupHistory {
 public:
  double (*rows(std::size_t depth))[kGroupSize] {
    if (depth <= 64) return on_stack_;
    if (spill_.size() < 3 * depth * kGroupSize) spill_.resize(3 * depth * kGroupSize);
    return reinterpret_cast<double (*)[kGroupSize]>(spill_.data());
  }

 private:
  double on_stack_[3 * 64][kGroupSize];
  std::vector<double> spill_;
};

}  // namespace

void NeighbourList::reorder(const GrainStore& grains, const Box& box, const double* pos3) {
  const std::size_t n = count.size();
  const auto position = [&](std::size_t i, double p[3]) {
    if (pos3) {
      std::memcpy(p, pos3 + 3 * i, 3 * sizeof(double));
    } else {
      p[0] = grains.x[i], p[1] = grains.y[i], p[2] = grains.z[i];
    }
  };
  history_blocks.ensure_threads(omp_get_max_threads());
#pragma omp parallel if (n > parallel_threshold())
  {
    PartnerOrder keys_on_stack[64];
    std::uint32_t from_on_stack[64];
    std::vector<PartnerOrder> key_spill;
    std::vector<std::uint32_t> from_spill;
    GroupHistory history;
    RankByGap ranks;
    const int me = omp_get_thread_num();
#pragma omp for schedule(static)
    for (std::size_t G = 0; G < groups(); ++G) {  // by groups: a group's lanes share its history blocks
      double (*u)[kGroupSize] = history.rows(depth(G));
      get_group_history(G, u);
      for (std::size_t i = G * kGroupSize; i < std::min(n, (G + 1) * kGroupSize); ++i) {
        const std::size_t listed = count[i];
        if (listed < 2) continue;
        if (listed > 64 && key_spill.size() < listed) {
          key_spill.resize(listed);
          from_spill.resize(listed);
        }
        PartnerOrder* keys = listed <= 64 ? keys_on_stack : key_spill.data();
        std::uint32_t* from = listed <= 64 ? from_on_stack : from_spill.data();
        double pi[3];
        position(i, pi);
        for (std::size_t k = 0; k < listed; ++k) {
          const std::uint32_t j = neighbour[slot(i, k)];
          double pj[3];
          position(j, pj);
          // (the build's arithmetic: a reorder puts them as a build would)
          keys[k] = PartnerOrder::of(squared_distance(pi[0], pi[1], pi[2], pj[0], pj[1], pj[2], box.lx, box.ly),
                                     grains.radius[i] + grains.radius[j], j);
        }
        ranks.order(keys, listed, from, [&](std::uint32_t j) { return grains.id[j]; });
        permute_slots(i, from, u);
      }
      put_group_history(G, u, me);
    }
  }
  history_blocks.settle();
  compact_history();
  forget_clearances();
  reordered_ = true;
}

std::vector<std::uint32_t> NeighbourList::slot_order() const {
  std::vector<std::uint32_t> order;
  if (!reordered_) return order;
  order.reserve(slot_count());
  for_each_in_slot_order([&](std::uint32_t j) { order.push_back(j); });
  return order;
}

void NeighbourList::restore_order(const std::vector<std::uint32_t>& order) {
  if (order.empty()) return;
  if (order.size() != slot_count()) throw std::invalid_argument("NeighbourList::restore_order: another list's order");
  std::vector<std::size_t> first(count.size() + 1, 0);  // grain i's partners: order[first[i] .. first[i + 1])
  for (std::size_t i = 0; i < count.size(); ++i) first[i + 1] = first[i] + count[i];
  bool mismatch = false;
  history_blocks.ensure_threads(omp_get_max_threads());
#pragma omp parallel if (count.size() > parallel_threshold())
  {
    std::vector<std::uint32_t> from;
    GroupHistory history;
    const int me = omp_get_thread_num();
    bool bad = false;
#pragma omp for schedule(static)
    for (std::size_t G = 0; G < groups(); ++G) {  // by groups: a group's lanes share its history blocks
      double (*u)[kGroupSize] = history.rows(depth(G));
      get_group_history(G, u);
      for (std::size_t i = G * kGroupSize; i < std::min(count.size(), (G + 1) * kGroupSize); ++i) {
        const auto listed = static_cast<std::uint32_t>(count[i]);
        from.assign(listed, listed);
        for (std::uint32_t k = 0; k < listed; ++k)  // a few slots: a scan each
          for (std::uint32_t m = 0; m < listed; ++m)
            if (neighbour[slot(i, m)] == order[first[i] + k]) from[k] = m;
        if (std::count(from.begin(), from.end(), listed) != 0) bad = true;
        if (bad) continue;
        permute_slots(i, from.data(), u);
      }
      put_group_history(G, u, me);
    }
    if (bad) {
#pragma omp atomic write
      mismatch = true;
    }
  }
  history_blocks.settle();
  if (mismatch) throw std::invalid_argument("NeighbourList::restore_order: another list's order");
  compact_history();  // as reorder() leaves it
  forget_clearances();
  reordered_ = true;
}

}  // namespace plugflow

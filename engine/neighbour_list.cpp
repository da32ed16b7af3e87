#include "engine/neighbour_list.hpp"
#include "engine/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace plugflow {

namespace {
int clamp_index(double t, int n) {
  const int k = static_cast<int>(std::floor(t));
  return std::clamp(k, 0, n - 1);
}
constexpr int kMaxCells = 1 << 24;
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
  std::vector<std::uint32_t> cell_of_grain(n);
  for (std::size_t i = 0; i < n; ++i) {
    cell_of_grain[i] = static_cast<std::uint32_t>(cell_of(grains.x[i], grains.y[i], grains.z[i]));
    ++cell_start[cell_of_grain[i] + 1];
  }
  std::partial_sum(cell_start.begin(), cell_start.end(), cell_start.begin());
  grain_of_slot.resize(n);
  std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
  for (std::size_t i = 0; i < n; ++i) grain_of_slot[fill[cell_of_grain[i]]++] = static_cast<std::uint32_t>(i);
}

int CellGrid::cell_of(double x, double y, double z) const {
  const int cx = clamp_index(x / size_x, nx);
  const int cy = clamp_index(y / size_y, ny);
  const int cz = clamp_index((z - z_min) / size_z, nz);
  return (cz * ny + cy) * nx + cx;
}

int CellGrid::neighbour_cells(int cx, int cy, int cz, int out[27]) const {
  int count = 0;
  for (int dz = -1; dz <= 1; ++dz) {
    const int z = cz + dz;
    if (z < 0 || z >= nz) continue;
    for (int dy = -1; dy <= 1; ++dy) {
      const int y = (cy + dy + ny) % ny;
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = (cx + dx + nx) % nx;
        const int c = (z * ny + y) * nx + x;
        if (std::find(out, out + count, c) == out + count) out[count++] = c;
      }
    }
  }
  return count;
}

void NeighbourList::build(const GrainStore& grains, const Box& box, double reach, double skin,
                          const ContactTable& history) {
  const std::size_t n = grains.size();
  const double max_radius = n ? *std::max_element(grains.radius.begin(), grains.radius.end()) : 0.5;
  CellGrid grid;
  grid.build(grains, box, 2.0 * max_radius + reach + skin);

  auto for_each_candidate = [&](std::size_t i, auto&& visit) {
    const double xi = grains.x[i], yi = grains.y[i], zi = grains.z[i];
    const int c = grid.cell_of(xi, yi, zi);
    const int cx = c % grid.nx, cy = (c / grid.nx) % grid.ny, cz = c / (grid.nx * grid.ny);
    int cells[27];
    const int ncells = grid.neighbour_cells(cx, cy, cz, cells);
    for (int k = 0; k < ncells; ++k) {
      for (std::uint32_t s = grid.cell_start[cells[k]]; s < grid.cell_start[cells[k] + 1]; ++s) {
        const std::uint32_t j = grid.grain_of_slot[s];
        if (j == i) continue;
        const double dx = box.image_x(xi - grains.x[j]);
        const double dy = box.image_y(yi - grains.y[j]);
        const double dz = zi - grains.z[j];
        const double range = grains.radius[i] + grains.radius[j] + reach + skin;
        if (dx * dx + dy * dy + dz * dz < range * range) visit(j);
      }
    }
  };

  // Count, scan, fill the full view; then number the pairs by owner.
  offset.assign(n + 1, 0);
#pragma omp parallel for schedule(dynamic, 256) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    if (grains.frozen[i]) continue;
    std::size_t count = 0;
    for_each_candidate(i, [&](std::uint32_t) { ++count; });
    offset[i + 1] = count;
  }
  std::partial_sum(offset.begin(), offset.end(), offset.begin());
  const std::size_t slots = offset[n];
  neighbour.resize(slots);
  slot_pair.resize(slots);
  // owns(i, j): i evaluates the pair (the smaller store index, or the mobile
  // one of a mobile-frozen pair), so that a sweep in store order meets every
  // pair of a grain by the time it reaches the grain. The arithmetic of a
  // pair is oriented by id (a = smaller id) whoever owns it.
  auto owns = [&](std::size_t i, std::uint32_t j) { return grains.frozen[j] || i < j; };
  pair_offset.assign(n + 1, 0);
#pragma omp parallel for schedule(dynamic, 256) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    if (grains.frozen[i]) continue;
    std::size_t s = offset[i];
    for_each_candidate(i, [&](std::uint32_t j) { neighbour[s++] = j; });
    std::sort(neighbour.begin() + static_cast<std::ptrdiff_t>(offset[i]),
              neighbour.begin() + static_cast<std::ptrdiff_t>(offset[i + 1]),
              [&](std::uint32_t a, std::uint32_t b) { return grains.id[a] < grains.id[b]; });
    std::size_t owned = 0;
    for (s = offset[i]; s < offset[i + 1]; ++s) owned += owns(i, neighbour[s]) ? 1 : 0;
    pair_offset[i + 1] = owned;
  }
  std::partial_sum(pair_offset.begin(), pair_offset.end(), pair_offset.begin());
  const std::size_t pairs = pair_offset[n];
  pair_a.resize(pairs);
  pair_b.resize(pairs);
  pair_meff.resize(pairs);
  ux.assign(pairs, 0.0);
  uy.assign(pairs, 0.0);
  uz.assign(pairs, 0.0);
  begin_step.assign(pairs, -1);
  begin_height.assign(pairs, 0.0);
  forces.resize(pairs);

  // Owned slots first: they number the pairs and bring back their history.
#pragma omp parallel for schedule(dynamic, 256) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    std::size_t p = pair_offset[i];
    for (std::size_t s = offset[i]; s < offset[i + 1]; ++s) {
      const std::uint32_t j = neighbour[s];
      if (!owns(i, j)) continue;
      const std::int64_t id_i = grains.id[i], id_j = grains.id[j];
      slot_pair[s] = static_cast<std::uint32_t>(p) | (id_i < id_j ? 0u : kSlotIsB);
      pair_a[p] = id_i < id_j ? static_cast<std::uint32_t>(i) : j;
      pair_b[p] = id_i < id_j ? j : static_cast<std::uint32_t>(i);
      const double mi = grains.mass[i], mj = grains.mass[j];
      pair_meff[p] = grains.frozen[j] ? mi : mi * mj / (mi + mj);
      if (const ContactRecord* rec = history.find(std::min(id_i, id_j), std::max(id_i, id_j))) {
        ux[p] = rec->ux;
        uy[p] = rec->uy;
        uz[p] = rec->uz;
        begin_step[p] = rec->begin_step;
        begin_height[p] = rec->begin_height;
      }
      ++p;
    }
  }
  // The other slots take the pair from the owner's slot that names them.
#pragma omp parallel for schedule(dynamic, 256) if (n > parallel_threshold())
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t s = offset[i]; s < offset[i + 1]; ++s) {
      const std::uint32_t j = neighbour[s];
      if (owns(i, j)) continue;
      const auto first = neighbour.begin() + static_cast<std::ptrdiff_t>(offset[j]);
      const auto last = neighbour.begin() + static_cast<std::ptrdiff_t>(offset[j + 1]);
      const auto it = std::lower_bound(first, last, grains.id[i],
                                       [&](std::uint32_t k, std::int64_t id) { return grains.id[k] < id; });
      slot_pair[s] = (slot_pair[static_cast<std::size_t>(it - neighbour.begin())] & ~kSlotIsB) |
                     (grains.id[i] < grains.id[j] ? 0u : kSlotIsB);
    }
  }
  plan_sweep(grains, owns);
  min_radius_ = n > 0 ? *std::min_element(grains.radius.begin(), grains.radius.end()) : 0.0;
  uniform_radius_ = n > 0 && max_radius == min_radius_ ? min_radius_ : 0.0;
  ++builds_;
}

template <class Owns>
void NeighbourList::plan_sweep(const GrainStore& grains, Owns&& owns) {
  const std::size_t n = grains.size();
  const std::size_t blocks = (n + kSweepBlock - 1) / kSweepBlock;
  sweep.assign(blocks, SweepBlock{});
  for (std::size_t b = 0; b < blocks; ++b) {
    SweepBlock& blk = sweep[b];
    blk.first_owner = blk.partners_lo = blk.partners_hi = static_cast<std::uint32_t>(b);
    const std::size_t end = std::min(n, (b + 1) * kSweepBlock);
    for (std::size_t i = b * kSweepBlock; i < end; ++i) {
      blk.work += 1.0 + static_cast<double>(offset[i + 1] - offset[i]) +
                  2.0 * static_cast<double>(pair_offset[i + 1] - pair_offset[i]);
      for (std::size_t s = offset[i]; s < offset[i + 1]; ++s) {
        const std::uint32_t j = neighbour[s];
        const auto bj = static_cast<std::uint32_t>(j / kSweepBlock);
        if (owns(i, j)) {
          blk.partners_lo = std::min(blk.partners_lo, bj);
          blk.partners_hi = std::max(blk.partners_hi, bj);
        } else {
          blk.first_owner = std::min(blk.first_owner, bj);
        }
      }
    }
  }
  for (SweepBlock& blk : sweep) {
    blk.gather_lo = blk.first_owner;
    for (std::uint32_t k = blk.partners_lo; k <= blk.partners_hi; ++k)
      blk.gather_lo = std::min(blk.gather_lo, sweep[k].first_owner);
  }
}

void PairForces::resize(std::size_t pairs) {
  f_cohesion.clear();
  state.assign(pairs, 0);
  for (std::vector<double>* v :
       {&f_damp, &nx, &ny, &nz, &fx, &fy, &fz, &tx, &ty, &tz, &overlap})
    v->assign(pairs, 0.0);
}

ContactTable NeighbourList::extract_history(const GrainStore& grains) const {
  std::vector<ContactRecord> records;
  const std::size_t n = pair_offset.empty() ? 0 : pair_offset.size() - 1;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t p = pair_offset[i]; p < pair_offset[i + 1]; ++p) {
      if (begin_step[p] < 0) continue;
      const std::uint32_t j = pair_partner(i, p);
      ContactRecord r;
      r.id_a = std::min(grains.id[i], grains.id[j]);
      r.id_b = std::max(grains.id[i], grains.id[j]);
      r.ux = ux[p];
      r.uy = uy[p];
      r.uz = uz[p];
      r.begin_step = begin_step[p];
      r.begin_height = begin_height[p];
      records.push_back(r);
    }
  }
  return ContactTable(std::move(records));
}

std::vector<std::size_t> cell_sort_order(const GrainStore& grains, const Box& box, double cell_size) {
  CellGrid grid;
  grid.build(grains, box, cell_size);
  const std::size_t n = grains.size();
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t cell = static_cast<std::uint64_t>(grid.cell_of(grains.x[i], grains.y[i], grains.z[i]));
    key[i] = (grains.frozen[i] ? 0ULL : (1ULL << 40)) + cell;
  }
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return key[a] != key[b] ? key[a] < key[b] : grains.id[a] < grains.id[b];
  });
  return order;
}

}  // namespace plugflow

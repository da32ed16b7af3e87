// Cell list + Verlet list against an O(N^2) brute force, across periodic images.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <string>
#include <utility>

#include "engine/neighbour_list.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;

namespace {
using PairSet = std::set<std::pair<std::int64_t, std::int64_t>>;

PairSet brute_force(const GrainStore& g, const Box& box, double reach) {
  PairSet pairs;
  for (std::size_t i = 0; i < g.size(); ++i) {
    if (g.frozen[i]) continue;
    for (std::size_t j = 0; j < g.size(); ++j) {
      if (i == j) continue;
      const double dx = box.image_x(g.x[i] - g.x[j]), dy = box.image_y(g.y[i] - g.y[j]), dz = g.z[i] - g.z[j];
      const double range = g.radius[i] + g.radius[j] + reach;
      if (dx * dx + dy * dy + dz * dz < range * range) pairs.insert({g.id[i], g.id[j]});
    }
  }
  return pairs;
}

PairSet listed(const GrainStore& g, const NeighbourList& list) {
  PairSet pairs;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t k = 0; k < list.count[i]; ++k) pairs.insert({g.id[i], g.id[list.neighbour[list.slot(i, k)]]});
  return pairs;
}

double distance_sq(const GrainStore& g, const Box& box, std::size_t i, std::size_t j) {
  const double dx = box.image_x(g.x[i] - g.x[j]), dy = box.image_y(g.y[i] - g.y[j]), dz = g.z[i] - g.z[j];
  return dx * dx + dy * dy + dz * dz;
}

// Grain i lists partner a before b as the list orders them: the smaller gap
// r - (R_i + R_j) first (the list's own arithmetic), then the nearer, then
// the smaller id.
bool listed_in_order(const GrainStore& g, const Box& box, std::size_t i, std::size_t a, std::size_t b) {
  const double da = distance_sq(g, box, i, a), db = distance_sq(g, box, i, b);
  const double ga = std::sqrt(da) - (g.radius[i] + g.radius[a]), gb = std::sqrt(db) - (g.radius[i] + g.radius[b]);
  return ga < gb || (ga == gb && (da < db || (da == db && g.id[a] < g.id[b])));
}

GrainStore random_grains(std::size_t n, const Box& box, double height, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0, box.lx), uy(0, box.ly), uz(0, height), ur(0.4, 0.6);
  GrainStore g;
  for (std::size_t k = 0; k < n; ++k) g.add(static_cast<std::int64_t>(1000 + 7 * k), ux(rng), uy(rng), uz(rng), ur(rng), 1.0, k % 5 == 0);
  return g;
}
}  // namespace

TEST_CASE("neighbour list equals brute force, including periodic images and frozen grains") {
  for (const Box box : {Box{7.3, 4.1}, Box{2.5, 12.0}, Box{20.0, 20.0}}) {
    for (std::uint64_t seed : {1u, 2u, 3u}) {
      GrainStore g = random_grains(600, box, 8.0, seed);
      // Some grains sit on the periodic edges, one far above the rest.
      g.x[0] = 0.0;
      g.x[1] = std::nextafter(box.lx, 0.0);
      g.y[2] = 0.0;
      g.y[3] = std::nextafter(box.ly, 0.0);
      g.z[4] = 500.0;
      const double reach = 0.01 + 0.1;
      NeighbourList list;
      list.build(g, box, 0.01, 0.1, ContactTable{});
      const PairSet expected = brute_force(g, box, reach);
      const PairSet got = listed(g, list);
      CHECK(got.size() == expected.size());
      CHECK(got == expected);
      // Mobile pairs have a slot on each side, frozen partners one; the
      // representative is the smaller id or the mobile grain.
      std::map<std::pair<std::int64_t, std::int64_t>, int> slots_of_pair, speakers;
      for (std::size_t i = 0; i < g.size(); ++i) {
        if (g.frozen[i]) CHECK(list.count[i] == 0);
        for (std::size_t k = 0; k < list.count[i]; ++k) {
          const std::size_t s = list.slot(i, k);
          const std::uint32_t j = list.neighbour[s];
          const auto key = std::make_pair(std::min(g.id[i], g.id[j]), std::max(g.id[i], g.id[j]));
          ++slots_of_pair[key];
          const bool speaks = (list.flags[s] & NeighbourList::kSpeaks) != 0;
          CHECK(speaks == (g.frozen[j] || g.id[i] < g.id[j]));
          CHECK(((list.flags[s] & NeighbourList::kPartnerFrozen) != 0) == (g.frozen[j] != 0));
          CHECK((list.flags[s] & NeighbourList::kEngaged) == 0);
          if (speaks) ++speakers[key];
          // Smallest gap first (r - R_i - R_j), ties by distance, then id:
          // the radii here differ (0.4 to 0.6), so this is not nearest first.
          if (k > 0) CHECK(listed_in_order(g, box, i, list.neighbour[list.slot(i, k - 1)], j));
        }
      }
      for (const auto& [key, slots] : slots_of_pair) CHECK(speakers[key] == 1);
      // Groups are as deep as their deepest grain.
      for (std::size_t G = 0; G < list.groups(); ++G) {
        std::uint32_t deepest = 0;
        for (std::size_t i = G * kGroupSize; i < std::min(g.size(), (G + 1) * kGroupSize); ++i)
          deepest = std::max(deepest, list.count[i]);
        CHECK(list.depth(G) == deepest);
      }
      CHECK(list.padded_slot_count() == list.group_offset.back());
    }
  }
}

TEST_CASE("neighbour list: each grain's touching partners first whatever their sizes, after a build and a reorder") {
  // Radii 0.4 to 0.6: a small partner that touches can be farther (by
  // centre distance) than a large one that does not; the kernel's full
  // path goes as deep as a group's last touching slot, so touching slots
  // must lead (smallest gap first), where nearest first would mix them.
  const Box box{7.3, 4.1};
  GrainStore g = random_grains(600, box, 8.0, 5);
  NeighbourList list;
  list.build(g, box, 0.0, 0.3, ContactTable{});
  auto check = [&](const std::string& when) {
    INFO(when);
    std::size_t touching = 0, mixed = 0;  // mixed: grains whose farthest touching partner is farther than a partner apart
    for (std::size_t i = 0; i < g.size(); ++i) {
      bool apart_seen = false;
      double farthest_touching = 0.0, nearest_apart = 1e300;
      for (std::size_t k = 0; k < list.count[i]; ++k) {
        const std::uint32_t j = list.neighbour[list.slot(i, k)];
        const double r = std::sqrt(distance_sq(g, box, i, j));
        if (r < g.radius[i] + g.radius[j]) {
          ++touching;
          CHECK(!apart_seen);
          farthest_touching = std::max(farthest_touching, r);
        } else {
          apart_seen = true;
          nearest_apart = std::min(nearest_apart, r);
        }
      }
      mixed += farthest_touching > nearest_apart ? 1 : 0;
    }
    CHECK(touching > 500);
    CHECK(mixed > 20);  // grains whose lists nearest first would have mixed
  };
  check("after the build");
  for (std::size_t i = 0; i < g.size(); ++i) {  // within skin / 2: the list still holds every pair in reach
    if (g.frozen[i]) continue;
    g.x[i] += 0.1 * std::sin(1.7 * static_cast<double>(i));
    g.z[i] += 0.1 * std::cos(2.3 * static_cast<double>(i));
  }
  list.reorder(g, box);
  check("after a reorder");
}

TEST_CASE("neighbour list: on a lattice (many partners at one gap) ties go by distance, then id") {
  // A simple cubic lattice of spacing 1 and diameter 1 in a periodic 6 x 6
  // box: every grain has 6 partners at gap 0, 12 at sqrt(2) - 1, 8 at
  // sqrt(3) - 1 within the skin: the rank sort gives up on ties and the
  // exact order is the fallback's.
  const Box box{6.0, 6.0};
  GrainStore g;
  std::int64_t id = 500;
  for (int z = 0; z < 4; ++z)
    for (int y = 0; y < 6; ++y)
      for (int x = 0; x < 6; ++x) g.add(id--, x + 0.5, y + 0.5, z + 0.5, 0.5, 1.0, false);  // ids fall with the index
  NeighbourList list;
  list.build(g, box, 0.0, 0.8, ContactTable{});
  std::size_t ties = 0;
  for (std::size_t i = 0; i < g.size(); ++i) {
    CHECK(list.count[i] >= 10);
    for (std::size_t k = 1; k < list.count[i]; ++k) {
      const std::uint32_t prev = list.neighbour[list.slot(i, k - 1)], j = list.neighbour[list.slot(i, k)];
      CHECK(listed_in_order(g, box, i, prev, j));
      ties += distance_sq(g, box, i, prev) == distance_sq(g, box, i, j) ? 1 : 0;
    }
  }
  CHECK(ties > g.size());  // the ties were there to break
}

TEST_CASE("neighbour list keeps contact history across a rebuild and a re-sort") {
  const Box box{6.0, 6.0};
  GrainStore g = random_grains(300, box, 5.0, 9);
  NeighbourList list;
  list.build(g, box, 0.0, 0.1, ContactTable{});
  // Mark every listed pair as a contact with a history derived from the ids,
  // each slot's u oriented from its own grain, the begin on the representative.
  auto expected_u = [&](std::int64_t id_i, std::int64_t id_j) {
    const double sign = id_i < id_j ? 1.0 : -1.0;
    return std::array<double, 3>{sign * static_cast<double>(std::min(id_i, id_j)),
                                 sign * static_cast<double>(std::max(id_i, id_j)), sign * 0.5};
  };
  std::size_t pairs = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t k = 0; k < list.count[i]; ++k) {
      const std::size_t s = list.slot(i, k);
      const std::uint32_t j = list.neighbour[s];
      const auto u = expected_u(g.id[i], g.id[j]);
      list.set_history(s, u[0], u[1], u[2]);
      if (list.flags[s] & NeighbourList::kSpeaks) {
        list.begin_step[s] = g.id[i] + g.id[j];
        list.flags[s] |= NeighbourList::kEngaged;
        ++pairs;
      }
    }
  const ContactTable history = list.extract_history(g);
  CHECK(history.records().size() == pairs);
  std::vector<std::size_t> order(g.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = (k * 37) % order.size();  // 37 coprime to 300
  g.permute(order);
  NeighbourList rebuilt;
  rebuilt.build(g, box, 0.0, 0.1, history);
  std::size_t carried = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t k = 0; k < rebuilt.count[i]; ++k) {
      const std::size_t s = rebuilt.slot(i, k);
      const std::uint32_t j = rebuilt.neighbour[s];
      const auto u = expected_u(g.id[i], g.id[j]);
      CHECK(rebuilt.history_of(s) == u);
      const bool speaks = (rebuilt.flags[s] & NeighbourList::kSpeaks) != 0;
      CHECK(((rebuilt.flags[s] & NeighbourList::kEngaged) != 0) == speaks);
      if (speaks) CHECK(rebuilt.begin_step[s] == g.id[i] + g.id[j]);
      ++carried;
    }
  CHECK(carried == list.slot_count());
  CHECK(rebuilt.slot_count() == list.slot_count());
}

TEST_CASE("store order: frozen grains first, then thin slices by height, each by cell, ties by id") {
  // 3000 grains in a 12 x 12 x 12 box: the grid's cells are about 1.3 tall,
  // so the grid's own order (a layer of cells at a time) puts grains up to
  // 1.3 apart in height out of order within a layer; the store's slices
  // are 1/32 of a cell.
  const Box box{12.0, 12.0};
  GrainStore g = random_grains(3000, box, 12.0, 4);
  const double cell = 2.0 * 0.6 + 0.0 + 0.1;
  const std::vector<std::size_t> order = cell_sort_order(g, box, cell);
  std::vector<bool> seen(g.size(), false);
  for (std::size_t k : order) seen.at(k) = true;
  CHECK(std::count(seen.begin(), seen.end(), true) == static_cast<long>(g.size()));  // a permutation
  CellGrid grid;
  grid.build(g, box, cell);
  const double slice = grid.size_z / static_cast<double>(kSortSlicesPerCell);
  std::size_t frozen = 0;
  while (frozen < order.size() && g.frozen[order[frozen]]) ++frozen;
  CHECK(frozen == static_cast<std::size_t>(std::count(g.frozen.begin(), g.frozen.end(), true)));
  double highest = -1e300, most_out_of_order = 0.0;
  for (std::size_t k = frozen; k < order.size(); ++k) {
    const std::size_t i = order[k];
    REQUIRE(!g.frozen[i]);
    most_out_of_order = std::max(most_out_of_order, highest - g.z[i]);
    highest = std::max(highest, g.z[i]);
  }
  // Within a slice the order is by cell, so a grain may lie below the
  // highest before it by less than a slice, never more (and the slices are
  // thin: the grid's cells would allow a whole cell).
  CHECK(most_out_of_order < slice);
  CHECK(most_out_of_order < grid.size_z / 8.0);
  CHECK(most_out_of_order > 0.0);  // (and it does: not a plain sort by height)
  // Ties (the same slice and cell) go by id.
  auto key = [&](std::size_t i) {
    const int c = grid.cell_of(g.x[i], g.y[i], g.z[i]);
    return std::make_pair(static_cast<long>((g.z[i] - grid.z_min) / slice), c % (grid.nx * grid.ny));
  };
  for (std::size_t k = frozen + 1; k < order.size(); ++k)
    if (key(order[k - 1]) == key(order[k])) CHECK(g.id[order[k - 1]] < g.id[order[k]]);
}

TEST_CASE("lane balance: the windows hold a layer about 0.6 diameters thick across the base") {
  // Unit grains at rest on a base of lx x ly: a layer 0.6 d thick at volume
  // fraction 0.6 holds 0.6 * 0.6 * lx * ly / (pi / 6) = 0.6875 lx ly grains;
  // the window is the power of two nearest it (in log), from 32 to 256.
  auto window = [](double lx, double ly, double radius) {
    GrainStore g;
    for (int k = 0; k < 40; ++k) g.add(k + 1, 0.1 * k, 0.0, 1.0 + k, radius, 1.0, false);
    g.add(99, 0.0, 0.0, 0.0, 5.0, 1.0, true);  // a frozen grain's size does not count
    return NeighbourList::balance_window(g, Box{lx, ly});
  };
  CHECK(window(10.0, 10.0, 0.5) == 64);    // the demo's base: 68.75 grains a layer
  CHECK(window(20.0, 10.0, 0.5) == 128);   // 137.5
  CHECK(window(40.0, 10.0, 0.5) == 256);   // 275: the benches' chutes, as before
  CHECK(window(40.0, 30.0, 0.5) == 256);   // the slab: at most 256
  CHECK(window(3.0, 3.0, 0.5) == 32);      // 6.2: at least 32
  CHECK(window(10.0, 10.0, 0.25) == 256);  // half the diameter: 4 times the grains a layer
  CHECK(window(8.0, 8.0, 0.5) == 32);      // 44: nearer 32 than 64 (45.25 is the midpoint)
  CHECK(window(8.2, 8.2, 0.5) == 64);      // 46.2
}

TEST_CASE("lane balance: a permutation within windows, most touching neighbours first, shallower groups") {
  // A dense random packing (overlapping grains): touching counts vary a lot.
  const Box box{12.0, 12.0};
  GrainStore g = random_grains(3000, box, 12.0, 4);
  const double reach = 0.0, skin = 0.1;
  g.permute(cell_sort_order(g, box, 2.0 * 0.6 + reach + skin));
  auto touching = [&](std::size_t i) {
    std::size_t t = 0;
    for (std::size_t j = 0; j < g.size(); ++j) {
      if (j == i || g.frozen[i]) continue;
      const double radsum = g.radius[i] + g.radius[j];
      t += distance_sq(g, box, i, j) < radsum * radsum ? 1 : 0;
    }
    return t;
  };
  // The depth of the contact arithmetic: per group, its largest touching count.
  auto contact_depth = [&]() {
    std::vector<std::size_t> t(g.size());
    for (std::size_t i = 0; i < g.size(); ++i) t[i] = touching(i);
    std::size_t depth = 0;
    for (std::size_t G = 0; G * kGroupSize < g.size(); ++G)
      depth += *std::max_element(t.begin() + G * kGroupSize, t.begin() + std::min(g.size(), (G + 1) * kGroupSize));
    return std::make_pair(depth, t);
  };
  const auto [before, unused] = contact_depth();
  std::map<std::int64_t, std::size_t> index_before;
  for (std::size_t i = 0; i < g.size(); ++i) index_before[g.id[i]] = i;
  NeighbourList list;
  list.build_balanced(g, box, reach, skin, ContactTable{});
  const std::size_t window = NeighbourList::balance_window(g, box);
  std::set<std::int64_t> ids;
  for (std::size_t k = 0; k < g.size(); ++k) {
    ids.insert(g.id[k]);
    CHECK(index_before.at(g.id[k]) / window == k / window);
  }
  CHECK(ids.size() == g.size());
  const auto [after, t] = contact_depth();
  for (std::size_t k = 1; k < g.size(); ++k)
    if (k % window != 0) CHECK(t[k - 1] >= t[k]);
  MESSAGE("summed group contact depth: " << before << " before, " << after << " after");
  CHECK(after < 0.9 * before);
  // The list is the list of the permuted store.
  CHECK(listed(g, list) == brute_force(g, box, reach + skin));
}

TEST_CASE("list builds: grains numbered far apart run bitwise as grains numbered 1 .. N (the two indexes by id)") {
  // The build takes the history from the records through an index of the
  // grains by id: an array over the ids where they are dense, the grains
  // sorted by id where they are not; the ids' order is the same, so the
  // runs must be too, rebuild after rebuild.
  Simulation dense = plugflow::testing::falling_pile(400);
  Simulation sparse = dense;
  for (std::int64_t& id : sparse.grains.id) id = 7 + 1000003 * id;
  dense.setup();
  sparse.setup();
  while (dense.time() < 3.0) {
    dense.advance();
    sparse.advance();
  }
  REQUIRE(dense.list.builds() >= 3);
  REQUIRE(dense.list.held_count() > 50);  // the pile has landed: contacts carried through the builds
  CHECK(sparse.list.builds() == dense.list.builds());
  CHECK(sparse.grains.x == dense.grains.x);
  CHECK(sparse.grains.vz == dense.grains.vz);
  CHECK(sparse.grains.wx == dense.grains.wx);
  auto histories = [](const NeighbourList& l) {
    std::vector<std::array<double, 3>> u;
    for (std::size_t s = 0; s < l.padded_slot_count(); ++s) u.push_back(l.history_of(s));
    return u;
  };
  CHECK(histories(sparse.list) == histories(dense.list));
  CHECK(sparse.list.flags == dense.list.flags);
}

TEST_CASE("neighbour list: each block's partner blocks and the front of the records window up to it") {
  // The fused step's travel bound reads the partner blocks, and its
  // prefetch the window's front (force_loop.cpp, WindowPrefetch): each
  // against a walk over every grain's slots.
  const Box box{9.0, 6.0};
  GrainStore g = random_grains(2100, box, 30.0, 7);  // 9 blocks of 256 grains, the last one part full
  const std::vector<std::size_t> order = cell_sort_order(g, box, 1.2);
  g.permute(order);
  NeighbourList list;
  list.build(g, box, 0.01, 0.1, ContactTable{});
  list.find_partner_blocks();
  const std::size_t block_grains = NeighbourList::kBlockGroups * kGroupSize;
  REQUIRE(list.blocks() == 9);
  REQUIRE(list.window_front.size() == list.blocks());
  std::uint32_t front = 0;
  bool window_ahead = false;  // some front reaches past its own block (else the check says little)
  for (std::size_t b = 0; b < list.blocks(); ++b) {
    std::set<std::uint32_t> expected;
    for (std::size_t i = b * block_grains; i < std::min(g.size(), (b + 1) * block_grains); ++i)
      for (std::size_t k = 0; k < list.count[i]; ++k) {
        const std::uint32_t j = list.neighbour[list.slot(i, k)];
        expected.insert(static_cast<std::uint32_t>(j / block_grains));
        front = std::max(front, j + 1);
      }
    const std::set<std::uint32_t> got(list.partner_blocks.begin() + list.partner_blocks_begin[b],
                                      list.partner_blocks.begin() + list.partner_blocks_begin[b + 1]);
    CHECK(got == expected);
    CHECK(list.window_front[b] == front);
    if (front > (b + 1) * block_grains) window_ahead = true;
  }
  CHECK(window_ahead);
  // A build forgets them (the kernel finds them again once a build).
  list.build(g, box, 0.01, 0.1, ContactTable{});
  CHECK(list.window_front.empty());
  CHECK(list.partner_blocks_begin.empty());
}

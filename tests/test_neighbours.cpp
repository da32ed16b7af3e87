// Cell list + Verlet list against an O(N^2) brute force, across periodic images.
#include <doctest/doctest.h>

#include <algorithm>
#include <random>
#include <set>
#include <utility>

#include "engine/neighbour_list.hpp"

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
    for (std::size_t s = list.offset[i]; s < list.offset[i + 1]; ++s) pairs.insert({g.id[i], g.id[list.neighbour[s]]});
  return pairs;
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
      // Each pair once, owned by the smaller id or the mobile grain, named by both its slots.
      std::size_t mobile_pairs = 0, frozen_pairs = 0;
      for (std::size_t i = 0; i < g.size(); ++i)
        for (std::size_t p = list.pair_offset[i]; p < list.pair_offset[i + 1]; ++p) {
          const std::uint32_t j = list.pair_partner(i, p);
          CHECK((g.frozen[j] || g.id[i] < g.id[j]));
          ++(g.frozen[j] ? frozen_pairs : mobile_pairs);
        }
      CHECK(2 * mobile_pairs + frozen_pairs == list.slot_count());
      for (std::size_t i = 0; i < g.size(); ++i)
        for (std::size_t s = list.offset[i]; s < list.offset[i + 1]; ++s) {
          const std::size_t p = list.pair_of_slot(s);
          const std::uint32_t j = list.neighbour[s];
          const bool owner = g.frozen[j] || g.id[i] < g.id[j];
          CHECK(list.pair_partner(owner ? i : j, p) == (owner ? j : static_cast<std::uint32_t>(i)));
          // a is the smaller id; the slot says which side the grain is on.
          CHECK(g.id[list.pair_a[p]] < g.id[list.pair_b[p]]);
          CHECK(((list.slot_pair[s] & NeighbourList::kSlotIsB) != 0) == (g.id[i] > g.id[j]));
        }
      // Frozen grains list nothing; each list is sorted by neighbour id.
      for (std::size_t i = 0; i < g.size(); ++i) {
        if (g.frozen[i]) CHECK(list.offset[i + 1] == list.offset[i]);
        for (std::size_t s = list.offset[i] + 1; s < list.offset[i + 1]; ++s)
          CHECK(g.id[list.neighbour[s - 1]] < g.id[list.neighbour[s]]);
      }
    }
  }
}

TEST_CASE("neighbour list keeps contact history across a rebuild and a re-sort") {
  const Box box{6.0, 6.0};
  GrainStore g = random_grains(300, box, 5.0, 9);
  NeighbourList list;
  list.build(g, box, 0.0, 0.1, ContactTable{});
  // Mark every listed pair as a contact with a history derived from the ids.
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t p = list.pair_offset[i]; p < list.pair_offset[i + 1]; ++p) {
      const auto a = std::min(g.id[i], g.id[list.pair_partner(i, p)]), b = std::max(g.id[i], g.id[list.pair_partner(i, p)]);
      list.ux[p] = static_cast<double>(a);
      list.uy[p] = static_cast<double>(b);
      list.uz[p] = 0.5;
      list.begin_step[p] = a + b;
    }
  const ContactTable history = list.extract_history(g);
  std::vector<std::size_t> order(g.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = (k * 37) % order.size();  // 37 coprime to 300
  g.permute(order);
  NeighbourList rebuilt;
  rebuilt.build(g, box, 0.0, 0.1, history);
  std::size_t carried = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t s = rebuilt.offset[i]; s < rebuilt.offset[i + 1]; ++s) {
      const auto a = std::min(g.id[i], g.id[rebuilt.neighbour[s]]), b = std::max(g.id[i], g.id[rebuilt.neighbour[s]]);
      const std::size_t p = rebuilt.pair_of_slot(s);  // both slots of a pair name the same pair
      CHECK(rebuilt.ux[p] == static_cast<double>(a));
      CHECK(rebuilt.uy[p] == static_cast<double>(b));
      CHECK(rebuilt.begin_step[p] == a + b);
      ++carried;
    }
  CHECK(carried == list.slot_count());
  CHECK(rebuilt.pair_count() == list.pair_count());
}

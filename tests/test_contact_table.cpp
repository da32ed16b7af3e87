// The contact table (engine/contact_history.hpp) finds every record of a
// grain, whether the ids are dense or far apart.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <set>
#include <utility>

#include "engine/contact_history.hpp"

using namespace plugflow;

namespace {
// Records of pairs (a, b), a < b, for a random set of pairs over `grains`
// ids first + spacing * k; u tells which pair a record is.
ContactRecords random_records(std::int64_t first, std::int64_t spacing, int grains, unsigned seed,
                              std::set<std::pair<std::int64_t, std::int64_t>>& pairs) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> pick(0, grains - 1);
  ContactRecords out;
  while (pairs.size() < static_cast<std::size_t>(2 * grains)) {
    int a = pick(rng), b = pick(rng);
    if (a == b) continue;
    if (a > b) std::swap(a, b);
    const std::int64_t ia = first + spacing * a, ib = first + spacing * b;
    if (!pairs.insert({ia, ib}).second) continue;
    ContactRecord r;
    r.id_a = ia;
    r.id_b = ib;
    r.ux = static_cast<double>(ia);
    r.uy = static_cast<double>(ib);
    out.push_back(r);
  }
  return out;
}

void check_every_lookup(std::int64_t first, std::int64_t spacing, int grains) {
  std::set<std::pair<std::int64_t, std::int64_t>> pairs;
  const ContactTable table(random_records(first, spacing, grains, 11, pairs));
  REQUIRE(table.records().size() == pairs.size());
  std::size_t found = 0;
  for (int k = -1; k <= grains; ++k) {
    const std::int64_t id = first + spacing * k;
    const auto [lo, hi] = table.range_of(id);
    std::set<std::int64_t> partners;
    for (std::size_t r = lo; r < hi; ++r) {
      CHECK(table.records()[r].id_a == id);
      CHECK(table.records()[r].ux == static_cast<double>(id));  // the record travelled whole
      CHECK(table.records()[r].uy == static_cast<double>(table.records()[r].id_b));
      partners.insert(table.records()[r].id_b);
    }
    std::set<std::int64_t> expected;
    for (const auto& [a, b] : pairs)
      if (a == id) expected.insert(b);
    CHECK(partners == expected);
    found += hi - lo;
  }
  CHECK(found == pairs.size());
  CHECK(table.range_of(first - 1000 * spacing - 7).first == table.range_of(first - 1000 * spacing - 7).second);
  CHECK(table.range_of(first + 1000 * spacing + 7).first == table.range_of(first + 1000 * spacing + 7).second);
}
}  // namespace

TEST_CASE("contact table: dense ids give every record of each grain, and none of others") {
  check_every_lookup(1, 1, 500);
  check_every_lookup(-40, 2, 300);  // gaps and negative ids, still dense
}

TEST_CASE("contact table: ids far apart give every record of each grain, and none of others") {
  check_every_lookup(5, 1000003, 400);
}

TEST_CASE("contact table: an empty table finds nothing") {
  const ContactTable empty;
  const auto [lo, hi] = empty.range_of(3);
  CHECK(lo == hi);
}

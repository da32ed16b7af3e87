#include "engine/contact_history.hpp"

#include <algorithm>
#include <tuple>

namespace plugflow {

namespace {
bool key_less(const ContactRecord& l, const ContactRecord& r) {
  return std::tie(l.id_a, l.id_b) < std::tie(r.id_a, r.id_b);
}
struct IdALess {
  bool operator()(const ContactRecord& r, std::int64_t id) const { return r.id_a < id; }
  bool operator()(std::int64_t id, const ContactRecord& r) const { return id < r.id_a; }
};
}  // namespace

ContactTable::ContactTable(std::vector<ContactRecord> records) : records_(std::move(records)) {
  std::sort(records_.begin(), records_.end(), key_less);
}

std::pair<std::size_t, std::size_t> ContactTable::range_of(std::int64_t id_a) const {
  const auto [lo, hi] = std::equal_range(records_.begin(), records_.end(), id_a, IdALess{});
  return {static_cast<std::size_t>(lo - records_.begin()), static_cast<std::size_t>(hi - records_.begin())};
}

}  // namespace plugflow

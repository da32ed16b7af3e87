#include "engine/contact_history.hpp"

#include <algorithm>
#include <tuple>

#if defined(_OPENMP)
#include <parallel/algorithm>
#endif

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

ContactTable::ContactTable(ContactRecords records) : records_(std::move(records)) {
  // The keys are unique, so any sort gives the same table; libstdc++'s
  // parallel one (with OpenMP) takes a list build's share of it off the
  // serial path.
#if defined(_OPENMP)
  __gnu_parallel::sort(records_.begin(), records_.end(), key_less);
#else
  std::sort(records_.begin(), records_.end(), key_less);
#endif
}

std::pair<std::size_t, std::size_t> ContactTable::range_of(std::int64_t id_a) const {
  const auto [lo, hi] = std::equal_range(records_.begin(), records_.end(), id_a, IdALess{});
  return {static_cast<std::size_t>(lo - records_.begin()), static_cast<std::size_t>(hi - records_.begin())};
}

}  // namespace plugflow

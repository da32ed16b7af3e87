#include "engine/contact_history.hpp"

#include <algorithm>
#include <stdexcept>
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
  // parallel one (with OpenMP) takes its share off the serial path. Its
  // balanced quicksort sorts in place: the default multiway mergesort
  // copies the whole table (56 B per contact), and is no faster (1.35
  // against 1.40 ms for 30000 records on 2 threads, 9.9 against 10.1 ms
  // for 180000).
#if defined(_OPENMP)
  __gnu_parallel::sort(records_.begin(), records_.end(), key_less, __gnu_parallel::balanced_quicksort_tag());
#else
  std::sort(records_.begin(), records_.end(), key_less);
#endif
}

std::pair<std::size_t, std::size_t> ContactTable::range_of(std::int64_t id_a) const {
  if (!ordered_) throw std::logic_error("ContactTable::range_of: the table was made unordered");
  const auto [lo, hi] = std::equal_range(records_.begin(), records_.end(), id_a, IdALess{});
  return {static_cast<std::size_t>(lo - records_.begin()), static_cast<std::size_t>(hi - records_.begin())};
}

}  // namespace plugflow

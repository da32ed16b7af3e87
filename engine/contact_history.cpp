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
  if (records_.empty()) return;
  const auto [lo, hi] = std::minmax_element(records_.begin(), records_.end(),
                                            [](const ContactRecord& l, const ContactRecord& r) { return l.id_a < r.id_a; });
  const std::int64_t first = lo->id_a, span = hi->id_a - first + 1;
  // Ids as files and scenes number grains (1 .. N, give or take): the
  // records go into buckets by id_a, in place, and a lookup is an index
  // (a list rebuild: 0.3 ms for 28000 records where the sort took 1.9 and
  // the binary searches 1.4, bench/README "List build").
  if (span <= 4 * static_cast<std::int64_t>(records_.size()) + 1024) {
    first_id_ = first;
    start_.assign(static_cast<std::size_t>(span) + 1, 0);
    for (const ContactRecord& r : records_) ++start_[static_cast<std::size_t>(r.id_a - first) + 1];
    for (std::size_t k = 1; k < start_.size(); ++k) start_[k] += start_[k - 1];
    // Each record swapped straight into its bucket (the order within a
    // bucket, which no lookup depends on, is whatever this leaves).
    std::vector<std::uint32_t> next(start_.begin(), start_.end() - 1);
    for (std::size_t b = 0; b + 1 < start_.size(); ++b)
      while (next[b] < start_[b + 1]) {
        const auto home = static_cast<std::size_t>(records_[next[b]].id_a - first);
        if (home == b) ++next[b];
        else std::swap(records_[next[b]], records_[next[home]++]);
      }
    return;
  }
  // Otherwise sorted. The keys are unique, so any sort gives the same
  // table; libstdc++'s parallel one (with OpenMP) takes a list build's share
  // of it off the serial path. Its balanced quicksort sorts in place: the
  // default multiway mergesort copies the whole table (56 B per contact, at
  // the peak of a list rebuild), and is no faster (1.35 against 1.40 ms for
  // 30000 records on 2 threads, 9.9 against 10.1 ms for 180000).
#if defined(_OPENMP)
  __gnu_parallel::sort(records_.begin(), records_.end(), key_less, __gnu_parallel::balanced_quicksort_tag());
#else
  std::sort(records_.begin(), records_.end(), key_less);
#endif
}

std::pair<std::size_t, std::size_t> ContactTable::range_of(std::int64_t id_a) const {
  if (!ordered_) throw std::logic_error("ContactTable::range_of: the table was made unordered");
  if (!start_.empty()) {
    if (id_a < first_id_ || id_a - first_id_ + 1 >= static_cast<std::int64_t>(start_.size())) return {0, 0};
    const auto b = static_cast<std::size_t>(id_a - first_id_);
    return {start_[b], start_[b + 1]};
  }
  const auto [lo, hi] = std::equal_range(records_.begin(), records_.end(), id_a, IdALess{});
  return {static_cast<std::size_t>(lo - records_.begin()), static_cast<std::size_t>(hi - records_.begin())};
}

}  // namespace plugflow

#include "engine/contact_history.hpp"

#include <algorithm>
#include <tuple>

namespace plugflow {

namespace {
bool key_less(const ContactRecord& l, const ContactRecord& r) {
  return std::tie(l.id_a, l.id_b) < std::tie(r.id_a, r.id_b);
}
}  // namespace

ContactTable::ContactTable(std::vector<ContactRecord> records) : records_(std::move(records)) {
  std::sort(records_.begin(), records_.end(), key_less);
}

const ContactRecord* ContactTable::find(std::int64_t id_a, std::int64_t id_b) const {
  ContactRecord probe;
  probe.id_a = id_a;
  probe.id_b = id_b;
  auto it = std::lower_bound(records_.begin(), records_.end(), probe, key_less);
  if (it == records_.end() || it->id_a != id_a || it->id_b != id_b) return nullptr;
  return &*it;
}

}  // namespace plugflow

#pragma once
// Tangential history belongs to a contact, keyed by the pair of grain ids,
// so that neighbour rebuilds, re-sorting and checkpoints cannot lose or
// misassign it. Inside the force loop it lives in neighbour-list slots (for
// streaming); between builds and in checkpoints it lives in this table.
#include <cstdint>
#include <utility>

#include "engine/aligned_vector.hpp"

namespace plugflow {

// One contact, oriented from the smaller id (a) to the larger (b).
struct ContactRecord {
  std::int64_t id_a = 0, id_b = 0;
  double ux = 0.0, uy = 0.0, uz = 0.0;  // tangential spring displacement u_ab, d
  std::int64_t begin_step = -1;         // step at which the contact began (-1: not tracked, a run without contact log)
  double begin_height = 0.0;            // height of the contact point when it began, d
};

// In the huge-page arena with the list it comes from: at a list rebuild
// the table takes the memory the kernel's buffers released
// (huge_pages::return_memory) instead of adding to the peak.
using ContactRecords = AlignedVector<ContactRecord>;

// The contacts of a list between two builds, or of a checkpoint: a list
// build goes through them all (NeighbourList::build finds each record's
// slots through an index of the grains by id), so their order does not
// matter and nothing sorts them.
class ContactTable {
 public:
  explicit ContactTable(ContactRecords records = {}) : records_(std::move(records)) {}
  const ContactRecords& records() const { return records_; }
  // For the list build that takes the table's values into its slots and
  // reuses its memory as it goes (NeighbourList::lay_out_and_fill).
  ContactRecords& records_to_consume() { return records_; }

 private:
  ContactRecords records_;
};

}  // namespace plugflow

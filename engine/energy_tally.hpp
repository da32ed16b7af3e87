#pragma once
// What one force evaluation adds to the energy budget (SPEC 3) and the
// instantaneous quantities it measures. Sums are taken in a fixed block
// order, so they do not depend on the thread count.
#include <algorithm>
#include <cstdint>

namespace plugflow {

struct EnergyTally {
  // Work done by each force part in this evaluation (trapezoid halves), m g d.
  double work_gravity = 0, work_normal_spring = 0, work_normal_damping = 0;
  double work_tangential = 0, work_cohesion = 0;
  // Half-interval of work already counted for the step ahead, and the
  // (dt^2/8m)|F|^2 term of the velocity-Verlet identity: of the state after
  // the evaluation, so 0 with ForceRequest::drift_next (nothing reads that
  // state before the next evaluation).
  double pending = 0, telescoping = 0;
  double max_overlap = 0;
  // Filled only on measuring evaluations.
  double energy_normal_spring = 0, energy_tangential_spring = 0, energy_cohesion = 0;
  std::int64_t contacts = 0;
  bool beyond_skin = false;  // with ForceRequest::drift_next: the drift took a grain beyond skin / 2
  double max_drift = 0;      // with ForceRequest::drift_next: the longest drift of a grain
  std::int64_t rows_skipped = 0;  // slot rows not looked at: nothing can touch there (NeighbourList::clear_until)
  // With ForceRequest::drift_next, against the list's FlowReference: the
  // largest |x - x_built - t V(z_built)| after the drift (t: the time since
  // the build) and the largest |drift - dt V(z_built)|.
  double max_shift_off = 0;
  double max_drift_off = 0;

  void add(const EnergyTally& o) {
    work_gravity += o.work_gravity;
    work_normal_spring += o.work_normal_spring;
    work_normal_damping += o.work_normal_damping;
    work_tangential += o.work_tangential;
    work_cohesion += o.work_cohesion;
    pending += o.pending;
    telescoping += o.telescoping;
    max_overlap = std::max(max_overlap, o.max_overlap);
    energy_normal_spring += o.energy_normal_spring;
    energy_tangential_spring += o.energy_tangential_spring;
    energy_cohesion += o.energy_cohesion;
    contacts += o.contacts;
    beyond_skin = beyond_skin || o.beyond_skin;
    max_drift = std::max(max_drift, o.max_drift);
    rows_skipped += o.rows_skipped;
    max_shift_off = std::max(max_shift_off, o.max_shift_off);
    max_drift_off = std::max(max_drift_off, o.max_drift_off);
  }
  double work_total() const {
    return work_gravity + work_normal_spring + work_normal_damping + work_tangential + work_cohesion;
  }
};

}  // namespace plugflow

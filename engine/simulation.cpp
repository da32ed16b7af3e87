#include "engine/simulation.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <utility>

#include "engine/huge_page_arena.hpp"
#include "engine/integrator.hpp"
#include "engine/parallel.hpp"
#include "engine/stability.hpp"

namespace plugflow {

void Simulation::gravity_vector(double out[3]) const {
  const double theta = current_angle_deg() * std::numbers::pi / 180.0;
  out[0] = settings.gravity_g * std::sin(theta);
  out[1] = 0.0;
  out[2] = -settings.gravity_g * std::cos(theta);
}

ForceRequest Simulation::request(bool advance_history, bool measure, std::vector<double>* virial) {
  ForceRequest r;
  r.dt = settings.dt;
  gravity_vector(r.gravity);
  r.step = step;
  r.advance_history = advance_history;
  r.measure = measure;
  r.virial = virial;
  r.ended = settings.log_contacts ? &ended_contacts : nullptr;
  r.cohesive_contacts = settings.cohesive_contacts;
  r.records = &records;  // else the kernel packs its own, which stay allocated beside these until a rebuild
  return r;
}

void Simulation::choose_skin(std::int64_t lived) {
  const SimulationSettings& s = settings;
  double skin = s.skin;
  if (lived < s.kShortList) skin *= s.kSkinStep;
  else if (lived > s.kLongList) skin /= s.kSkinStep;
  // Never so wide that a pair could meet twice across the periodic box
  // (the scene's minimum-image check: the list's cell, the largest
  // diameter plus the reach plus the skin, within half the box), nor below
  // the scene's skin.
  const double room = 0.5 * std::min(box.lx, box.ly) - NeighbourList::cell_size(grains, interaction_reach(), 0.0) - 1e-9;
  const double most = grains.size() >= records_in_place_from() ? s.kMaxSkinFactorLarge : s.kMaxSkinFactor;
  skin = std::min({skin, most * s.base_skin, room});
  settings.skin = std::max(skin, s.base_skin);
}

void Simulation::rebuild() {
  // A list that lived (not the first of a run) tells the next one's skin.
  if (settings.adapt_skin && list.flow.drifts > 0) choose_skin(list.flow.drifts);
  // Below the memory regime (the store that writes its records in place) a
  // build takes its transient tables in memory the last build freed, kept
  // resident: about 3 ms a build less on a 23000-grain chute, for a few MB
  // (bench/README.md, session 26). From there up it goes back at once.
  huge_pages::keep_freed(grains.size() < records_in_place_from());
  release_force_buffers();  // stale between steps; the history table takes their memory
  records.release();        // (the store is up to date: Simulation::advance wrote them back)
  const FlowReference previous_flow = list.flow.take_profile();  // A is fitted from it after the build
  {
    ContactTable history = list.extract_history(grains);
    const std::size_t n = grains.size();
#pragma omp parallel for schedule(static) if (n > parallel_threshold())
    for (std::size_t i = 0; i < n; ++i) {
      grains.image_x[i] += Box::wrap(grains.x[i], box.lx);
      grains.image_y[i] += Box::wrap(grains.y[i], box.ly);
    }
    list.track_begins = settings.log_contacts;
    if (settings.sort_every_builds > 0) {
      if (list.builds() % settings.sort_every_builds == 0)
        grains.permute(cell_sort_order(grains, box, NeighbourList::cell_size(grains, interaction_reach(), settings.skin)));
      list.build_balanced(grains, box, interaction_reach(), settings.skin, std::move(history));
    } else {
      list.build(grains, box, interaction_reach(), settings.skin, std::move(history));
    }
  }  // (the build freed the history table, 56 B per contact, once its values were in the slots)
  grains.x_built = grains.x;
  grains.y_built = grains.y;
  grains.z_built = grains.z;
  if (settings.list_follows_flow)  // layers as thick as the list's cells; A from the list before
    list.flow.fit(grains, list.flow.pair_reach, previous_flow,
                  FlowReference::since_build_v(previous_flow.drifts, settings.dt));
}

bool Simulation::list_expired(const DriftExtent& extent) {
  if (!extent.beyond_skin || !settings.list_follows_flow) return extent.beyond_skin;
  FlowReference& flow = list.flow;
  const double cv = FlowReference::since_build_v(flow.drifts, settings.dt);
  const double ca = FlowReference::since_build_a(flow.drifts, settings.dt);
  if (!(flow.spread(extent.max_shift_off, cv, ca) <= settings.skin))
    return true;
  // The list lives on; the grains have moved as far as the plain bound
  // allows: the list is put in order again (smallest gap first) now and
  // then every as many steps.
  if (flow.reorder_every == 0) flow.reorder_every = flow.next_reorder = flow.drifts;
  if (flow.drifts >= flow.next_reorder) {
    reorder_due_ = true;
    flow.next_reorder += flow.reorder_every;
  }
  return false;
}

void Simulation::setup() {
  grains.shrink_to_fit();
  rebuild();
  const EnergyTally tally = compute_forces(grains, list, box, params, request(false, true, nullptr));
  check_health(tally);
  budget = EnergyBudget{};
  budget.initial_kinetic = kinetic_energy(grains).total();
  budget.initial_telescoping = tally.telescoping;
  account(tally);
  last_measured = tally;
}

void Simulation::initial_virial(std::size_t first, std::size_t count, std::vector<double>& out) {
  if (step != 0 || ahead_ || records.store_behind)
    throw std::logic_error("Simulation::initial_virial: only before the first step");
  ForceRequest r = request(false, true, &out);
  r.virial_first = first;
  r.virial_grains = count;
  std::vector<ContactEnd> none;  // (no contact begins or ends again: the same state)
  if (r.ended) r.ended = &none;
  compute_forces(grains, list, box, params, r);
}

void Simulation::restore_list(ContactTable history, const FlowReference& flow,
                              const std::vector<std::uint32_t>& slot_order) {
  // The list is rebuilt around the positions of the last build, so it and the
  // rebuild schedule are exactly what the uninterrupted run had.
  AlignedVector<double> x = grains.x, y = grains.y, z = grains.z;
  grains.x = grains.x_built;
  grains.y = grains.y_built;
  grains.z = grains.z_built;
  const std::int64_t builds = list.builds();
  list.track_begins = settings.log_contacts;
  list.build(grains, box, interaction_reach(), settings.skin, std::move(history));
  list.set_builds(builds);
  list.restore_order(slot_order);
  const double pair_reach = list.flow.pair_reach;  // this build's: a format-2 checkpoint has none
  list.flow = flow;
  list.flow.pair_reach = pair_reach;
  list.flow.assign(grains);
  grains.x = std::move(x);
  grains.y = std::move(y);
  grains.z = std::move(z);
}

void Simulation::advance(bool measure, std::vector<double>* virial, bool drift_next) {
  // A measuring fused step holds the records and the store's x, v, w at
  // once: on a store whose records are written in place (the memory regime,
  // records_in_place_from) a row stays a plain step.
  if (measure && grains.size() >= records_in_place_from()) drift_next = false;
  const bool drift_pending = ahead_;  // the previous evaluation took this step's drift
  measured_ahead_ = false;
  const bool moved_far =
      ahead_ ? ahead_expired_ : list_expired(kick_and_drift(grains, list.flow, settings.dt, settings.skin));
  // The build reads the store, which the fused step left behind its
  // records; a reorder reads the records themselves (they stay current,
  // and the next fused step does not pack them again).
  if (moved_far) records.write_back_for_build(grains);
  ahead_ = false;
  ++step;
  if (moved_far) rebuild();
  else if (reorder_due_) list.reorder(grains, box, records.store_behind ? records.pos3.data() : nullptr);
  reorder_due_ = false;
  ForceRequest r = request(true, measure, virial);
  r.kick = true;
  r.drift_next = drift_next;
  r.skin = settings.skin;
  r.moved = moved_far || !drift_pending ? -1.0 : 0.0;  // kick_and_drift's motion is not counted
  const EnergyTally tally = compute_forces(grains, list, box, params, r);
  if (step % NeighbourList::kCompactEvery == 0) list.compact_history();
  ahead_ = drift_next;
  measured_ahead_ = drift_next && measure;  // the kernel left this step's x, v, w in the store for observe()
  ahead_expired_ = drift_next && list_expired({tally.beyond_skin, tally.max_shift_off});
  check_health(tally);
  account(tally);
  if (measure) last_measured = tally;
}

void Simulation::account(const EnergyTally& tally) {
  budget.work_gravity += tally.work_gravity;
  budget.work_normal_spring += tally.work_normal_spring;
  budget.work_normal_damping += tally.work_normal_damping;
  budget.work_tangential += tally.work_tangential;
  budget.work_cohesion += tally.work_cohesion;
  last_tally = tally;
}

double Simulation::named_stability_limit() const {
  return settings.named_stability_limit > 0.0 ? settings.named_stability_limit
                                              : collision_estimates(params, 1.0, settings.dt).stability_limit;
}

void Simulation::check_health(const EnergyTally& tally) const {
  const double min_diameter = grains.size() > 0 ? 2.0 * list.min_radius() : 1.0;
  // The works are non-finite whenever a force or torque is (each part's is
  // F . s with s a function of the total force); telescoping is 0 on fused
  // steps.
  const bool finite = std::isfinite(tally.work_total()) && std::isfinite(tally.telescoping);
  if (finite && tally.max_overlap <= settings.runaway_overlap * min_diameter) return;  // every step: keep it cheap
  std::ostringstream why;
  const double limit = named_stability_limit();
  if (!finite) {
    why << "non-finite forces or velocities (NaN or infinity) at step " << step << " (t = " << time()
        << " tau, dt = " << settings.dt << "; stability limit " << limit << " as `plugflow check` predicts)"
        << ": the time step is too large for the contact law, or the input state is broken";
    throw NumericalFailure(step, why.str());
  }
  if (tally.max_overlap > settings.runaway_overlap * min_diameter) {
    why << "runaway overlap " << tally.max_overlap << " d (limit " << settings.runaway_overlap * min_diameter
        << " d) at step " << step << " (t = " << time() << " tau, dt = " << settings.dt << "; stability limit "
        << limit << " as `plugflow check` predicts): the time step is too large or the contacts too soft for the load";
    throw NumericalFailure(step, why.str());
  }
}

void Simulation::check_energy(const Observables& row) {
  if (!energy_reference) {
    energy_reference = row;
    return;
  }
  const Observables& ref = *energy_reference;
  const double created = (row.work_normal_spring - ref.work_normal_spring) +
                         (row.energy_normal_spring - ref.energy_normal_spring) +
                         (row.work_cohesion - ref.work_cohesion) + (row.energy_cohesion - ref.energy_cohesion);
  const double dissipated =
      (row.dissipation_normal - ref.dissipation_normal) + (row.dissipation_friction - ref.dissipation_friction);
  const double kinetic = row.kinetic_translational + row.kinetic_rotational;
  const double scale = std::max({row.work_gravity - ref.work_gravity, dissipated, kinetic,
                                 1e-3 * static_cast<double>(grains.mobile_count())});
  if (!(created > kEnergyJumpFraction * scale)) return;
  const double limit = named_stability_limit();
  std::ostringstream why;
  why << "energy jump: the contact springs created " << created << " m g d between step " << ref.step
      << " and step " << row.step << " (t = " << row.time << " tau), " << created / scale
      << " of the energy scale (gravity work, dissipation or kinetic energy; limit " << kEnergyJumpFraction
      << "); dt = " << settings.dt << ", stability limit " << limit
      << " as `plugflow check` predicts: the time step is too large for the contact law";
  throw NumericalFailure(row.step, why.str());
}

void Simulation::require_between_steps(const char* reader) const {
  if (ahead_)
    throw std::logic_error(std::string(reader) + " called between a drift_next step and the next advance()");
}

Observables Simulation::observe() const {
  if (!measured_ahead_) require_between_steps("Simulation::observe()");
  Observables o;
  o.step = step;
  o.time = time();
  o.angle_deg = current_angle_deg();
  const KineticEnergy ke = kinetic_energy(grains);
  o.kinetic_translational = ke.translational;
  o.kinetic_rotational = ke.rotational;
  double g[3];
  gravity_vector(g);
  double pe = 0.0;
  for (std::size_t i = 0; i < grains.size(); ++i)
    if (!grains.frozen[i])
      pe -= grains.mass[i] * (g[0] * (grains.x[i] + grains.image_x[i] * box.lx) +
                              g[1] * (grains.y[i] + grains.image_y[i] * box.ly) + g[2] * grains.z[i]);
  o.potential_gravity = pe;
  o.energy_normal_spring = last_measured.energy_normal_spring;
  o.energy_tangential_spring = last_measured.energy_tangential_spring;
  o.energy_cohesion = last_measured.energy_cohesion;
  o.contacts = last_measured.contacts;
  o.neighbour_builds = list.builds();
  o.max_overlap = last_tally.max_overlap;
  o.work_gravity = budget.work_gravity;
  o.work_normal_spring = budget.work_normal_spring;
  o.work_tangential = budget.work_tangential;
  o.work_cohesion = budget.work_cohesion;
  o.dissipation_normal = -budget.work_normal_damping;
  o.dissipation_friction = -budget.work_tangential - last_measured.energy_tangential_spring;
  o.budget_residual = (ke.total() - budget.initial_kinetic) -
                      (budget.work_total() - last_tally.pending + last_tally.telescoping - budget.initial_telescoping);
  return o;
}

}  // namespace plugflow

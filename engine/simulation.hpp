#pragma once
// One simulation: the grain store, the neighbour list with its contact
// history, the contact law and the velocity-Verlet step, with the energy
// budget and the numerical-failure checks. Knows no file format.
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/box.hpp"
#include "engine/contact_params.hpp"
#include "engine/energy_tally.hpp"
#include "engine/force_loop.hpp"
#include "engine/grain_store.hpp"
#include "engine/integrator.hpp"
#include "engine/neighbour_list.hpp"

namespace plugflow {

// The run cannot go on: NaN, runaway overlap or an energy blow-up.
struct NumericalFailure : std::runtime_error {
  std::int64_t step;
  NumericalFailure(std::int64_t at_step, const std::string& what) : std::runtime_error(what), step(at_step) {}
};

struct SimulationSettings {
  double dt = 1e-4;
  double gravity_g = 1.0;
  double angle_deg = 22.0;       // tilt once the pile has settled
  std::int64_t tilt_step = 0;    // gravity is along -z before this step
  double skin = 0.1;  // the list's (with adapt_skin: the one it was built with)
  // The skin follows how long the lists live, in steps: a list that lived
  // fewer than kShortList steps gives the next a skin kSkinStep times
  // larger (up to kMaxSkinFactor x base_skin, and the minimum image), one
  // that lived more than kLongList steps one kSkinStep times smaller (down
  // to base_skin). A build costs some 20 to 30 steps, and a larger skin
  // costs a step little (pass 1 skips the rows it adds by their
  // clearances): in a fast flow whose lists live 90 steps, a skin of 0.3
  // instead of 0.1 made the run 10% faster (bench/README.md, session 27).
  // Decided by step counts alone, so the same on any thread count and
  // across a restart (the checkpoint holds the skin). In the memory regime
  // (records_in_place_from) up to kMaxSkinFactorLarge only: a list at
  // 3 x the skin held 5 MB more on the 125000-grain slab (66 -> 71 MB).
  bool adapt_skin = false;
  double base_skin = 0.1;
  static constexpr std::int64_t kShortList = 200, kLongList = 1000;
  static constexpr double kSkinStep = 1.25, kMaxSkinFactor = 4.0, kMaxSkinFactorLarge = 2.0;
  int sort_every_builds = 10;    // cell-sort the store every this many list builds (and lane-balance it at every build); 0: never
  double runaway_overlap = 0.25; // fraction of the smaller diameter that stops the run
  bool log_contacts = false;
  // What counts as a contact for the log (SPEC 4): false: overlap (delta >
  // 0); true: inside the cohesive well (delta > -ell * cutoff), the
  // tangential spring still only while delta > 0.
  bool cohesive_contacts = false;
  // The list is rebuilt when grains have moved relative to the mean flow
  // of its build, not relative to the box (FlowReference); false: the
  // plain criterion, every grain within skin / 2 of its build position.
  bool list_follows_flow = true;
  // The stability limit a numerical failure names: the one `plugflow
  // check` predicts for the scene's contact law; 0: that of this
  // simulation's own params. The rough base settles under a law of its own
  // (frictionless, without cohesion) and names the scene's.
  double named_stability_limit = 0.0;
};

// Cumulative energy budget (SPEC 3): KE - KE0 = W - pending + T - T0 to round-off.
struct EnergyBudget {
  double work_gravity = 0, work_normal_spring = 0, work_normal_damping = 0;
  double work_tangential = 0, work_cohesion = 0;
  double initial_kinetic = 0, initial_telescoping = 0;
  double work_total() const {
    return work_gravity + work_normal_spring + work_normal_damping + work_tangential + work_cohesion;
  }
};

struct Observables {
  std::int64_t step = 0;
  double time = 0, angle_deg = 0;
  double kinetic_translational = 0, kinetic_rotational = 0;
  double potential_gravity = 0, energy_normal_spring = 0, energy_tangential_spring = 0, energy_cohesion = 0;
  std::int64_t contacts = 0, neighbour_builds = 0;
  double max_overlap = 0;
  double work_gravity = 0, work_normal_spring = 0, work_tangential = 0, work_cohesion = 0;
  double dissipation_normal = 0;    // -(work of normal damping)
  double dissipation_friction = 0;  // -(work of tangential forces) - tangential spring energy
  double budget_residual = 0;       // KE - KE0 - (work done - pending + T - T0)
};

class Simulation {
 public:
  GrainStore grains;
  // The kernel's copy of the grains' state; between fused steps (ahead())
  // the state lives there and `grains`' x, v, w are behind it.
  GrainRecords records;
  Box box;
  ContactParams params;
  SimulationSettings settings;
  NeighbourList list;
  std::int64_t step = 0;
  EnergyBudget budget;
  EnergyTally last_tally;      // of the last force evaluation
  EnergyTally last_measured;   // of the last evaluation that measured energies and contacts
  std::vector<ContactEnd> ended_contacts;  // drained by the contact log
  std::optional<Observables> energy_reference;  // first row seen by check_energy

  // Builds the list and evaluates the forces before the first step
  // (history not advanced). Call once on a fresh state.
  void setup();
  // The per-grain virial (9 per grain, sum_j r_ij (x) F_ij / 2) of setup()'s
  // evaluation, for grains first .. first + count - 1, into `out`: the
  // step-0 frame's, asked for piece by piece (H5mdWriter::VirialPieces)
  // instead of held for all grains at setup's peak (72 B per grain).
  // Those grains' groups are evaluated again, bit for bit as setup() did;
  // only before the first step.
  void initial_virial(std::size_t first, std::size_t count, std::vector<double>& out);
  // Rebuilds the list from saved state without evaluating forces (resume):
  // around x_built, with the saved history, mean flow and slot order
  // (NeighbourList::slot_order; empty: as built).
  void restore_list(ContactTable history, const FlowReference& flow,
                    const std::vector<std::uint32_t>& slot_order);
  // One velocity-Verlet step; measure = also potential energies and contacts.
  // drift_next: also take the next step's opening half kick and drift in
  // the same pass over the grains (one pass less over memory). The store
  // then holds x_{k+1} and v_{k+1/2} instead of x_k and v_k until the next
  // advance(), which goes on from there: the trajectory is bitwise the same.
  // Nothing may read the state in between but observe() after a measuring
  // step (the kernel then also leaves this step's x, v and w in the store:
  // a thermo row costs no plain step; the row is the same bit for bit; on
  // a store from records_in_place_from grains up a measuring step is plain,
  // as it would otherwise hold the state twice); the run loop asks for it
  // only before steps whose state it does not look at otherwise.
  void advance(bool measure = false, std::vector<double>* virial = nullptr, bool drift_next = false);
  // True between an advance(..., drift_next = true) and the next advance().
  bool ahead() const { return ahead_; }
  // True after an advance(true, nullptr, true): observe() may read this step.
  bool measured_ahead() const { return measured_ahead_; }
  // Throws std::logic_error naming `reader` if the state is ahead: for
  // everything that reads the state between steps.
  void require_between_steps(const char* reader) const;

  double time() const { return static_cast<double>(step) * settings.dt; }
  double current_angle_deg() const { return step >= settings.tilt_step ? settings.angle_deg : 0.0; }
  void gravity_vector(double out[3]) const;
  double interaction_reach() const { return params.cohesion_reach(); }
  Observables observe() const;
  // Energy-jump check on an observed row (the run loop calls it at each
  // observables row): the conservative contact forces must not create
  // energy, (W_spring + U_spring) + (W_cohesion + U_cohesion) stays constant
  // up to O(dt^2) for a stable time step. Throws NumericalFailure when, since
  // the first row this process observed, it grew by more than
  // kEnergyJumpFraction of the energy scale: the larger of the work done by
  // gravity, the energy dissipated, the kinetic energy and 1e-3 m g d per
  // mobile grain. Stable steps stay below 1e-3 of it (bench/work_precision.sh).
  void check_energy(const Observables& row);
  static constexpr double kEnergyJumpFraction = 0.25;
  // The limit those failures name (SimulationSettings::named_stability_limit).
  double named_stability_limit() const;

 private:
  void rebuild();
  // With settings.adapt_skin: the next list's skin, from how many steps the
  // list it replaces lived (SimulationSettings::adapt_skin).
  void choose_skin(std::int64_t lived);
  bool ahead_ = false;
  bool measured_ahead_ = false;  // with ahead_: the store holds this step's x, v, w (a measuring step)
  bool ahead_expired_ = false;  // with ahead_: the drift took the list past its bounds, rebuild first
  // After a drift: can a pair that is not in the list touch? (FlowReference:
  // both the plain skin bound and the mean-flow one fail.)
  bool list_expired(const DriftExtent& extent);
  bool reorder_due_ = false;  // the next advance() reorders the list (if it does not rebuild it)
  void account(const EnergyTally& tally);
  void check_health(const EnergyTally& tally) const;
  ForceRequest request(bool advance_history, bool measure, std::vector<double>* virial);
};

}  // namespace plugflow

#pragma once
// A resolved scene: every key of SPEC 5 with its default filled in. Plain
// data; io/scene_toml reads and writes it, engine/scene_setup turns it into
// a Simulation.
#include <cstdint>
#include <string>
#include <vector>

#include "engine/contact_params.hpp"

namespace plugflow {

struct Scene {
  std::string source;  // the file it was read from, for messages

  // [box]
  double lx = 40.0, ly = 10.0;
  // [base]
  double base_thickness = 1.0;
  std::uint64_t base_seed = 1;
  // [pile]
  std::int64_t pile_count = 0;
  std::uint64_t pile_seed = 2;
  double pile_settle_time = 50.0;    // longest settling before the tilt, tau
  double pile_settle_energy = 1e-4;  // kinetic energy per grain at which the pile counts as settled
  // [initial]
  std::string lammps_data;  // absolute path, or empty
  std::vector<std::int32_t> frozen_types;
  // [gravity]
  double angle_deg = 22.0, g = 1.0;
  // [contact] + [cohesion]
  ContactParams contact;
  // [neighbour]
  double skin = 0.1;
  int sort_every = 10;
  bool follow_flow = true;  // the list lives while grains move with the mean flow (FlowReference)
  bool skin_auto = true;    // the skin follows the list's life, from `skin` up (SimulationSettings::adapt_skin)
  // [run]
  double dt = 1e-4;
  std::int64_t steps = 0;  // flow steps after the tilt
  int threads = 0;         // 0: OpenMP's default (OMP_NUM_THREADS)
  bool until_steady = false;  // stop once steady for sample_time (or at rest), at the latest after `steps`
  double sample_time = 20.0;  // tau of steady flow an until_steady run samples before it stops
  // [steady]: the steady-state test of analysis/steady_state.hpp (SteadyTest,
  // same defaults) that run.until_steady applies to the kinetic energy
  double steady_window = 20.0, steady_sigmas = 3.0, steady_tolerance = 0.05, steady_rest_energy = 1e-4;
  int steady_blocks = 10;
  double steady_min_windows = 2.0, steady_accel_ratio = 0.8;
  // [output]
  std::int64_t dump_every = 10000, thermo_every = 1000, checkpoint_every = 100000;
  double checkpoint_minutes = 30.0;
  int keep_checkpoints = 3;
  // [contacts]
  bool contacts_log = false;
  std::string contacts_definition = "overlap";
  double contacts_zmin = -1e300, contacts_zmax = 1e300;

  bool imports_grains() const { return !lammps_data.empty(); }
};

}  // namespace plugflow

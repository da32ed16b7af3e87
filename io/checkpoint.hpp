#pragma once
// Checkpoints: the full state a run needs to continue bit for bit (SPEC 5,
// issue 3), in a cereal binary payload behind a header with a magic string,
// a format version, the build that wrote it and a checksum over the payload.
//
// A file is written to a temporary name in the same folder, flushed to disk,
// renamed into place and the folder flushed, so a checkpoint either exists
// whole or not at all.
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/simulation.hpp"

namespace plugflow {

inline constexpr std::uint32_t kCheckpointFormatVersion = 4;  // 2: settings.cohesive_contacts; 3: the list's mean flow and slot order; 4: the adapted skin's settings
// Version 2 files (the builds before the list followed the mean flow) are
// read too: the run resumes with the plain skin bound until its next build.
inline constexpr std::uint32_t kOldestReadableCheckpointVersion = 2;

// Everything the next step depends on, beyond the scene itself.
struct CheckpointState {
  std::string scene_toml;  // the resolved scene the run was started with
  Box box;                 // periodic lengths (from the scene or its data file)
  std::int64_t step = 0;
  SimulationSettings settings;
  GrainStore grains;  // all fields, in storage order (forces and x_built included)
  ContactRecords contacts;  // tangential history keyed by id pairs (in the store order of the list it came from)
  std::int64_t neighbour_builds = 0;
  EnergyBudget budget;
  EnergyTally last_tally, last_measured;
  std::vector<ContactEnd> pending_contact_ends;  // ended, not yet in the contact log
  std::int64_t contact_log_rows = 0;             // rows of contacts.h5 that belong to this state
  FlowReference flow;                            // the list's mean flow and reorder schedule (per-grain arrays not kept)
  std::vector<std::uint32_t> slot_order;         // NeighbourList::slot_order (empty: as built)
};

// A checkpoint that cannot be used: unreadable, truncated, corrupted, of
// another format version. The message names the file and what is wrong.
struct CheckpointError : std::runtime_error {
  bool foreign;  // sound, but of another format version: not to be skipped silently
  explicit CheckpointError(const std::string& what, bool other_format = false)
      : std::runtime_error(what), foreign(other_format) {}
};

CheckpointState capture_checkpoint(const Simulation& sim, const std::string& scene_toml,
                                   std::int64_t contact_log_rows = 0);
// Rebuilds the simulation (list, history, budget) from a checkpoint;
// params come from the scene.
Simulation restore_checkpoint(CheckpointState state, const ContactParams& params);

// A checkpoint could not be written (disk full, permissions, ...).
struct CheckpointWriteError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Writes atomically (creating the folder); throws CheckpointWriteError on any
// I/O failure (the temporary file is removed; existing checkpoints are never
// touched).
void write_checkpoint(const std::string& path, const CheckpointState& state);
// The same file as write_checkpoint(path, capture_checkpoint(sim, ...)),
// without holding a copy of the state.
void write_checkpoint(const std::string& path, const Simulation& sim, const std::string& scene_toml,
                      std::int64_t contact_log_rows);
// Reads and verifies; throws CheckpointError.
CheckpointState read_checkpoint(const std::string& path);

// DIR/checkpoints/ckpt_<step>.pfck, newest first.
std::vector<std::string> list_checkpoints(const std::string& run_dir);
std::string checkpoint_path(const std::string& run_dir, std::int64_t step);
// Deletes all but the newest `keep` checkpoints.
void prune_checkpoints(const std::string& run_dir, int keep);

}  // namespace plugflow

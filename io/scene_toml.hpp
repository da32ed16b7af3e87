#pragma once
// Scene files (SPEC 5): read a TOML scene into a Scene with every default
// filled in and validated, and write a Scene back as TOML.
//
// Keys (all optional, but the scene must get its grains from exactly one of
// pile.count > 0 or initial.lammps_data):
//   [box]       lx, ly
//   [base]      thickness, seed
//   [pile]      count, seed, settle_time, settle_energy
//   [initial]   lammps_data, frozen_types
//   [gravity]   angle_deg, g
//   [contact]   kn, kt, gamma_n, gamma_t, mu
//   [cohesion]  A, ell, cutoff
//   [neighbour] skin, sort_every
//   [run]       dt, steps, threads, until_steady, sample_time
//   [steady]    window, sigmas, tolerance, rest_energy, blocks, min_windows, accel_ratio
//   [output]    dump_every, thermo_every, checkpoint_every, checkpoint_minutes, keep_checkpoints
//   [contacts]  log, definition, zmin, zmax
// Any other table or key is an error that suggests the nearest valid one.
// contact.kt defaults to (2/7) contact.kn. initial.lammps_data = "" means
// "no file" (scene_to_toml writes it so for pile scenes); a relative path is
// taken from the scene file's folder and stored absolute.
#include <string>
#include <vector>

#include "engine/scene.hpp"

namespace plugflow {

struct SceneReadResult {
  Scene scene;
  // "table.key = value" (value in TOML form) for every key left at its
  // default, in the order of the key list above.
  std::vector<std::string> defaulted;
};

// Reads and validates the scene file at `path`; Scene::source = path as given.
// Throws InputError naming the file, the key or line, and what was expected.
SceneReadResult read_scene(const std::string& path);

// Same, from text already in memory. `source_name` is used in messages and as
// Scene::source; relative paths are resolved against `base_dir` (the current
// directory when empty).
SceneReadResult parse_scene(const std::string& text, const std::string& source_name,
                            const std::string& base_dir);

// Every key, in TOML; parse_scene of the result gives back an identical Scene
// (doubles are written in shortest round-trip form). Throws std::out_of_range
// for a seed above 2^63 - 1, which TOML cannot hold.
std::string scene_to_toml(const Scene& scene);

// Levenshtein distance with adjacent transpositions (optimal string
// alignment); used for "did you mean" suggestions.
std::size_t edit_distance(const std::string& a, const std::string& b);

}  // namespace plugflow

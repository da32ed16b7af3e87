#pragma once
// Builds the chute: a rough frozen base cut from a settled random packing
// (SPEC 2) and a pile placed above it without overlap.
#include <cstdint>
#include <functional>
#include <string>

#include "engine/box.hpp"
#include "engine/contact_params.hpp"
#include "engine/grain_store.hpp"

namespace plugflow {

struct BaseRecipe {
  double thickness = 1.0;  // slab of base centres, d
  std::uint64_t seed = 1;
  double dt = 1e-4;
  double max_settle_time = 20.0;  // tau
  double rest_energy = 1e-3;      // kinetic energy per grain counted as rest, m g d
};

struct PileRecipe {
  std::int64_t count = 0;
  std::uint64_t seed = 2;
  double spacing = 1.1;  // lattice spacing of the initial placement, d
};

using Progress = std::function<void(const std::string&)>;

// Frozen base grains with their centre slab at -thickness < z <= 0.
// ids start at first_id. The packing is settled frictionless with gravity
// along -z on a random floor, with the contact law of params (mu set to 0).
GrainStore build_rough_base(const Box& box, const ContactParams& params, const BaseRecipe& recipe,
                            std::int64_t first_id, const Progress& progress = {});

// Appends pile.count mobile grains (d = 1, m = 1) on a jittered lattice
// above the highest grain of `grains`, at rest but for a small random
// velocity; no two grains overlap. Returns the height of the top layer.
double place_pile(GrainStore& grains, const Box& box, const PileRecipe& pile, std::int64_t first_id);

// Height of the pile's top layer that place_pile would produce (for estimates).
double pile_top_height(const Box& box, const PileRecipe& pile);

}  // namespace plugflow

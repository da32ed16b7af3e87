#pragma once
// Structure-of-arrays store of all grains, mobile and frozen.
//
// Every per-grain field is listed once in for_each_field(); sorting,
// checkpointing and resizing iterate over that list, so a new field is added
// in exactly one place.
#include <cstdint>
#include <string_view>
#include <vector>

#include "engine/aligned_vector.hpp"

namespace plugflow {

struct GrainStore {
  // Kinematics (d, d/tau, 1/tau).
  AlignedVector<double> x, y, z;
  AlignedVector<double> vx, vy, vz;
  AlignedVector<double> wx, wy, wz;
  // Total force and torque of the last force evaluation (m g, m g d).
  AlignedVector<double> fx, fy, fz;
  AlignedVector<double> tx, ty, tz;
  // Positions at the last neighbour-list build, for the skin criterion.
  AlignedVector<double> x_built, y_built, z_built;
  // Material (d, m).
  AlignedVector<double> radius, mass;
  // Periodic image counters in x and y (unwrapped x = x + image_x * lx).
  std::vector<std::int32_t> image_x, image_y;
  // Stable identity (kept from imported files, written to every dump).
  std::vector<std::int64_t> id;
  std::vector<std::int32_t> type;
  std::vector<std::uint8_t> frozen;

  std::size_t size() const { return id.size(); }
  std::size_t mobile_count() const;

  template <class Visitor>
  void for_each_field(Visitor&& visit) {
    visit("x", x); visit("y", y); visit("z", z);
    visit("vx", vx); visit("vy", vy); visit("vz", vz);
    visit("wx", wx); visit("wy", wy); visit("wz", wz);
    visit("fx", fx); visit("fy", fy); visit("fz", fz);
    visit("tx", tx); visit("ty", ty); visit("tz", tz);
    visit("x_built", x_built); visit("y_built", y_built); visit("z_built", z_built);
    visit("radius", radius); visit("mass", mass);
    visit("image_x", image_x); visit("image_y", image_y);
    visit("id", id); visit("type", type); visit("frozen", frozen);
  }

  // While the fused step keeps the state in GrainRecords, the kinematics
  // (x, v, w; the kernel releases them one vector at a time as it packs
  // the records) and the last evaluation's forces (f, t) are released: 120
  // B per grain that nothing reads there (grain_records.hpp says when).
  // They are sized again, to zeros, before anything reads or writes them.
  void release_positions();   // x, y, z
  void release_velocities();  // vx, vy, vz
  void release_spins();       // wx, wy, wz
  void release_forces();      // fx ... tz
  void restore_motion();      // x to t, to size()
  bool kinematics_released() const { return x.size() != size(); }
  // x_built, y_built, z_built: the fused step holds them in its build
  // reference (GrainRecords::built), which gives them back when it is
  // released.
  void release_build_positions();
  bool build_positions_released() const { return x_built.size() != size(); }

  void resize(std::size_t n);
  // Room for n grains in every field, so that n calls of add() allocate
  // once (each field would otherwise grow by doubling: up to three times
  // the store's final size at the peak of a large file's import).
  void reserve(std::size_t n);
  // Every field's capacity down to its size: grains added one at a time
  // leave up to twice the memory they need (Simulation::setup calls it).
  void shrink_to_fit();
  // Appends one grain at rest; returns its index.
  std::size_t add(std::int64_t grain_id, double px, double py, double pz, double r, double m,
                  bool is_frozen, std::int32_t grain_type = 1);
  // new_store[k] = old_store[order[k]] for every field but those released
  // (the forces, the build positions: the next evaluation or list build
  // writes them); not while the kinematics are released.
  void permute(const std::vector<std::size_t>& order);
};

}  // namespace plugflow

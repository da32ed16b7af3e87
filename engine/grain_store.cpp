#include "engine/grain_store.hpp"

#include <algorithm>
#include <iterator>
#include <stdexcept>

namespace plugflow {

std::size_t GrainStore::mobile_count() const {
  return static_cast<std::size_t>(std::count(frozen.begin(), frozen.end(), std::uint8_t{0}));
}

namespace {
template <class... Arrays>
void release_all(Arrays&... a) {
  (AlignedVector<double>().swap(a), ...);
}
}  // namespace

void GrainStore::release_positions() { release_all(x, y, z); }

void GrainStore::release_velocities() { release_all(vx, vy, vz); }

void GrainStore::release_spins() { release_all(wx, wy, wz); }

void GrainStore::release_forces() { release_all(fx, fy, fz, tx, ty, tz); }

void GrainStore::release_build_positions() { release_all(x_built, y_built, z_built); }

void GrainStore::restore_motion() {
  const std::size_t n = size();
  for (AlignedVector<double>* a : {&x, &y, &z, &vx, &vy, &vz, &wx, &wy, &wz, &fx, &fy, &fz, &tx, &ty, &tz})
    if (a->size() != n) a->resize(n);
}

void GrainStore::resize(std::size_t n) {
  for_each_field([n](std::string_view, auto& field) { field.resize(n); });
}

void GrainStore::reserve(std::size_t n) {
  for_each_field([n](std::string_view, auto& field) { field.reserve(n); });
}

void GrainStore::shrink_to_fit() {
  for_each_field([](std::string_view, auto& field) { field.shrink_to_fit(); });
}

std::size_t GrainStore::add(std::int64_t grain_id, double px, double py, double pz, double r,
                            double m, bool is_frozen, std::int32_t grain_type) {
  const std::size_t k = size();
  resize(k + 1);
  x[k] = px; y[k] = py; z[k] = pz;
  x_built[k] = px; y_built[k] = py; z_built[k] = pz;
  radius[k] = r;
  mass[k] = m;
  id[k] = grain_id;
  type[k] = grain_type;
  frozen[k] = is_frozen ? 1 : 0;
  return k;
}

void GrainStore::permute(const std::vector<std::size_t>& order) {
  if (kinematics_released())
    throw std::logic_error("GrainStore::permute: the state is in the force kernel's records (write_back first)");
  for_each_field([&](std::string_view, auto& field) {
    if (field.size() != size()) return;  // released forces or build positions: the next evaluation or build writes them
    auto copy = field;
    for (std::size_t k = 0; k < order.size(); ++k) field[k] = copy[order[k]];
  });
}

}  // namespace plugflow

#include "engine/grain_records.hpp"

#include <stdexcept>

#include "engine/parallel.hpp"
#include "engine/simd8.hpp"

namespace plugflow {

void GrainRecords::write_back(GrainStore& g) {
  if (!store_behind) return;
  if (!current_for(g.size())) throw std::logic_error("GrainRecords::write_back: the records are not of this store");
  release_next();  // before the store takes its x to t again: the peak stays one copy of the state
  g.restore_motion();
  const double* p = pos3.data();
  const double* v = vel3.data();
  const double* w = rot3.data();
  const std::size_t grains = g.size();
#pragma omp parallel for schedule(static) if (grains > parallel_threshold())
  for (std::size_t i = 0; i < grains; ++i) {
    const std::size_t r = simd8::kRecord * i;
    g.x[i] = p[r];
    g.y[i] = p[r + 1];
    g.z[i] = p[r + 2];
    g.vx[i] = v[r];
    g.vy[i] = v[r + 1];
    g.vz[i] = v[r + 2];
    g.wx[i] = w[r];
    g.wy[i] = w[r + 1];
    g.wz[i] = w[r + 2];
  }
  store_behind = false;
}

void GrainRecords::release_next() {
  for (AlignedVector<double>* v : {&next_pos3, &next_vel3, &next_rot3}) AlignedVector<double>().swap(*v);
  AlignedVector<BuildReference>().swap(built);
  valid = false;  // the next fused step packs them all again
}

void GrainRecords::release() {
  if (store_behind) throw std::logic_error("GrainRecords::release: the store is behind its records");
  for (AlignedVector<double>* v : {&pos3, &vel3, &rot3}) AlignedVector<double>().swap(*v);
  release_next();
  valid = false;
}

std::size_t GrainRecords::bytes() const {
  std::size_t b = 0;
  for (const AlignedVector<double>* v : {&pos3, &vel3, &rot3, &next_pos3, &next_vel3, &next_rot3})
    b += v->capacity() * sizeof(double);
  return b + built.capacity() * sizeof(BuildReference);
}

}  // namespace plugflow

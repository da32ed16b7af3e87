#include "engine/grain_records.hpp"

#include <algorithm>
#include <stdexcept>

#include "engine/parallel.hpp"
#include "engine/simd8.hpp"

namespace plugflow {

namespace {

// Records of 3 doubles into three store arrays (sized again first), then the
// records freed: one array of the state is held twice at a time.
void unpack(AlignedVector<double>& records, AlignedVector<double>& a, AlignedVector<double>& b,
            AlignedVector<double>& c, std::size_t grains) {
  for (AlignedVector<double>* v : {&a, &b, &c}) v->resize(grains);
  const double* p = records.data();
#pragma omp parallel for schedule(static) if (grains > parallel_threshold())
  for (std::size_t i = 0; i < grains; ++i) {
    const std::size_t r = simd8::kRecord * i;
    a[i] = p[r];
    b[i] = p[r + 1];
    c[i] = p[r + 2];
  }
  AlignedVector<double>().swap(records);
}

}  // namespace

void GrainRecords::write_back(GrainStore& g, FlowReference& flow) { write_back(g, &flow); }

void GrainRecords::write_back_for_build(GrainStore& g) { write_back(g, nullptr); }

void GrainRecords::write_back(GrainStore& g, FlowReference* flow) {
  if (!store_behind) return;
  if (!current_for(g.size())) throw std::logic_error("GrainRecords::write_back: the records are not of this store");
  release_next(g, flow);  // before the store takes its x, v and w again: the peak stays one copy of the state
  // (Not the forces: the evaluation that follows writes them, or releases them.)
  const std::size_t grains = g.size();
  unpack(pos3, g.x, g.y, g.z, grains);
  unpack(vel3, g.vx, g.vy, g.vz, grains);
  unpack(rot3, g.wx, g.wy, g.wz, grains);
  store_behind = false;
}

void GrainRecords::release_next(GrainStore& g, FlowReference* flow_given) {
  for (AlignedVector<double>* v : {&next_pos3, &next_vel3, &next_rot3}) AlignedVector<double>().swap(*v);
  if (flow_given && g.build_positions_released()) {  // the fused step holds them here (grain_records.hpp)
    FlowReference& flow = *flow_given;
    const std::size_t grains = g.size();
    if (built.size() * simd8::kLanes < grains)
      throw std::logic_error("GrainRecords::release_next: the store's build positions are released, not here");
    for (AlignedVector<double>* v : {&g.x_built, &g.y_built, &g.z_built}) v->resize(grains);
    for (AlignedVector<float>* v : {&flow.grain_vx, &flow.grain_vy, &flow.grain_vz, &flow.grain_ax, &flow.grain_ay,
                                    &flow.grain_az})
      v->resize(grains);
    const std::size_t groups = built.size();
#pragma omp parallel for schedule(static) if (grains > parallel_threshold())
    for (std::size_t G = 0; G < groups; ++G) {
      const BuildReference& b = built[G];
      const std::size_t i0 = G * simd8::kLanes, valid_lanes = std::min<std::size_t>(simd8::kLanes, grains - i0);
      for (std::size_t l = 0; l < valid_lanes; ++l) {
        g.x_built[i0 + l] = b.x[l];
        g.y_built[i0 + l] = b.y[l];
        g.z_built[i0 + l] = b.z[l];
        flow.grain_vx[i0 + l] = b.vx[l];
        flow.grain_vy[i0 + l] = b.vy[l];
        flow.grain_vz[i0 + l] = b.vz[l];
        flow.grain_ax[i0 + l] = b.ax[l];
        flow.grain_ay[i0 + l] = b.ay[l];
        flow.grain_az[i0 + l] = b.az[l];
      }
    }
  }
  AlignedVector<BuildReference>().swap(built);
  valid = false;  // the next fused step packs them all again
}

void GrainRecords::pack_build_reference(std::size_t G, const GrainStore& g, const FlowReference& flow) {
  const std::size_t i0 = G * simd8::kLanes, valid_lanes = std::min<std::size_t>(simd8::kLanes, g.size() - i0);
  BuildReference& b = built[G];
  for (std::size_t l = 0; l < simd8::kLanes; ++l) {
    const bool in = l < valid_lanes;  // lanes past the end: 0, as the kernel's loads of the arrays give them
    b.x[l] = in ? g.x_built[i0 + l] : 0.0;
    b.y[l] = in ? g.y_built[i0 + l] : 0.0;
    b.z[l] = in ? g.z_built[i0 + l] : 0.0;
    b.vx[l] = in ? flow.grain_vx[i0 + l] : 0.0f;
    b.vy[l] = in ? flow.grain_vy[i0 + l] : 0.0f;
    b.vz[l] = in ? flow.grain_vz[i0 + l] : 0.0f;
    b.ax[l] = in ? flow.grain_ax[i0 + l] : 0.0f;
    b.ay[l] = in ? flow.grain_ay[i0 + l] : 0.0f;
    b.az[l] = in ? flow.grain_az[i0 + l] : 0.0f;
  }
}

void GrainRecords::release() {
  if (store_behind) throw std::logic_error("GrainRecords::release: the store is behind its records");
  for (AlignedVector<double>* v : {&pos3, &vel3, &rot3, &next_pos3, &next_vel3, &next_rot3})
    AlignedVector<double>().swap(*v);
  AlignedVector<BuildReference>().swap(built);  // the store and the flow have all it holds
  valid = false;
}

std::size_t GrainRecords::bytes() const {
  std::size_t b = 0;
  for (const AlignedVector<double>* v : {&pos3, &vel3, &rot3, &next_pos3, &next_vel3, &next_rot3})
    b += v->capacity() * sizeof(double);
  return b + built.capacity() * sizeof(BuildReference);
}

}  // namespace plugflow

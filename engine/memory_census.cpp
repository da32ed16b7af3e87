#include "engine/memory_census.hpp"

#include <cstdio>
#include <cstring>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "engine/huge_page_arena.hpp"

#include "engine/simulation.hpp"

namespace plugflow {

namespace {

template <class Vector>
std::size_t bytes_of(const Vector& v) {
  return v.capacity() * sizeof(typename Vector::value_type);
}

// VmRSS and VmHWM from /proc/self/status (Linux), in bytes.
void read_resident(std::size_t& now, std::size_t& peak) {
  now = peak = 0;
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return;
  char line[256];
  while (std::fgets(line, sizeof line, f)) {
    unsigned long kb = 0;
    if (std::sscanf(line, "VmRSS: %lu kB", &kb) == 1) now = kb * 1024;
    else if (std::sscanf(line, "VmHWM: %lu kB", &kb) == 1) peak = kb * 1024;
  }
  std::fclose(f);
}

}  // namespace

std::size_t MemoryCensus::held() const {
  std::size_t sum = 0;
  for (const MemoryPart& p : parts) sum += p.bytes;
  return sum;
}

std::string MemoryCensus::line(std::size_t grains) const {
  const double n = grains > 0 ? static_cast<double>(grains) : 1.0;
  char buf[160];
  std::string out;
  if (peak_resident > 0) {
    std::snprintf(buf, sizeof buf, "peak resident %.1f MB (%.0f B/grain), now %.1f MB; ", peak_resident / 1048576.0,
                  peak_resident / n, resident / 1048576.0);
    out += buf;
  }
  if (heap_in_use + heap_free > 0) {
    std::snprintf(buf, sizeof buf, "malloc %.1f MB in use, %.1f MB free; arena %.1f MB in use, %.1f MB resident; ",
                  heap_in_use / 1048576.0, heap_free / 1048576.0, arena_in_use / 1048576.0, arena_resident / 1048576.0);
    out += buf;
  }
  std::snprintf(buf, sizeof buf, "held %.1f MB (%.0f B/grain):", held() / 1048576.0, held() / n);
  out += buf;
  for (const MemoryPart& p : parts) {
    std::snprintf(buf, sizeof buf, " %s %.0f", p.name.c_str(), p.bytes / n);
    out += buf;
  }
  return out;
}

MemoryCensus memory_census(const Simulation& sim) {
  MemoryCensus c;
  std::size_t store = 0;
  GrainStore& grains = const_cast<GrainStore&>(sim.grains);  // for_each_field is not const; only read here
  grains.for_each_field([&](std::string_view, const auto& field) { store += bytes_of(field); });
  const NeighbourList& l = sim.list;
  const std::size_t slots = bytes_of(l.neighbour) + bytes_of(l.flags) + bytes_of(l.count) + bytes_of(l.meff) +
                            bytes_of(l.group_offset) + bytes_of(l.clear_until);
  const std::size_t history = l.history_blocks.bytes() + bytes_of(l.history_row);
  const std::size_t begins = bytes_of(l.begin_step) + bytes_of(l.begin_height);
  const FlowReference& f = l.flow;
  const std::size_t flow = bytes_of(f.grain_vx) + bytes_of(f.grain_vy) + bytes_of(f.grain_vz) + bytes_of(f.grain_ax) +
                           bytes_of(f.grain_ay) + bytes_of(f.grain_az) + bytes_of(f.vx) + bytes_of(f.vy) +
                           bytes_of(f.vz) + bytes_of(f.ax) + bytes_of(f.ay) + bytes_of(f.az);
  c.parts = {{"store", store},
             {"list", slots},
             {"history", history},
             {"begins", begins},
             {"flow", flow},
             {"kernel", force_buffer_bytes() + sim.records.bytes()},
             {"other", bytes_of(sim.ended_contacts)}};
  read_resident(c.resident, c.peak_resident);
  const huge_pages::Usage arena = huge_pages::usage();
  c.arena_in_use = arena.in_use;
  c.arena_resident = arena.resident;
#if defined(__GLIBC__)
  const struct mallinfo2 m = mallinfo2();
  c.heap_in_use = m.uordblks + m.hblkhd;
  c.heap_free = m.fordblks;
#endif
  return c;
}

}  // namespace plugflow

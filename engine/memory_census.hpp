#pragma once
// What a simulation holds in memory, part by part: the bytes of the arrays
// each part keeps between steps (capacity, not size), beside the process's
// resident memory now and at its peak. `plugflow run` prints it at the end
// of a run; bench/memory.sh records it beside the peak.
#include <cstddef>
#include <string>
#include <vector>

namespace plugflow {

class Simulation;

struct MemoryPart {
  std::string name;
  std::size_t bytes = 0;
};

struct MemoryCensus {
  std::vector<MemoryPart> parts;  // store, list slots, ..., in a fixed order
  std::size_t resident = 0;       // VmRSS of the process (0 where unknown)
  std::size_t peak_resident = 0;  // VmHWM
  std::size_t heap_in_use = 0, heap_free = 0;  // malloc's (glibc), for what the parts do not name
  std::size_t arena_in_use = 0, arena_resident = 0;  // huge_pages::usage()
  std::size_t held() const;       // sum of the parts
  // One line: "peak 101.6 MB (813 B/grain), now ...; held 612 B/grain: store 181, ..."
  std::string line(std::size_t grains) const;
};

MemoryCensus memory_census(const Simulation& sim);

}  // namespace plugflow

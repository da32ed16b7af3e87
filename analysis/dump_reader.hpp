#pragma once
// Streaming reader of dump.h5 (layout: io/h5md_writer.hpp). Opens the file
// read-only with SWMR read (H5F_ACC_RDONLY | H5F_ACC_SWMR_READ), so it works
// on finished dumps, dumps still being written and dumps of killed writers.
//
// Complete frames: the longest prefix of rows, over the elements a profile
// needs (position, velocity, id, virial, frozen), that every value, step and
// time dataset has and in which the steps of all elements agree, are >= 0 and
// strictly increase (the readers' rule of io/h5md_writer.hpp). Observables:
// the same rule over every field under /observables.
//
// read_frame() reads ONE frame into caller-owned buffers that are reused
// from frame to frame: memory stays O(grains), never O(dump).
//
// The dump carries no radius or mass: analyses take the SPEC 1 grain
// (diameter 1, mass 1).
//
// Every failure (missing or unreadable file, missing dataset, wrong shape)
// throws InputError naming the file and what was expected.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "engine/box.hpp"

namespace plugflow::analysis {

// One frame, rows in the dump's order for this frame (grains are re-sorted
// between frames: match across frames by id).
struct Frame {
  std::int64_t step = 0;
  double time = 0.0;
  std::vector<double> position;     // 3 per grain, wrapped into the box in x, y
  std::vector<double> velocity;     // 3 per grain
  std::vector<std::int64_t> id;     // 1 per grain
  std::vector<std::uint8_t> frozen; // 1 per grain
  std::vector<double> virial;       // 9 per grain: xx xy xz yx yy yz zx zy zz
};

// One observables time series, complete rows only.
struct ObservableSeries {
  std::vector<std::int64_t> steps;
  std::vector<double> times;
  std::vector<double> values;  // int64 fields converted to double
};

class DumpReader {
 public:
  // `path`: a run directory (reads path/dump.h5) or the dump file itself.
  explicit DumpReader(const std::string& path);
  ~DumpReader();
  DumpReader(DumpReader&&) noexcept;
  DumpReader& operator=(DumpReader&&) noexcept;
  DumpReader(const DumpReader&) = delete;
  DumpReader& operator=(const DumpReader&) = delete;

  const std::string& path() const;  // the dump file
  std::size_t n_grains() const;
  double lx() const;  // periodic box edges from /particles/grains/box/edges
  double ly() const;
  Box box() const;
  std::size_t frames() const;  // complete frames
  const std::vector<std::int64_t>& steps() const;  // of each complete frame
  const std::vector<double>& times() const;        // of each complete frame, tau

  // Reads complete frame k (< frames()) into f, resizing its buffers.
  void read_frame(std::size_t k, Frame& f) const;

  bool has_observable(const std::string& name) const;
  // Complete rows of /observables/<name>; InputError if the dump has none.
  ObservableSeries observable(const std::string& name) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace plugflow::analysis

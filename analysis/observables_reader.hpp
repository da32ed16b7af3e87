#pragma once
// Reads what a run wrote into DIR/dump.h5 (io/h5md_writer.hpp layout):
// observables time series and single frames of per-grain data. Every open is
// read-only with SWMR read, so it works on a dump whose writer is still
// running or was killed. Only complete rows / frames are returned (the
// readers' rule of io/h5md_writer.hpp, via H5mdWriter::complete_entries).
// Missing file, group or field: InputError naming the file and the field.
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace plugflow::analysis {

// Observables rows: step and time of every complete row, and the value
// column of each requested field (int64 fields converted to double).
struct ObservableTable {
  std::string path;  // the dump, for messages
  std::vector<std::int64_t> step;
  std::vector<double> time;
  std::map<std::string, std::vector<double>> values;

  std::size_t rows() const { return step.size(); }
  // The column of `name`; InputError if it was not read.
  const std::vector<double>& operator[](const std::string& name) const;
};

// Reads the complete rows of the named observables (names = the fields of
// engine/simulation.hpp Observables: "kinetic_translational", "angle_deg", ...).
ObservableTable read_observables(const std::string& dump_path, const std::vector<std::string>& names);

// Step and time of every complete frame of /particles/grains.
struct FrameIndex {
  std::vector<std::int64_t> step;
  std::vector<double> time;
  std::size_t frames() const { return step.size(); }
};
FrameIndex read_frame_index(const std::string& dump_path);

// One frame of per-grain data, in the frame's store order. Only the
// requested arrays are read (the others stay empty); frozen always is.
struct GrainFrame {
  std::int64_t step = 0;
  double time = 0;
  std::vector<double> position;  // 3 per grain, wrapped into the box
  std::vector<double> velocity;  // 3 per grain
  std::vector<std::uint8_t> frozen;
  std::size_t grains() const { return frozen.size(); }
  std::size_t mobile() const;
};
GrainFrame read_grain_frame(const std::string& dump_path, std::size_t frame, bool position, bool velocity);

// Number of mobile (not frozen) grains, from the first frame of the dump.
// InputError if the dump has no complete frame.
std::size_t mobile_grain_count(const std::string& dump_path);

}  // namespace plugflow::analysis

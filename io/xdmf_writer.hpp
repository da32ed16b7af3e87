#pragma once
// dump.xmf: an XDMF 2 description of dump.h5 so that ParaView opens the
// grains directly. One Polyvertex grid per frame in a temporal
// collection; geometry and attributes are HyperSlabs of the H5MD datasets
//   /particles/grains/position/value   Geometry XYZ
//   /particles/grains/velocity/value   Attribute velocity (Vector)
//   /particles/grains/omega/value      Attribute omega (Vector)
//   /particles/grains/id/value         Attribute id (Scalar)
// so it holds no data itself and is cheap to rewrite after every frame.
//
// In ParaView pick "XDMF Reader" (checked with ParaView 5.11: times, points,
// velocity, omega, id); the Xdmf3 readers do not read these HyperSlabs.
// ParaView opens HDF5 without SWMR: it reads a finished dump, not one whose
// writer is running or was killed (see io/h5md_writer.hpp).
#include <cstddef>
#include <string>
#include <vector>

namespace plugflow {

// Writes xmf_path for frame_times.size() frames of n_grains grains stored in
// h5_filename (as the .xmf refers to it: relative to the .xmf's folder, e.g.
// "dump.h5"). Written to xmf_path + ".tmp" and renamed over xmf_path, so a
// reader never sees a half-written file. Throws std::runtime_error on I/O
// failure.
void write_xdmf(const std::string& xmf_path, const std::string& h5_filename, std::size_t n_grains,
                const std::vector<double>& frame_times);

}  // namespace plugflow

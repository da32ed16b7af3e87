#pragma once
// Reader for the LAMMPS text dumps kept as reference data in tests/data/lammps
// (columns: id type xu yu zu vx vy vz omegax omegay omegaz fx fy fz).
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace plugflow::testing {

struct DumpFrame {
  long step = 0;
  std::map<long, std::vector<double>> atoms;  // id -> the 13 numbers after id
};

inline std::vector<DumpFrame> read_lammps_dump(const std::string& path) {
  std::ifstream in(path);
  std::vector<DumpFrame> frames;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("ITEM: TIMESTEP", 0) == 0) {
      frames.emplace_back();
      std::getline(in, line);
      frames.back().step = std::stol(line);
    } else if (line.rfind("ITEM: ATOMS", 0) == 0) {
      continue;
    } else if (!frames.empty() && line.find("ITEM") == std::string::npos) {
      std::istringstream fields(line);
      long id = 0;
      std::vector<double> v(13);
      if (!(fields >> id)) continue;
      bool ok = true;
      for (double& x : v) ok = ok && static_cast<bool>(fields >> x);
      if (ok) frames.back().atoms[id] = v;
    }
  }
  return frames;
}

}  // namespace plugflow::testing

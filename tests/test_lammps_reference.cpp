// Trajectories against LAMMPS pair_style gran/hooke/history + fix nve/sphere
// + fix freeze (SPEC 3: the same law at A = 0). Reference dumps and the
// script that regenerates them: tests/data/lammps/.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/scene_setup.hpp"
#include "io/lammps_data.hpp"
#include "io/scene_toml.hpp"
#include "lammps_dump.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {

struct Deviation {
  double worst = 0;  // max over frames and groups of max|ours - ref| / max|ref| in the group
  long at_step = 0;
  std::string group;
};

// Runs a reference case and compares every dump frame, quantity group by
// group (position, velocity, spin, force), each scaled by the group's largest
// reference magnitude in that frame.
Deviation compare_case(const std::string& name) {
  const std::string dir = std::string(PLUGFLOW_TEST_DATA) + "/lammps/" + name;
  const Scene scene = read_scene(dir + "/scene.toml").scene;
  LammpsData data = read_lammps_data(scene.lammps_data, scene.frozen_types);
  Simulation sim = simulation_from_grains(scene, std::move(data.grains), data.box);
  const std::vector<DumpFrame> frames = read_lammps_dump(dir + "/ref.dump");
  REQUIRE(frames.size() >= 2);
  sim.setup();
  Deviation dev;
  for (const DumpFrame& frame : frames) {
    while (sim.step < frame.step) sim.advance();
    const GrainStore& g = sim.grains;
    REQUIRE(frame.atoms.size() == g.size());
    const char* names[4] = {"position", "velocity", "spin", "force"};
    for (int group = 0; group < 4; ++group) {
      double scale = 0, diff = 0;
      for (std::size_t i = 0; i < g.size(); ++i) {
        const auto it = frame.atoms.find(static_cast<long>(g.id[i]));
        if (it == frame.atoms.end()) FAIL("grain id ", g.id[i], " missing from the LAMMPS frame at step ", frame.step);
        const std::vector<double>& ref = it->second;  // type xu yu zu vx vy vz wx wy wz fx fy fz
        const double ours[12] = {g.x[i] + g.image_x[i] * sim.box.lx, g.y[i] + g.image_y[i] * sim.box.ly, g.z[i],
                                 g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i], g.fx[i], g.fy[i], g.fz[i]};
        for (int k = 3 * group; k < 3 * group + 3; ++k) {
          scale = std::max(scale, std::fabs(ref[1 + k]));
          diff = std::max(diff, std::fabs(ours[k] - ref[1 + k]));
        }
      }
      const double relative = scale > 0 ? diff / scale : diff;
      if (relative > dev.worst) dev = {relative, frame.step, names[group]};
    }
  }
  MESSAGE(name << ": worst relative deviation " << dev.worst << " (" << dev.group << ", step " << dev.at_step << ")");
  return dev;
}

}  // namespace

// Two grains: the only difference from LAMMPS is the order of a few
// floating-point operations, so the trajectories agree to round-off
// (seen: 3e-16); SPEC 3 asks for 1e-9 over 1e4 steps.
TEST_CASE("lammps: oblique spinning pair that slides (gamma_t = 0)") { CHECK(compare_case("pair_oblique").worst < 1e-9); }
TEST_CASE("lammps: oblique spinning pair with tangential damping") {
  CHECK(compare_case("pair_oblique_damped").worst < 1e-9);
}
TEST_CASE("lammps: head-on pair") { CHECK(compare_case("pair_head_on").worst < 1e-9); }

// A grain bouncing and rolling on a frozen base across the periodic edge:
// LAMMPS evaluates periodic pairs against ghost images (x_j + L), which
// rounds differently from a minimum image; the stiff spring amplifies that
// 2e-15 to about 1e-11 per impact (seen: 3e-11). Tolerance 1e-9.
TEST_CASE("lammps: grain bouncing and rolling on a frozen base under tilted gravity") {
  CHECK(compare_case("base_roll").worst < 1e-9);
}

// 60 grains falling through periodic images onto a frozen base: many
// collisions amplify round-off (LAMMPS itself differs by ~1e-9 between its
// newton on and off settings on this case). Tolerance 1e-8 of each frame's
// largest magnitude over 5000 steps (seen: 1.4e-9, in the forces).
TEST_CASE("lammps: small pile falling through periodic images") {
  CHECK(compare_case("pile_periodic").worst < 1e-8);
}

// plugflow export-lammps (issue 5): a run's state as a LAMMPS data file that
// io/lammps_data reads back bit for bit and LAMMPS read_data accepts; a
// missing run directory or checkpoint is named (exit 2).
#include <doctest/doctest.h>

#include <cstdlib>
#include <filesystem>
#include <map>

#include "cli_runner.hpp"
#include "io/checkpoint.hpp"
#include "io/lammps_data.hpp"

using namespace plugflow;
using namespace plugflow::testing;
namespace fs = std::filesystem;

namespace {

// mini_chute without cohesion: base, pile, settle, tilt and a little flow.
const char* kScene = R"([box]
lx = 5.0
ly = 5.0
[base]
seed = 11
[pile]
count = 250
seed = 12
settle_time = 0.3
[gravity]
angle_deg = 24.0
[run]
steps = 400
[output]
dump_every = 200
thermo_every = 100
checkpoint_every = 0
checkpoint_minutes = 0
)";

struct Exported {
  ScratchDir dir;
  fs::path run;
  Exported() : run(dir.path / "run") {
    const std::string scene = dir.file("scene.toml", kScene);
    const CommandResult r = run_plugflow("run " + scene + " -o " + run.string() + " --threads 2");
    REQUIRE_MESSAGE(r.status == 0, r.output);
  }
};

// Grains by id, checked field by field against the checkpoint, bitwise.
void check_same_grains(const GrainStore& want, const GrainStore& got, bool spins) {
  REQUIRE(got.size() == want.size());
  std::map<std::int64_t, std::size_t> at;
  for (std::size_t i = 0; i < got.size(); ++i) at[got.id[i]] = i;
  REQUIRE(at.size() == got.size());
  std::size_t frozen = 0;
  for (std::size_t i = 0; i < want.size(); ++i) {
    REQUIRE(at.count(want.id[i]) == 1);
    const std::size_t j = at[want.id[i]];
    INFO("grain id " << want.id[i]);
    CHECK(got.x[j] == want.x[i]);
    CHECK(got.y[j] == want.y[i]);
    CHECK(got.z[j] == want.z[i]);
    CHECK(got.image_x[j] == want.image_x[i]);
    CHECK(got.image_y[j] == want.image_y[i]);
    CHECK(got.frozen[j] == want.frozen[i]);
    CHECK(got.type[j] == (want.frozen[i] ? 2 : 1));
    CHECK(got.radius[j] == want.radius[i]);
    if (want.frozen[i]) {
      ++frozen;
      continue;  // exported at rest: fix freeze holds them there anyway
    }
    CHECK(got.vx[j] == want.vx[i]);
    CHECK(got.vy[j] == want.vy[i]);
    CHECK(got.vz[j] == want.vz[i]);
    if (spins) {
      CHECK(got.wx[j] == want.wx[i]);
      CHECK(got.wy[j] == want.wy[i]);
      CHECK(got.wz[j] == want.wz[i]);
    }
  }
  CHECK(frozen > 0);
  CHECK(frozen < want.size());
}

}  // namespace

TEST_CASE("export-lammps: the newest checkpoint, read back bitwise by io/lammps_data") {
  Exported e;
  const std::string data = (e.dir.path / "state.data").string();
  const CommandResult r = run_plugflow("export-lammps " + e.run.string() + " -o " + data);
  REQUIRE_MESSAGE(r.status == 0, r.output);
  const CheckpointState ckpt = read_checkpoint(list_checkpoints(e.run.string()).front());
  const LammpsData back = read_lammps_data(data, {2});
  CHECK(back.box.lx == ckpt.box.lx);
  CHECK(back.box.ly == ckpt.box.ly);
  CHECK(back.xlo == 0.0);
  CHECK(back.ylo == 0.0);
  check_same_grains(ckpt.grains, back.grains, true);
  for (std::size_t i = 0; i < back.grains.size(); ++i) {
    CHECK(back.zlo < back.grains.z[i]);
    CHECK(back.grains.z[i] < back.zhi);
  }

  SUBCASE("a scene reads it as [initial] lammps_data and runs it") {
    const std::string scene = e.dir.file("again.toml", "[initial]\nlammps_data = \"state.data\"\nfrozen_types = [2]\n"
                                                       "[gravity]\nangle_deg = 24.0\n[run]\nsteps = 10\n"
                                                       "[output]\ndump_every = 0\ncheckpoint_minutes = 0\n");
    const CommandResult again = run_plugflow("run " + scene + " -o " + (e.dir.path / "again").string());
    CHECK_MESSAGE(again.status == 0, again.output);
  }

  SUBCASE("--frame last: the last dump frame (the same state at the end of the run)") {
    const std::string last = (e.dir.path / "last.data").string();
    const CommandResult l = run_plugflow("export-lammps " + e.run.string() + " -o " + last + " --frame last");
    REQUIRE_MESSAGE(l.status == 0, l.output);
    check_same_grains(ckpt.grains, read_lammps_data(last, {2}).grains, true);
  }

  SUBCASE("LAMMPS read_data accepts it (skipped without lmp)") {
    if (std::system("command -v lmp > /dev/null 2>&1") != 0) {
      MESSAGE("lmp not installed: LAMMPS read_data not checked");
      return;
    }
    e.dir.file("in.lmp", "units lj\natom_style sphere\nboundary p p f\ncomm_modify vel yes\nread_data state.data\n"
                         "variable n equal atoms\nprint \"ATOMS ${n}\"\n");
    const CommandResult l = run_binary("cd " + e.dir.path.string() + " && lmp", "-in in.lmp -log none");
    CHECK_MESSAGE(l.status == 0, l.output);
    CHECK(l.output.find("ATOMS " + std::to_string(ckpt.grains.size())) != std::string::npos);
  }
}

TEST_CASE("export-lammps: missing run directory, checkpoint or dump is exit 2, named") {
  ScratchDir dir;
  const std::string out = (dir.path / "x.data").string();
  CommandResult r = run_plugflow("export-lammps " + (dir.path / "nope").string() + " -o " + out);
  CHECK(r.status == 2);
  CHECK(r.stderr_text.find((dir.path / "nope").string()) != std::string::npos);
  CHECK(r.stderr_text.find("no such run directory") != std::string::npos);

  r = run_plugflow("export-lammps " + dir.path.string() + " -o " + out);
  CHECK(r.status == 2);
  CHECK(r.stderr_text.find("checkpoints: no checkpoint") != std::string::npos);

  r = run_plugflow("export-lammps " + dir.path.string() + " -o " + out + " --frame last");
  CHECK(r.status == 2);
  CHECK(r.stderr_text.find("dump.h5") != std::string::npos);

  r = run_plugflow("export-lammps " + dir.path.string() + " -o " + out + " --frame middle");
  CHECK(r.status == 2);
  CHECK(r.stderr_text.find("--frame middle") != std::string::npos);
  CHECK(!fs::exists(out));
}

// dump.h5 (H5MD) and dump.xmf: layout, bitwise round trip, crash safety
// under SIGKILL, resume by reopen(), and the XDMF description.
#include <doctest/doctest.h>
#include <hdf5.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#include <algorithm>
#include <bit>
#include <functional>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "engine/simulation.hpp"
#include "io/build_info.hpp"
#include "io/h5md_writer.hpp"
#include "io/input_error.hpp"
#include "io/xdmf_writer.hpp"
#include "cli_runner.hpp"

namespace fs = std::filesystem;
using plugflow::Box;
using plugflow::GrainStore;
using plugflow::H5mdWriter;
using plugflow::Observables;

namespace {

using plugflow::testing::ScratchDir;

const char* kElements[] = {"position", "velocity", "omega", "id", "image", "virial", "frozen"};

// Observables fields in the order the test fills them (member, name).
struct ObsField {
  const char* name;
  double Observables::*f64;
  std::int64_t Observables::*i64;
};
const ObsField kObs[] = {
    {"angle_deg", &Observables::angle_deg, nullptr},
    {"kinetic_translational", &Observables::kinetic_translational, nullptr},
    {"kinetic_rotational", &Observables::kinetic_rotational, nullptr},
    {"potential_gravity", &Observables::potential_gravity, nullptr},
    {"energy_normal_spring", &Observables::energy_normal_spring, nullptr},
    {"energy_tangential_spring", &Observables::energy_tangential_spring, nullptr},
    {"energy_cohesion", &Observables::energy_cohesion, nullptr},
    {"contacts", nullptr, &Observables::contacts},
    {"neighbour_builds", nullptr, &Observables::neighbour_builds},
    {"max_overlap", &Observables::max_overlap, nullptr},
    {"work_gravity", &Observables::work_gravity, nullptr},
    {"work_normal_spring", &Observables::work_normal_spring, nullptr},
    {"work_tangential", &Observables::work_tangential, nullptr},
    {"work_cohesion", &Observables::work_cohesion, nullptr},
    {"dissipation_normal", &Observables::dissipation_normal, nullptr},
    {"dissipation_friction", &Observables::dissipation_friction, nullptr},
    {"budget_residual", &Observables::budget_residual, nullptr},
};

// ---- deterministic frame content (mirrored in kCheckScript below): every
// value is exactly representable, so C++ and numpy agree bit for bit.
double pos(std::int64_t f, std::size_t i, int c) { return f * 65536.0 + static_cast<double>(i) * 4.0 + c + 0.5; }
std::int64_t grain_id(std::int64_t f, std::size_t i, std::size_t n) {
  return 1 + static_cast<std::int64_t>((i + 7 * static_cast<std::size_t>(f)) % n);
}

struct Frame {
  GrainStore grains;
  std::vector<double> virial;
};

// `salt` changes every value, so frames written after a resume are told apart.
Frame make_frame(std::int64_t f, std::size_t n, std::int64_t salt = 0) {
  Frame fr;
  GrainStore& g = fr.grains;
  g.resize(n);
  const std::int64_t k = f + salt;
  for (std::size_t i = 0; i < n; ++i) {
    g.x[i] = pos(k, i, 0);
    g.y[i] = pos(k, i, 1);
    g.z[i] = pos(k, i, 2);
    g.vx[i] = -pos(k, i, 0) + 0.25;
    g.vy[i] = -pos(k, i, 1) + 0.25;
    g.vz[i] = -pos(k, i, 2) + 0.25;
    g.wx[i] = pos(k, i, 0) * 0.125;
    g.wy[i] = pos(k, i, 1) * 0.125;
    g.wz[i] = pos(k, i, 2) * 0.125;
    g.id[i] = grain_id(k, i, n);
    g.image_x[i] = static_cast<std::int32_t>(k - static_cast<std::int64_t>(i));
    g.image_y[i] = static_cast<std::int32_t>(i % 5) - 2;
    g.frozen[i] = (i + static_cast<std::size_t>(k)) % 3 == 0 ? 1 : 0;
  }
  fr.virial.resize(9 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 9; ++c) fr.virial[9 * i + c] = k * 1024.0 + static_cast<double>(i) * 16.0 + c;
  return fr;
}

// Observables row r (steps 10 f, 10 f + 3, 10 f + 6 for frame f = r / 3).
std::int64_t obs_step(std::int64_t r) { return 10 * (r / 3) + 3 * (r % 3); }
Observables make_obs(std::int64_t r, std::int64_t salt = 0) {
  Observables o;
  o.step = obs_step(r);
  o.time = static_cast<double>(o.step) * 0.05;
  const std::int64_t v = r + salt;
  for (std::size_t k = 0; k < std::size(kObs); ++k) {
    if (kObs[k].f64 != nullptr)
      o.*kObs[k].f64 = static_cast<double>(v) * 32.0 + static_cast<double>(k) + 0.25;
    else
      o.*kObs[k].i64 = v * 32 + static_cast<std::int64_t>(k);
  }
  return o;
}

// ---- reading with the HDF5 C API

struct File {
  hid_t id = -1;
  File(const std::string& path, bool swmr) {
    // One read attempt: a SWMR reader otherwise retries a bad checksum for
    // minutes (it waits for a live writer); here the writer is dead.
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_metadata_read_attempts(fapl, 1);
    H5E_BEGIN_TRY { id = H5Fopen(path.c_str(), H5F_ACC_RDONLY | (swmr ? H5F_ACC_SWMR_READ : 0u), fapl); }
    H5E_END_TRY;
    H5Pclose(fapl);
  }
  ~File() {
    if (id >= 0) H5Fclose(id);
  }
  File(const File&) = delete;
  File& operator=(const File&) = delete;
};

std::vector<hsize_t> dims_of(hid_t file, const std::string& name) {
  const hid_t ds = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  REQUIRE_MESSAGE(ds >= 0, "cannot open " << name);
  const hid_t space = H5Dget_space(ds);
  std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(space)));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  H5Sclose(space);
  H5Dclose(ds);
  return dims;
}

template <class T>
std::vector<T> read_all(hid_t file, const std::string& name, hid_t type) {
  const hid_t ds = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  REQUIRE_MESSAGE(ds >= 0, "cannot open " << name);
  const hid_t space = H5Dget_space(ds);
  std::vector<T> out(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space)));
  if (!out.empty()) REQUIRE(H5Dread(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0);
  H5Sclose(space);
  H5Dclose(ds);
  return out;
}

hid_t native(double) { return H5T_NATIVE_DOUBLE; }
hid_t native(std::int64_t) { return H5T_NATIVE_INT64; }
hid_t native(std::int32_t) { return H5T_NATIVE_INT32; }
hid_t native(std::uint8_t) { return H5T_NATIVE_UINT8; }

template <class T>
std::vector<T> read_all(hid_t file, const std::string& name) {
  return read_all<T>(file, name, native(T{}));
}

// The readers' rule: complete entries = min over the series of len(step).
std::size_t complete_frames(hid_t file) {
  std::size_t n = std::numeric_limits<std::size_t>::max();
  for (const char* e : kElements)
    n = std::min<std::size_t>(n, dims_of(file, std::string("/particles/grains/") + e + "/step")[0]);
  return n;
}
std::size_t complete_rows(hid_t file) {
  std::size_t n = std::numeric_limits<std::size_t>::max();
  for (const ObsField& o : kObs)
    n = std::min<std::size_t>(n, dims_of(file, std::string("/observables/") + o.name + "/step")[0]);
  return n;
}

template <class T>
bool same_bits(const T* a, const T* b, std::size_t count) {
  return std::memcmp(a, b, count * sizeof(T)) == 0;
}

// Checks frames [0, frames) of the file against make_frame(f + salt_of(f)),
// and steps 10 f, times 0.5 f.
template <class Salt>
void check_frames(hid_t file, std::size_t n, std::size_t frames, Salt salt_of) {
  const auto position = read_all<double>(file, "/particles/grains/position/value");
  const auto velocity = read_all<double>(file, "/particles/grains/velocity/value");
  const auto omega = read_all<double>(file, "/particles/grains/omega/value");
  const auto id = read_all<std::int64_t>(file, "/particles/grains/id/value");
  const auto image = read_all<std::int32_t>(file, "/particles/grains/image/value");
  const auto virial = read_all<double>(file, "/particles/grains/virial/value");
  const auto frozen = read_all<std::uint8_t>(file, "/particles/grains/frozen/value");
  REQUIRE(position.size() >= 3 * n * frames);
  REQUIRE(id.size() >= n * frames);
  REQUIRE(virial.size() >= 9 * n * frames);
  for (const char* e : kElements) {
    const auto step = read_all<std::int64_t>(file, std::string("/particles/grains/") + e + "/step");
    const auto time = read_all<double>(file, std::string("/particles/grains/") + e + "/time");
    REQUIRE(step.size() >= frames);
    REQUIRE(time.size() >= frames);
    for (std::size_t f = 0; f < frames; ++f) {
      CHECK(step[f] == static_cast<std::int64_t>(10 * f));
      CHECK(time[f] == 0.5 * static_cast<double>(f));
    }
  }
  for (std::size_t f = 0; f < frames; ++f) {
    const Frame want = make_frame(static_cast<std::int64_t>(f), n, salt_of(f));
    const GrainStore& g = want.grains;
    std::vector<double> p(3 * n), v(3 * n), w(3 * n);
    std::vector<std::int32_t> im(3 * n);
    for (std::size_t i = 0; i < n; ++i) {
      p[3 * i] = g.x[i], p[3 * i + 1] = g.y[i], p[3 * i + 2] = g.z[i];
      v[3 * i] = g.vx[i], v[3 * i + 1] = g.vy[i], v[3 * i + 2] = g.vz[i];
      w[3 * i] = g.wx[i], w[3 * i + 1] = g.wy[i], w[3 * i + 2] = g.wz[i];
      im[3 * i] = g.image_x[i], im[3 * i + 1] = g.image_y[i], im[3 * i + 2] = 0;
    }
    INFO("frame " << f);
    CHECK(same_bits(p.data(), position.data() + 3 * n * f, 3 * n));
    CHECK(same_bits(v.data(), velocity.data() + 3 * n * f, 3 * n));
    CHECK(same_bits(w.data(), omega.data() + 3 * n * f, 3 * n));
    CHECK(same_bits(g.id.data(), id.data() + n * f, n));
    CHECK(same_bits(im.data(), image.data() + 3 * n * f, 3 * n));
    CHECK(same_bits(want.virial.data(), virial.data() + 9 * n * f, 9 * n));
    CHECK(same_bits(g.frozen.data(), frozen.data() + n * f, n));
  }
}

template <class Salt>
void check_rows(hid_t file, std::size_t rows, Salt salt_of) {
  for (std::size_t k = 0; k < std::size(kObs); ++k) {
    const std::string base = std::string("/observables/") + kObs[k].name;
    const auto step = read_all<std::int64_t>(file, base + "/step");
    const auto time = read_all<double>(file, base + "/time");
    REQUIRE(step.size() >= rows);
    REQUIRE(time.size() >= rows);
    for (std::size_t r = 0; r < rows; ++r) {
      const Observables want = make_obs(static_cast<std::int64_t>(r), salt_of(r));
      INFO(base << " row " << r);
      CHECK(step[r] == want.step);
      CHECK(time[r] == want.time);
    }
    if (kObs[k].f64 != nullptr) {
      const auto value = read_all<double>(file, base + "/value");
      REQUIRE(value.size() >= rows);
      for (std::size_t r = 0; r < rows; ++r) {
        const double want = make_obs(static_cast<std::int64_t>(r), salt_of(r)).*kObs[k].f64;
        CHECK(same_bits(&want, &value[r], 1));
      }
    } else {
      const auto value = read_all<std::int64_t>(file, base + "/value");
      REQUIRE(value.size() >= rows);
      for (std::size_t r = 0; r < rows; ++r)
        CHECK(value[r] == make_obs(static_cast<std::int64_t>(r), salt_of(r)).*kObs[k].i64);
    }
  }
}

const auto no_salt = [](std::size_t) { return std::int64_t{0}; };

bool have_h5py() { return std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") == 0; }

// Checks dumps with h5py: argv = mode (swmr|plain), n, then path:min_frames:min_rows...
const char* kCheckScript = R"PY(
import sys
import h5py
import numpy as np

mode, n = sys.argv[1], int(sys.argv[2])
elements = ["position", "velocity", "omega", "id", "image", "virial", "frozen"]
i = np.arange(n, dtype=np.int64)
for spec in sys.argv[3:]:
    path, min_frames, min_rows = spec.split(":")
    with h5py.File(path, "r", swmr=(mode == "swmr")) as f:
        g = f["particles/grains"]
        frames = min(len(g[e]["step"]) for e in elements)
        assert frames >= int(min_frames), (path, frames, min_frames)
        for e in elements:
            assert list(g[e]["step"][:frames]) == [10 * k for k in range(frames)], (path, e)
            assert np.array_equal(g[e]["time"][:frames], 0.5 * np.arange(frames)), (path, e)
        for k in range(frames):
            pos = k * 65536.0 + i[:, None] * 4.0 + np.arange(3)[None, :] + 0.5
            assert np.array_equal(g["position/value"][k], pos), (path, k)
            assert np.array_equal(g["velocity/value"][k], -pos + 0.25), (path, k)
            assert np.array_equal(g["omega/value"][k], pos * 0.125), (path, k)
            assert np.array_equal(g["id/value"][k], 1 + (i + 7 * k) % n), (path, k)
            image = np.stack([k - i, i % 5 - 2, 0 * i], axis=1)
            assert np.array_equal(g["image/value"][k], image), (path, k)
            virial = k * 1024.0 + i[:, None] * 16.0 + np.arange(9)[None, :]
            assert np.array_equal(g["virial/value"][k], virial), (path, k)
            assert np.array_equal(g["frozen/value"][k], ((i + k) % 3 == 0).astype(np.uint8)), (path, k)
        o = f["observables"]
        rows = min(len(o[name]["step"]) for name in o)
        assert rows >= int(min_rows), (path, rows, min_rows)
        r = np.arange(rows)
        assert np.array_equal(o["kinetic_translational/value"][:rows], r * 32.0 + 1 + 0.25), path
        assert np.array_equal(o["contacts/value"][:rows], r * 32 + 7), path
        assert np.array_equal(o["contacts/step"][:rows], 10 * (r // 3) + 3 * (r % 3)), path
        assert f["h5md"].attrs["version"].tolist() == [1, 1]
        print(path, frames, rows)
print("h5py ok")
)PY";

int run_h5py_check(const ScratchDir& dir, const std::string& mode, std::size_t n,
                   const std::vector<std::string>& specs) {
  const std::string script = dir.path_of("check_dump.py");
  std::ofstream(script) << kCheckScript;
  std::string cmd = "/usr/bin/python3 " + script + " " + mode + " " + std::to_string(n);
  for (const auto& s : specs) cmd += " " + s;
  cmd += " > " + dir.path_of("h5py.log") + " 2>&1";
  const int rc = std::system(cmd.c_str());
  std::ifstream log(dir.path_of("h5py.log"));
  std::stringstream text;
  text << log.rdbuf();
  if (rc != 0) MESSAGE("h5py check output:\n" << text.str());
  return rc == 0 && text.str().find("h5py ok") != std::string::npos ? 0 : 1;
}

// Writes `frames` frames (steps 10 f) with three observables rows before each.
void write_run(H5mdWriter& w, std::size_t n, std::int64_t first, std::int64_t frames, std::int64_t salt = 0) {
  for (std::int64_t f = first; f < first + frames; ++f) {
    for (std::int64_t r = 3 * f; r < 3 * f + 3; ++r) w.write_observables(make_obs(r, salt));
    const Frame fr = make_frame(f + salt, n);
    w.write_frame(10 * f, 0.5 * static_cast<double>(f), fr.grains, fr.virial);
  }
}

std::string read_attr_string(hid_t obj, const char* name) {
  const hid_t attr = H5Aopen(obj, name, H5P_DEFAULT);
  REQUIRE(attr >= 0);
  const hid_t type = H5Aget_type(attr);
  std::string out(H5Tget_size(type), '\0');
  REQUIRE(H5Aread(attr, type, out.data()) >= 0);
  H5Tclose(type);
  H5Aclose(attr);
  return out.substr(0, out.find('\0'));
}

}  // namespace

TEST_CASE("h5md: layout, metadata and a bitwise round trip") {
  ScratchDir dir;
  const std::string path = dir.path_of("dump.h5");
  const std::size_t n = 37;
  const Box box{40.0, 10.5};

  // Random bit patterns (NaNs, infinities, subnormals, -0) must survive.
  std::mt19937_64 rng(12345);
  const auto random_double = [&rng] { return std::bit_cast<double>(rng()); };
  std::vector<Frame> frames;
  std::vector<Observables> rows;
  {
    H5mdWriter w(path, box, n);
    CHECK(w.frames() == 0);
    CHECK(w.n_grains() == n);
    for (int f = 0; f < 3; ++f) {
      Frame fr = make_frame(f, n);
      GrainStore& g = fr.grains;
      for (auto* field : {&g.x, &g.y, &g.z, &g.vx, &g.vy, &g.vz, &g.wx, &g.wy, &g.wz})
        for (double& v : *field) v = random_double();
      for (double& v : fr.virial) v = random_double();
      for (auto& v : g.id) v = static_cast<std::int64_t>(rng());
      for (auto& v : g.image_x) v = static_cast<std::int32_t>(rng());
      for (auto& v : g.image_y) v = static_cast<std::int32_t>(rng());
      for (auto& v : g.frozen) v = static_cast<std::uint8_t>(rng() & 1);
      for (int r = 0; r < 5; ++r) {
        Observables o;
        o.step = 100 * f + 20 * r;
        o.time = random_double();
        for (const ObsField& field : kObs) {
          if (field.f64 != nullptr) o.*field.f64 = random_double();
          else o.*field.i64 = static_cast<std::int64_t>(rng());
        }
        w.write_observables(o);
        rows.push_back(o);
      }
      w.write_frame(100 * f + 7, 0.125 * f, fr.grains, fr.virial);
      frames.push_back(std::move(fr));
    }
    CHECK(w.frames() == 3);
    CHECK(w.frame_times() == std::vector<double>{0.0, 0.125, 0.25});
    // The same step again is skipped; an earlier one is refused.
    w.write_frame(207, 9.0, frames[0].grains, frames[0].virial);
    CHECK(w.frames() == 3);
    CHECK_THROWS_AS(w.write_frame(106, 9.0, frames[0].grains, frames[0].virial), std::invalid_argument);
    CHECK_THROWS_AS(w.write_frame(300, 9.0, frames[0].grains, std::vector<double>(3)), std::invalid_argument);
    GrainStore wrong = make_frame(0, n + 1).grains;
    CHECK_THROWS_AS(w.write_frame(300, 9.0, wrong, std::vector<double>(9 * (n + 1))), std::invalid_argument);
    Observables early;
    early.step = 3;
    CHECK_THROWS_AS(w.write_observables(early), std::invalid_argument);
    CHECK(w.observable_rows() == 15);
  }

  {
    File swmr(path, true);  // SWMR read works on a finished dump too
    CHECK(swmr.id >= 0);
  }
  File file(path, false);  // closed cleanly: a plain open works
  REQUIRE(file.id >= 0);
  // /h5md
  {
    const hid_t h5md = H5Gopen2(file.id, "/h5md", H5P_DEFAULT);
    REQUIRE(h5md >= 0);
    const hid_t attr = H5Aopen(h5md, "version", H5P_DEFAULT);
    int version[2] = {0, 0};
    REQUIRE(H5Aread(attr, H5T_NATIVE_INT, version) >= 0);
    CHECK(version[0] == 1);
    CHECK(version[1] == 1);
    H5Aclose(attr);
    H5Gclose(h5md);
    const hid_t author = H5Gopen2(file.id, "/h5md/author", H5P_DEFAULT);
    CHECK(read_attr_string(author, "name") == "plugflow");
    H5Gclose(author);
    const hid_t creator = H5Gopen2(file.id, "/h5md/creator", H5P_DEFAULT);
    CHECK(read_attr_string(creator, "name") == "plugflow");
    CHECK(read_attr_string(creator, "version") == plugflow::build_stamp());
    H5Gclose(creator);
  }
  // box
  {
    const hid_t g = H5Gopen2(file.id, "/particles/grains/box", H5P_DEFAULT);
    REQUIRE(g >= 0);
    int dimension = 0;
    const hid_t a = H5Aopen(g, "dimension", H5P_DEFAULT);
    REQUIRE(H5Aread(a, H5T_NATIVE_INT, &dimension) >= 0);
    H5Aclose(a);
    CHECK(dimension == 3);
    const hid_t b = H5Aopen(g, "boundary", H5P_DEFAULT);
    const hid_t type = H5Aget_type(b);
    const std::size_t width = H5Tget_size(type);
    std::string raw(3 * width, '\0');
    REQUIRE(H5Aread(b, type, raw.data()) >= 0);
    H5Tclose(type);
    H5Aclose(b);
    H5Gclose(g);
    CHECK(std::string(raw.c_str()) == "periodic");
    CHECK(std::string(raw.c_str() + width) == "periodic");
    CHECK(std::string(raw.c_str() + 2 * width) == "none");
    CHECK(read_all<double>(file.id, "/particles/grains/box/edges") == std::vector<double>{40.0, 10.5, 0.0});
  }
  // shapes
  CHECK(dims_of(file.id, "/particles/grains/position/value") == std::vector<hsize_t>{3, n, 3});
  CHECK(dims_of(file.id, "/particles/grains/velocity/value") == std::vector<hsize_t>{3, n, 3});
  CHECK(dims_of(file.id, "/particles/grains/omega/value") == std::vector<hsize_t>{3, n, 3});
  CHECK(dims_of(file.id, "/particles/grains/id/value") == std::vector<hsize_t>{3, n});
  CHECK(dims_of(file.id, "/particles/grains/image/value") == std::vector<hsize_t>{3, n, 3});
  CHECK(dims_of(file.id, "/particles/grains/virial/value") == std::vector<hsize_t>{3, n, 9});
  CHECK(dims_of(file.id, "/particles/grains/frozen/value") == std::vector<hsize_t>{3, n});
  CHECK(complete_frames(file.id) == 3);
  CHECK(complete_rows(file.id) == 15);
  const H5mdWriter::Entries entries = H5mdWriter::complete_entries(path);
  CHECK(entries.frames == 3);
  CHECK(entries.observable_rows == 15);
  for (const char* e : kElements) {
    const std::string base = std::string("/particles/grains/") + e;
    CHECK(read_all<std::int64_t>(file.id, base + "/step") == std::vector<std::int64_t>{7, 107, 207});
    CHECK(read_all<double>(file.id, base + "/time") == std::vector<double>{0.0, 0.125, 0.25});
  }
  // values, bit for bit
  const auto position = read_all<double>(file.id, "/particles/grains/position/value");
  const auto velocity = read_all<double>(file.id, "/particles/grains/velocity/value");
  const auto omega = read_all<double>(file.id, "/particles/grains/omega/value");
  const auto id = read_all<std::int64_t>(file.id, "/particles/grains/id/value");
  const auto image = read_all<std::int32_t>(file.id, "/particles/grains/image/value");
  const auto virial = read_all<double>(file.id, "/particles/grains/virial/value");
  const auto frozen = read_all<std::uint8_t>(file.id, "/particles/grains/frozen/value");
  for (std::size_t f = 0; f < 3; ++f) {
    const GrainStore& g = frames[f].grains;
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t at = 3 * (n * f + i);
      CHECK(same_bits(&g.x[i], &position[at], 1));
      CHECK(same_bits(&g.y[i], &position[at + 1], 1));
      CHECK(same_bits(&g.z[i], &position[at + 2], 1));
      CHECK(same_bits(&g.vx[i], &velocity[at], 1));
      CHECK(same_bits(&g.vy[i], &velocity[at + 1], 1));
      CHECK(same_bits(&g.vz[i], &velocity[at + 2], 1));
      CHECK(same_bits(&g.wx[i], &omega[at], 1));
      CHECK(same_bits(&g.wy[i], &omega[at + 1], 1));
      CHECK(same_bits(&g.wz[i], &omega[at + 2], 1));
      CHECK(g.image_x[i] == image[at]);
      CHECK(g.image_y[i] == image[at + 1]);
      CHECK(image[at + 2] == 0);
      CHECK(g.id[i] == id[n * f + i]);
      CHECK(g.frozen[i] == frozen[n * f + i]);
    }
    CHECK(same_bits(frames[f].virial.data(), &virial[9 * n * f], 9 * n));
  }
  for (std::size_t k = 0; k < std::size(kObs); ++k) {
    const std::string base = std::string("/observables/") + kObs[k].name;
    const auto step = read_all<std::int64_t>(file.id, base + "/step");
    const auto time = read_all<double>(file.id, base + "/time");
    REQUIRE(step.size() == rows.size());
    for (std::size_t r = 0; r < rows.size(); ++r) {
      CHECK(step[r] == rows[r].step);
      CHECK(same_bits(&time[r], &rows[r].time, 1));
    }
    if (kObs[k].f64 != nullptr) {
      const auto value = read_all<double>(file.id, base + "/value");
      for (std::size_t r = 0; r < rows.size(); ++r) CHECK(same_bits(&value[r], &(rows[r].*kObs[k].f64), 1));
    } else {
      const auto value = read_all<std::int64_t>(file.id, base + "/value");
      for (std::size_t r = 0; r < rows.size(); ++r) CHECK(value[r] == rows[r].*kObs[k].i64);
    }
  }
}

TEST_CASE("h5md: observables are batched and reach the file at flush") {
  ScratchDir dir;
  const std::string path = dir.path_of("dump.h5");
  H5mdWriter w(path, Box{}, 4);
  for (std::int64_t r = 0; r < 300; ++r) w.write_observables(make_obs(r));
  CHECK(w.observable_rows() == 300);
  {
    File file(path, true);
    REQUIRE(file.id >= 0);
    CHECK(complete_rows(file.id) == 256);  // one full batch so far
  }
  w.flush();
  {
    File file(path, true);
    REQUIRE(file.id >= 0);
    CHECK(complete_rows(file.id) == 300);
    check_rows(file.id, 300, no_salt);
  }
  w.close();
  CHECK(w.frames() == 0);
  File file(path, false);
  CHECK(file.id >= 0);
}

// Forks a child that writes frames of n grains to path (three observables
// rows before each) until the parent SIGKILLs it, `delay_us` after it
// reported frame `reported` done (reported < 0: delay_us after the fork);
// then checks what is on disk. With resume_step >= 0 the child first
// resumes the dump with reopen(path, resume_step), so the kill may also
// land in the cut. Returns the last frame reported done; sets *partial if
// the kill left a frame or rows partly written (datasets of unequal length).
int kill_during_writes(const std::string& path, std::size_t n, int reported, int delay_us, bool* partial,
                       std::int64_t resume_step = -1) {
  int fds[2];
  REQUIRE(pipe(fds) == 0);
  const pid_t pid = fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    close(fds[0]);
#ifdef __linux__
    prctl(PR_SET_PDEATHSIG, SIGKILL);
#endif
    try {
      H5mdWriter w = resume_step >= 0 ? H5mdWriter::reopen(path, resume_step) : H5mdWriter(path, Box{}, n);
      for (auto f = static_cast<std::int64_t>(w.frames()); f < 100000; ++f) {
        for (auto r = static_cast<std::int64_t>(w.observable_rows()); r < 3 * f; ++r)
          w.write_observables(make_obs(r));
        write_run(w, n, f, 1);
        const std::int32_t done = static_cast<std::int32_t>(f);
        if (write(fds[1], &done, sizeof done) != sizeof done) _exit(4);
      }
    } catch (...) {
      _exit(3);
    }
    _exit(0);
  }
  close(fds[1]);
  std::int32_t last = -1;
  bool child_alive = true;
  while (last < reported) {
    std::int32_t got = 0;
    if (read(fds[0], &got, sizeof got) != sizeof got) {
      child_alive = false;
      break;
    }
    last = got;
  }
  const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(delay_us);
  while (std::chrono::steady_clock::now() < until) {
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  close(fds[0]);
  INFO(path << ": killed " << delay_us << " us after frame " << last);
  REQUIRE(child_alive);
  REQUIRE(WIFSIGNALED(status));
  CHECK(WTERMSIG(status) == SIGKILL);
  *partial = false;
  if (reported < 0 && resume_step < 0 && !fs::exists(path)) return -1;  // killed while creating it
  if (const char* keep = std::getenv("PLUGFLOW_H5MD_KEEP"))  // the last killed dump, for a post-mortem
    fs::copy_file(path, keep, fs::copy_options::overwrite_existing);

  File file(path, true);
  REQUIRE_MESSAGE(file.id >= 0, "the dump does not open (SWMR read) after the kill");
  // The full rule; the simple one (min len(step)) agrees unless the kill
  // hit reopen()'s cut.
  const H5mdWriter::Entries entries = H5mdWriter::complete_entries(path);
  const std::size_t frames = entries.frames, rows = entries.observable_rows;
  if (resume_step < 0) {
    CHECK(complete_frames(file.id) == frames);
    CHECK(complete_rows(file.id) == rows);
  } else if (complete_frames(file.id) != frames || complete_rows(file.id) != rows) {
    MESSAGE("a kill during the cut: min len(step) says " << complete_frames(file.id) << " frames, "
                                                         << complete_rows(file.id) << " rows; the full rule "
                                                         << frames << ", " << rows);
  }
  // Every frame reported done had been flushed.
  CHECK(frames >= static_cast<std::size_t>(last + 1));
  CHECK(rows >= 3 * static_cast<std::size_t>(last + 1));
  if (resume_step < 0) CHECK(rows <= 3 * frames + 3);
  check_frames(file.id, n, frames, no_salt);
  check_rows(file.id, rows, no_salt);

  // The same dump, flag cleared, for plain readers.
  const std::string plain_path = path + ".plain.h5";
  fs::copy_file(path, plain_path, fs::copy_options::overwrite_existing);
  H5mdWriter::clear_crash_flags(plain_path);
  {
    File plain(plain_path, false);
    REQUIRE_MESSAGE(plain.id >= 0, "the dump does not open (plain) after clear_crash_flags");
    if (resume_step < 0) {
      CHECK(complete_frames(plain.id) == frames);
      CHECK(complete_rows(plain.id) == rows);
    }
    check_frames(plain.id, n, frames, no_salt);
    check_rows(plain.id, rows, no_salt);
  }
  fs::remove(plain_path);

  *partial = false;
  for (const char* e : kElements)
    for (const char* d : {"value", "step", "time"})
      *partial = *partial || dims_of(file.id, std::string("/particles/grains/") + e + "/" + d)[0] != frames;
  for (const ObsField& o : kObs)
    for (const char* d : {"value", "step", "time"})
      *partial = *partial || dims_of(file.id, std::string("/observables/") + o.name + "/" + d)[0] != rows;
  return last;
}

TEST_CASE("h5md: a SIGKILLed writer leaves every complete frame readable") {
  ScratchDir dir;
  const std::size_t n = 3000;  // about 1 ms a frame
  // (frames reported before the kill, extra delay in microseconds): the
  // delays spread the kill over every phase of writing the next frame.
  const std::pair<int, int> schedule[] = {{0, 0}, {1, 40}, {2, 150}, {2, 350}, {3, 600},
                                          {4, 900}, {5, 1300}, {7, 2000}, {3, 80}, {6, 250}};
  std::vector<std::string> specs;
  int partial_count = 0, trial = 0;
  for (const auto& [reported, delay_us] : schedule) {
    const std::string path = dir.path_of("crash" + std::to_string(trial++) + ".h5");
    bool partial = false;
    const int last = kill_during_writes(path, n, reported, delay_us, &partial);
    partial_count += partial ? 1 : 0;
    specs.push_back(path + ":" + std::to_string(last + 1) + ":" + std::to_string(3 * (last + 1)));
  }
  MESSAGE(partial_count << " of " << std::size(schedule)
                        << " kills left a partly written frame on disk (cut off by the step rule)");

  if (have_h5py()) {
    CHECK(run_h5py_check(dir, "swmr", n, specs) == 0);
    // Clearing the killed writer's flag lets plain readers open the dump.
    for (int t = 0; t < 3; ++t) {
      const std::string path = dir.path_of("crash" + std::to_string(t) + ".h5");
      H5mdWriter::clear_crash_flags(path);
      File plain(path, false);
      CHECK(plain.id >= 0);
    }
    CHECK(run_h5py_check(dir, "plain", n, {specs[0], specs[1], specs[2]}) == 0);
  } else {
    MESSAGE("h5py not available: skipped the h5py check");
  }
}

TEST_CASE("h5md: reopen cuts back to last_step and appends") {
  ScratchDir dir;
  const std::string path = dir.path_of("dump.h5");
  const std::size_t n = 11;
  {
    H5mdWriter w(path, Box{}, n);
    write_run(w, n, 0, 10);  // frames at steps 0..90, rows at steps 0..96
  }
  {
    // Resume from a checkpoint at step 45: frames 0..40 and rows 0..45 stay.
    H5mdWriter w = H5mdWriter::reopen(path, 45);
    CHECK(w.n_grains() == n);
    CHECK(w.frames() == 5);
    CHECK(w.observable_rows() == 14);  // rows at steps 0 3 6 10 ... 40 43
    CHECK(w.frame_times() == std::vector<double>{0.0, 0.5, 1.0, 1.5, 2.0});
    // A frame at the last kept step is skipped, an earlier one refused.
    const Frame again = make_frame(4, n);
    w.write_frame(40, 2.0, again.grains, again.virial);
    CHECK(w.frames() == 5);
    CHECK_THROWS_AS(w.write_frame(30, 1.5, again.grains, again.virial), std::invalid_argument);
    w.write_observables(make_obs(14, 1000));  // step 46
    write_run(w, n, 5, 4, 1000);                 // frames 5..8 again, with other values
    CHECK(w.frames() == 9);
  }
  const auto salt = [](std::size_t f) { return f >= 5 ? std::int64_t{1000} : std::int64_t{0}; };
  File file(path, false);
  REQUIRE(file.id >= 0);
  CHECK(complete_frames(file.id) == 9);
  CHECK(dims_of(file.id, "/particles/grains/position/value")[0] == 9);
  check_frames(file.id, n, 9, salt);
  CHECK(complete_rows(file.id) == 27);
  check_rows(file.id, 27, [](std::size_t r) { return r >= 14 ? std::int64_t{1000} : std::int64_t{0}; });
  for (const ObsField& o : kObs) {
    const auto step = read_all<std::int64_t>(file.id, std::string("/observables/") + o.name + "/step");
    CHECK(std::adjacent_find(step.begin(), step.end(), std::greater_equal<>()) == step.end());
  }
  for (const char* e : kElements) {
    const auto step = read_all<std::int64_t>(file.id, std::string("/particles/grains/") + e + "/step");
    CHECK(step.size() == 9);
    CHECK(std::adjacent_find(step.begin(), step.end(), std::greater_equal<>()) == step.end());
  }
}

TEST_CASE("h5md: reopen after a crash drops the partial frame and clears the flag") {
  ScratchDir dir;
  const std::string path = dir.path_of("dump.h5");
  const std::size_t n = 5;
  const pid_t pid = fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    // Child: four frames, then a fifth left half written, as a kill between
    // the value and the step writes leaves it, then SIGKILL in SWMR mode.
    {
      H5mdWriter w(path, Box{}, n);
      write_run(w, n, 0, 4);
    }
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl);
    if (f < 0 || H5Fstart_swmr_write(f) < 0) _exit(3);
    for (const char* e : {"position", "velocity"}) {
      const hid_t ds = H5Dopen2(f, (std::string("/particles/grains/") + e + "/value").c_str(), H5P_DEFAULT);
      const hsize_t dims[3] = {5, n, 3};
      if (H5Dset_extent(ds, dims) < 0) _exit(3);
      H5Dclose(ds);
    }
    // One step dataset extended too, its new entry never written.
    const hid_t ds = H5Dopen2(f, "/particles/grains/position/step", H5P_DEFAULT);
    const hsize_t dims[1] = {5};
    if (H5Dset_extent(ds, dims) < 0) _exit(3);
    H5Dclose(ds);
    H5Fflush(f, H5F_SCOPE_GLOBAL);
    raise(SIGKILL);
    _exit(5);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  REQUIRE(WIFSIGNALED(status));
  {
    File plain(path, false);
    CHECK(plain.id < 0);  // plain readers refuse a file still marked open for writing
    File swmr(path, true);
    REQUIRE(swmr.id >= 0);
    CHECK(dims_of(swmr.id, "/particles/grains/position/value")[0] == 5);
    CHECK(read_all<std::int64_t>(swmr.id, "/particles/grains/position/step").back() == -1);  // fill value
    CHECK(complete_frames(swmr.id) == 4);  // min over the elements of len(step)
  }
  {
    H5mdWriter w = H5mdWriter::reopen(path, std::numeric_limits<std::int64_t>::max());
    CHECK(w.frames() == 4);
    CHECK(w.observable_rows() == 12);
    write_run(w, n, 4, 2);
    CHECK(w.frames() == 6);
  }
  File file(path, false);  // closed normally now: a plain open works
  REQUIRE(file.id >= 0);
  CHECK(complete_frames(file.id) == 6);
  CHECK(dims_of(file.id, "/particles/grains/position/value")[0] == 6);
  check_frames(file.id, n, 6, no_salt);
  check_rows(file.id, 18, no_salt);
}

TEST_CASE("h5md: rows a killed cut left behind are not complete") {
  // A kill during reopen()'s cut can leave step rows that read -1 (the fill
  // value written by the shrink) inside the old extent. Made here by hand.
  ScratchDir dir;
  const std::string path = dir.path_of("dump.h5");
  const std::size_t n = 3;
  {
    H5mdWriter w(path, Box{}, n);
    write_run(w, n, 0, 6);
  }
  {
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl);
    REQUIRE(f >= 0);
    const std::int64_t cut[2] = {-1, -1};
    for (const char* e : {"position", "omega"}) {  // frames 4 and 5
      const hid_t ds = H5Dopen2(f, (std::string("/particles/grains/") + e + "/step").c_str(), H5P_DEFAULT);
      const hid_t space = H5Dget_space(ds);
      const hsize_t start[1] = {4}, count[1] = {2};
      H5Sselect_hyperslab(space, H5S_SELECT_SET, start, nullptr, count, nullptr);
      const hid_t mem = H5Screate_simple(1, count, nullptr);
      CHECK(H5Dwrite(ds, H5T_NATIVE_INT64, mem, space, H5P_DEFAULT, cut) >= 0);
      H5Sclose(mem);
      H5Sclose(space);
      H5Dclose(ds);
    }
    const hid_t ds = H5Dopen2(f, "/observables/contacts/step", H5P_DEFAULT);  // rows 10 and up
    std::vector<std::int64_t> steps(18, -1);
    for (std::int64_t r = 0; r < 10; ++r) steps[static_cast<std::size_t>(r)] = obs_step(r);
    CHECK(H5Dwrite(ds, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, steps.data()) >= 0);
    H5Dclose(ds);
    H5Fclose(f);
    H5Pclose(fapl);
  }
  {
    File file(path, false);
    REQUIRE(file.id >= 0);
    CHECK(complete_frames(file.id) == 6);  // min len(step) alone is fooled
  }
  const H5mdWriter::Entries entries = H5mdWriter::complete_entries(path);
  CHECK(entries.frames == 4);
  CHECK(entries.observable_rows == 10);
  {
    H5mdWriter w = H5mdWriter::reopen(path, std::numeric_limits<std::int64_t>::max());
    CHECK(w.frames() == 4);
    CHECK(w.observable_rows() == 10);
    for (std::int64_t r = 10; r < 12; ++r) w.write_observables(make_obs(r));
    write_run(w, n, 4, 2);
  }
  File file(path, false);
  REQUIRE(file.id >= 0);
  CHECK(complete_frames(file.id) == 6);
  check_frames(file.id, n, 6, no_salt);
  check_rows(file.id, 18, no_salt);
}

TEST_CASE("h5md: reopen refuses files that are not dumps") {
  ScratchDir dir;
  CHECK_THROWS_AS(H5mdWriter::reopen(dir.path_of("missing.h5"), 0), plugflow::InputError);
  std::ofstream(dir.path_of("text.h5")) << "not hdf5\n";
  CHECK_THROWS_AS(H5mdWriter::reopen(dir.path_of("text.h5"), 0), plugflow::InputError);
  {
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
    const hid_t f = H5Fcreate(dir.path_of("empty.h5").c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
    H5Fclose(f);
    H5Pclose(fapl);
  }
  try {
    H5mdWriter::reopen(dir.path_of("empty.h5"), 0);
    FAIL("no exception");
  } catch (const plugflow::InputError& e) {
    CHECK(std::string(e.what()).find("/particles/grains/position") != std::string::npos);
  }
}

TEST_CASE("h5md: xdmf describes every frame") {
  ScratchDir dir;
  const std::size_t n = 6;
  const std::string h5 = dir.path_of("dump.h5");
  const std::string xmf = dir.path_of("dump.xmf");
  H5mdWriter w(h5, Box{}, n);
  for (int f = 0; f < 3; ++f) {
    write_run(w, n, f, 1);
    plugflow::write_xdmf(xmf, "dump.h5", n, w.frame_times());
  }
  w.close();
  CHECK_FALSE(fs::exists(xmf + ".tmp"));
  std::ifstream in(xmf);
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string text = buffer.str();
  const auto count = [&text](const std::string& what) {
    std::size_t c = 0;
    for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++c;
    return c;
  };
  CHECK(count("CollectionType=\"Temporal\"") == 1);
  CHECK(count("<Grid Name=\"frame ") == 3);
  CHECK(count("TopologyType=\"Polyvertex\" NumberOfElements=\"6\"") == 3);
  CHECK(count("<Time Value=") == 3);
  CHECK(count("<Time Value=\"0.5\"/>") == 1);
  CHECK(count("GeometryType=\"XYZ\"") == 3);
  for (const char* e : {"position", "velocity", "omega", "id"})
    CHECK(count(std::string("dump.h5:/particles/grains/") + e + "/value</DataItem>") == 3);
  CHECK(count("Dimensions=\"3 6 3\"") == 9);
  CHECK(count("Dimensions=\"3 6\"") == 3);
  CHECK(count(">2 0 0 1 1 1 1 6 3<") == 3);  // frame 2's hyperslabs
  CHECK(count("Name=\"velocity\" AttributeType=\"Vector\"") == 3);
  CHECK(count("Name=\"omega\" AttributeType=\"Vector\"") == 3);
  CHECK(count("Name=\"id\" AttributeType=\"Scalar\"") == 3);

  if (std::system("command -v xmllint >/dev/null 2>&1") == 0)
    CHECK(std::system(("xmllint --noout " + xmf + " 2>/dev/null").c_str()) == 0);
  else
    MESSAGE("xmllint not available: skipped the well-formedness check");

  // Every HDF DataItem names a dataset of that shape, and every slab fits.
  if (have_h5py()) {
    const std::string script = dir.path_of("check_xmf.py");
    std::ofstream(script) << R"PY(
import os, sys, h5py
import xml.etree.ElementTree as ET
xmf = sys.argv[1]
root = ET.parse(xmf).getroot()
grids = root.findall("./Domain/Grid/Grid")
assert len(grids) == 3, len(grids)
slabs = 0
for slab in root.iter("DataItem"):
    if slab.get("ItemType") != "HyperSlab":
        continue
    sel, data = list(slab)
    name, path = data.text.strip().split(":")
    with h5py.File(os.path.join(os.path.dirname(xmf), name), "r") as f:
        shape = f[path].shape
    assert [int(x) for x in data.get("Dimensions").split()] == list(shape), (path, shape)
    v = [int(x) for x in sel.text.split()]
    rank = len(shape)
    start, stride, count = v[:rank], v[rank:2 * rank], v[2 * rank:]
    assert all(s + (c - 1) * t < d for s, t, c, d in zip(start, stride, count, shape)), (path, v)
    size = 1
    for x in slab.get("Dimensions").split():
        size *= int(x)
    want = 1
    for c in count:
        want *= c
    assert size == want, (path, v)
    slabs += 1
assert slabs == 12, slabs
print("xmf ok")
)PY";
    CHECK(std::system(("/usr/bin/python3 " + script + " " + xmf + " >/dev/null").c_str()) == 0);
  }
}

// Many kills at random moments, small and large frames. Not in the normal
// run (several seconds); run with
//   plugflow_tests -tc='h5md: kill stress' --no-skip   [PLUGFLOW_H5MD_KILLS=N]
TEST_CASE("h5md: kill stress" * doctest::skip()) {
  ScratchDir dir;
  const char* env = std::getenv("PLUGFLOW_H5MD_KILLS");
  const int kills = env != nullptr ? std::atoi(env) : 200;
  std::mt19937 rng(2024);
  int partial_count = 0;
  for (int t = 0; t < kills; ++t) {
    const std::size_t n = (t % 3 == 0) ? 4000 : (t % 3 == 1 ? 200 : 7);
    const int max_delay = n == 4000 ? 3000 : 600;
    int reported = static_cast<int>(rng() % 6);
    int delay = static_cast<int>(rng() % static_cast<unsigned>(max_delay));
    const std::string path = dir.path_of("stress" + std::to_string(n) + ".h5");
    // Every fourth kill resumes this size's dump from an earlier step
    // (half of those killed soon after the fork, in or near the cut).
    std::int64_t resume_step = -1;
    if (t % 8 == 5) {  // killed around the creation of a new dump
      std::error_code ec;
      fs::remove(path, ec);
      reported = -1;
      delay = static_cast<int>(rng() % 8000);
    } else if (t % 4 == 3 && fs::exists(path)) {
      resume_step = static_cast<std::int64_t>(rng() % 60);
      if (rng() % 2 == 0) {
        reported = -1;
        delay = static_cast<int>(rng() % 20000);
      }
    }
    bool partial = false;
    kill_during_writes(path, n, reported, delay, &partial, resume_step);
    partial_count += partial ? 1 : 0;
    if (t % 10 == 0) {  // reopen must recover it too
      H5mdWriter w = H5mdWriter::reopen(path, std::numeric_limits<std::int64_t>::max());
      const auto frames = static_cast<std::int64_t>(w.frames());
      for (auto r = static_cast<std::int64_t>(w.observable_rows()); r < 3 * frames; ++r)
        w.write_observables(make_obs(r));
      write_run(w, n, frames, 2);
      w.close();
      File file(path, false);
      REQUIRE(file.id >= 0);
      CHECK(complete_frames(file.id) == static_cast<std::size_t>(frames + 2));
      check_frames(file.id, n, static_cast<std::size_t>(frames + 2), no_salt);
      check_rows(file.id, static_cast<std::size_t>(3 * (frames + 2)), no_salt);
    }
  }
  MESSAGE(partial_count << " of " << kills << " kills left partly written datasets on disk");
}

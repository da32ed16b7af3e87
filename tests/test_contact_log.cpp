// contacts.h5 (the contact log): layout, bitwise round trip, resume by
// reopen(), crash safety under SIGKILL, and refusal of bad input.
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
#include <chrono>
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

#include "engine/force_loop.hpp"
#include "io/build_info.hpp"
#include "io/contact_log_writer.hpp"
#include "io/input_error.hpp"
#include "cli_runner.hpp"

namespace fs = std::filesystem;
using plugflow::ContactEnd;
using plugflow::ContactLogRows;
using plugflow::ContactLogWriter;
using plugflow::InputError;
using plugflow::read_contact_log;

namespace {

constexpr double kDt = 1e-4;

using plugflow::testing::ScratchDir;

// Row r of every test log (salt: a different log). Heights are awkward
// doubles (negative zero, subnormals, NaN payloads) to catch any conversion.
ContactEnd make_row(std::int64_t r, std::int64_t salt = 0) {
  ContactEnd e{};
  e.id_a = r + salt;
  e.id_b = 3 * r + 1 + (std::int64_t{1} << 40);
  e.begin_step = 5 * (r / 2);
  e.end_step = e.begin_step + r % 17 + 1;
  switch (r % 5) {
    case 0: e.begin_height = -0.0; break;
    case 1: e.begin_height = std::numeric_limits<double>::denorm_min() * static_cast<double>(r); break;
    case 2:  // a quiet NaN with a payload
      e.begin_height = std::bit_cast<double>(std::uint64_t{0x7ff8000000000000} | static_cast<std::uint64_t>(r));
      break;
    default: e.begin_height = 70.0 + 0.1 * static_cast<double>(r % 300) + static_cast<double>(salt); break;
  }
  e.end_height = std::bit_cast<double>(std::bit_cast<std::uint64_t>(1.0 + static_cast<double>(r)) ^ 0x5a5a5ULL);
  return e;
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

// Rows [first, first + count) of a log equal make_row(first .. , salt), bit for bit.
void check_rows(const ContactLogRows& got, std::int64_t first, std::int64_t count, std::int64_t salt = 0) {
  REQUIRE(got.id_a.size() >= static_cast<std::size_t>(first + count));
  std::int64_t bad = 0, first_bad = -1;
  for (std::int64_t r = first; r < first + count; ++r) {
    const ContactEnd e = make_row(r, salt);
    const auto k = static_cast<std::size_t>(r);
    const bool ok = got.id_a[k] == e.id_a && got.id_b[k] == e.id_b && got.begin_step[k] == e.begin_step &&
                    got.end_step[k] == e.end_step &&
                    same_bits(got.begin_time[k], static_cast<double>(e.begin_step) * got.dt) &&
                    same_bits(got.end_time[k], static_cast<double>(e.end_step) * got.dt) &&
                    same_bits(got.begin_height[k], e.begin_height) && same_bits(got.end_height[k], e.end_height);
    if (!ok && bad++ == 0) first_bad = r;
  }
  INFO("first wrong row " << first_bad);
  CHECK(bad == 0);
}

void check_lengths(const ContactLogRows& got) {
  const std::size_t n = got.id_a.size();
  CHECK(got.id_b.size() == n);
  CHECK(got.begin_step.size() == n);
  CHECK(got.end_step.size() == n);
  CHECK(got.begin_time.size() == n);
  CHECK(got.end_time.size() == n);
  CHECK(got.begin_height.size() == n);
  CHECK(got.end_height.size() == n);
}

void append_range(ContactLogWriter& w, std::int64_t first, std::int64_t count, std::int64_t salt = 0) {
  std::vector<ContactEnd> rows;
  for (std::int64_t r = first; r < first + count; ++r) rows.push_back(make_row(r, salt));
  w.append(rows);
}

const char* kNames[] = {"id_a",     "id_b",     "begin_step",   "end_step",
                        "begin_time", "end_time", "begin_height", "end_height"};

hsize_t extent_of(hid_t file, const std::string& name, hsize_t* maxdim = nullptr) {
  const hid_t ds = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  REQUIRE(ds >= 0);
  const hid_t space = H5Dget_space(ds);
  REQUIRE(H5Sget_simple_extent_ndims(space) == 1);
  hsize_t dims[1] = {0}, maxdims[1] = {0};
  H5Sget_simple_extent_dims(space, dims, maxdims);
  if (maxdim != nullptr) *maxdim = maxdims[0];
  H5Sclose(space);
  H5Dclose(ds);
  return dims[0];
}

bool have_h5py() { return std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") == 0; }

// Opens each killed log with h5py (SWMR read) and checks its rows:
// argv = path:min_rows:resumed... The simple rule, len(end_step), must
// agree with the full one unless the log was resumed (the kill may have hit
// reopen()'s cut).
const char* kCheckScript = R"PY(
import sys
import h5py
import numpy as np

for spec in sys.argv[1:]:
    path, min_rows, resumed = spec.split(":")
    with h5py.File(path, "r", swmr=True) as f:
        g = f["contacts"]
        simple = len(g["end_step"])
        rows = min(len(g[name]) for name in g)
        end_step = g["end_step"][:rows]
        bad = np.flatnonzero(end_step < 0)
        n = int(bad[0]) if len(bad) else rows
        if resumed == "0":
            assert n == simple, (path, n, simple)
        assert n >= int(min_rows), (path, n, min_rows)
        r = np.arange(n, dtype=np.int64)
        begin = 5 * (r // 2)
        end = begin + r % 17 + 1
        dt = g.attrs["dt"]
        assert dt == 1e-4
        assert g.attrs["definition"] == b"overlap"
        assert np.array_equal(g["id_a"][:n], r), path
        assert np.array_equal(g["id_b"][:n], 3 * r + 1 + (1 << 40)), path
        assert np.array_equal(g["begin_step"][:n], begin), path
        assert np.array_equal(g["end_step"][:n], end), path
        assert np.array_equal(g["begin_time"][:n], begin * dt), path
        assert np.array_equal(g["end_time"][:n], end * dt), path
        print(path, n)
print("h5py ok")
)PY";

int run_h5py_check(const ScratchDir& dir, const std::vector<std::string>& specs) {
  const std::string script = dir.path_of("check_log.py");
  std::ofstream(script) << kCheckScript;
  std::string cmd = "/usr/bin/python3 " + script;
  for (const auto& s : specs) cmd += " " + s;
  cmd += " > " + dir.path_of("h5py.log") + " 2>&1";
  const int rc = std::system(cmd.c_str());
  std::ifstream log(dir.path_of("h5py.log"));
  std::stringstream text;
  text << log.rdbuf();
  if (rc != 0) MESSAGE("h5py check output:\n" << text.str());
  return rc == 0 && text.str().find("h5py ok") != std::string::npos ? 0 : 1;
}

// Forks a child that appends batches of rows to path (created, or resumed
// with reopen(path, resume_rows) if resume_rows >= 0), flushing after each
// and reporting the committed count, until the parent SIGKILLs it delay_us
// after the report number `reported` (reported < 0: delay_us after the
// fork). Checks the file (*partial: the kill left datasets of unequal
// length) and returns the rows last reported committed (-1:
// none; -2: killed before the file existed).
std::int64_t kill_during_appends(const std::string& path, int reported, int delay_us, std::int64_t resume_rows,
                                 bool* partial) {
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
      ContactLogWriter w = resume_rows >= 0 ? ContactLogWriter::reopen(path, resume_rows)
                                            : ContactLogWriter(path, kDt, "overlap", 70, 100);
      for (std::int64_t b = 0; b < 100000; ++b) {
        append_range(w, w.rows(), 1 + (b * 7919) % 1500);
        w.flush();
        const std::int64_t done = w.committed_rows();
        if (write(fds[1], &done, sizeof done) != sizeof done) _exit(4);
      }
    } catch (...) {
      _exit(3);
    }
    _exit(0);
  }
  close(fds[1]);
  std::int64_t last = -1;
  int reports = 0;
  bool child_alive = true;
  while (reports <= reported) {
    std::int64_t got = 0;
    if (read(fds[0], &got, sizeof got) != sizeof got) {
      child_alive = false;
      break;
    }
    last = got;
    ++reports;
  }
  const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(delay_us);
  while (std::chrono::steady_clock::now() < until) {
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  // The reports still in the pipe: the newest is the most the child knew
  // committed; at most one more batch can have been committed after it.
  std::int64_t newest = last;
  for (std::int64_t got = 0; read(fds[0], &got, sizeof got) == sizeof got;) newest = got;
  close(fds[0]);
  INFO(path << ": killed " << delay_us << " us after report " << reports << " (" << last << " rows; newest report "
            << newest << ")");
  REQUIRE(child_alive);
  REQUIRE(WIFSIGNALED(status));
  CHECK(WTERMSIG(status) == SIGKILL);
  if (!fs::exists(path)) {
    CHECK(resume_rows < 0);
    return -2;  // killed while creating it
  }
  if (partial != nullptr) {  // did the kill leave datasets of unequal length?
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_metadata_read_attempts(fapl, 1);  // the writer is dead: no point retrying
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl);
    H5Pclose(fapl);
    REQUIRE_MESSAGE(f >= 0, "the log does not open (SWMR read) after the kill");
    const hsize_t end = extent_of(f, "/contacts/end_step");
    *partial = false;
    for (const char* name : kNames) *partial = *partial || extent_of(f, std::string("/contacts/") + name) != end;
    H5Fclose(f);
  }
  const ContactLogRows got = read_contact_log(path);
  check_lengths(got);
  const auto n = static_cast<std::int64_t>(got.id_a.size());
  // Every row reported committed is there, exact; so is every row after
  // (a batch whose end_step reached the disk before the kill).
  CHECK(n >= std::max<std::int64_t>(newest, resume_rows));
  if (resume_rows < 0) CHECK(n <= std::max<std::int64_t>(newest, 0) + 1500);
  check_rows(got, 0, n);
  CHECK(got.dt == kDt);
  CHECK(got.definition == "overlap");

  // reopen() repairs a copy and appends after the kept rows.
  const std::string copy = path + ".resumed.h5";
  fs::copy_file(path, copy, fs::copy_options::overwrite_existing);
  {
    ContactLogWriter w = ContactLogWriter::reopen(copy, n / 2);
    CHECK(w.rows() == n / 2);
    append_range(w, n / 2, 100);
  }
  {  // closed by a writer again: plain readers open it too
    const hid_t f = H5Fopen(copy.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    CHECK(f >= 0);
    if (f >= 0) H5Fclose(f);
  }
  const ContactLogRows again = read_contact_log(copy);
  check_lengths(again);
  CHECK(static_cast<std::int64_t>(again.id_a.size()) == n / 2 + 100);
  check_rows(again, 0, n / 2 + 100);
  fs::remove(copy);
  return newest;
}

}  // namespace

TEST_CASE("contact log: layout, attributes and a bitwise round trip") {
  ScratchDir dir;
  const std::string path = dir.path_of("contacts.h5");
  std::int64_t total = 0;
  {
    ContactLogWriter w(path, kDt, "cohesive", 70.5, 100.25);
    CHECK(w.rows() == 0);
    CHECK(w.dt() == kDt);
    append_range(w, 0, 1000);
    CHECK(w.rows() == 1000);
    CHECK(w.committed_rows() == 0);
    w.flush();
    CHECK(w.committed_rows() == 1000);
    // Readable while the writer is open, up to the flush.
    CHECK(read_contact_log(path).id_a.size() == 1000);
    append_range(w, 1000, 0);
    // Past the batch size, a batch is committed without a flush.
    for (total = 1000; total < 150000; total += 7001) append_range(w, total, 7001);
    CHECK(w.rows() == total);
    CHECK(w.committed_rows() > 0);
    CHECK(w.committed_rows() < total);
    ContactLogWriter moved = std::move(w);
    CHECK(moved.rows() == total);
    CHECK(w.rows() == 0);  // NOLINT(bugprone-use-after-move): a moved-from writer is empty
    CHECK_THROWS_AS(w.flush(), std::logic_error);
  }
  CHECK_FALSE(fs::exists(path + ".new"));
  const ContactLogRows got = read_contact_log(path);
  check_lengths(got);
  REQUIRE(static_cast<std::int64_t>(got.id_a.size()) == total);
  check_rows(got, 0, total);
  CHECK(got.dt == kDt);
  CHECK(got.definition == "cohesive");
  CHECK(got.zmin == 70.5);
  CHECK(got.zmax == 100.25);
  CHECK(got.creator == plugflow::build_stamp());

  // The layout, seen by a plain HDF5 reader (the writer closed cleanly).
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  for (const char* name : kNames) {
    hsize_t maxdim = 0;
    CHECK(extent_of(f, std::string("/contacts/") + name, &maxdim) == static_cast<hsize_t>(total));
    CHECK(maxdim == H5S_UNLIMITED);
  }
  for (const char* name : {"dt", "definition", "zmin", "zmax", "creator"})
    CHECK(H5Aexists_by_name(f, "/contacts", name, H5P_DEFAULT) > 0);
  const hid_t ds = H5Dopen2(f, "/contacts/end_step", H5P_DEFAULT);
  const hid_t type = H5Dget_type(ds);
  CHECK(H5Tequal(type, H5T_STD_I64LE) > 0);
  H5Tclose(type);
  H5Dclose(ds);
  const hid_t dh = H5Dopen2(f, "/contacts/end_height", H5P_DEFAULT);
  const hid_t th = H5Dget_type(dh);
  CHECK(H5Tequal(th, H5T_IEEE_F64LE) > 0);
  H5Tclose(th);
  H5Dclose(dh);
  H5Fclose(f);

  // Creating again truncates.
  { ContactLogWriter w(path, 2e-4, "overlap", 0, 1); }
  const ContactLogRows empty = read_contact_log(path);
  CHECK(empty.id_a.empty());
  CHECK(empty.dt == 2e-4);
  CHECK(empty.definition == "overlap");
}

TEST_CASE("contact log: reopen keeps exactly k rows and appends after them") {
  ScratchDir dir;
  const std::string path = dir.path_of("contacts.h5");
  {
    ContactLogWriter w(path, kDt, "overlap", 70, 100);
    append_range(w, 0, 5000, 7);  // salt 7: these rows past k must vanish
  }
  for (const std::int64_t k : {std::int64_t{5000}, std::int64_t{4321}, std::int64_t{16384}, std::int64_t{0}}) {
    CAPTURE(k);
    if (k == 16384) {  // more rows than one chunk, then cut inside the second chunk
      ContactLogWriter w = ContactLogWriter::reopen(path, 0);
      append_range(w, 0, 20000, 7);
    }
    {
      ContactLogWriter w = ContactLogWriter::reopen(path, k);
      CHECK(w.rows() == k);
      CHECK(w.committed_rows() == k);
      CHECK(w.dt() == kDt);
      append_range(w, k, 777);
    }
    const ContactLogRows got = read_contact_log(path);
    check_lengths(got);
    REQUIRE(static_cast<std::int64_t>(got.id_a.size()) == k + 777);
    check_rows(got, 0, k, 7);
    check_rows(got, k, 777);
    CHECK(got.definition == "overlap");
    CHECK(got.zmin == 70);
    // Every dataset was cut, not only end_step.
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    REQUIRE(f >= 0);
    for (const char* name : kNames)
      CHECK(extent_of(f, std::string("/contacts/") + name) == static_cast<hsize_t>(k + 777));
    H5Fclose(f);
    // Back to the salted rows for the next k.
    ContactLogWriter w = ContactLogWriter::reopen(path, 0);
    append_range(w, 0, 5000, 7);
  }
}

TEST_CASE("contact log: a SIGKILLed writer leaves every flushed row readable") {
  ScratchDir dir;
  std::random_device rd;
  const unsigned seed = rd();
  INFO("seed " << seed);
  std::mt19937 gen(seed);
  std::uniform_int_distribution<int> reports(-1, 6), delays(0, 2500);
  std::vector<std::string> specs;
  std::string previous;
  std::int64_t previous_rows = 0;
  int partial_count = 0;
  // PLUGFLOW_CONTACT_LOG_KILLS=N for a longer stress run.
  const char* env = std::getenv("PLUGFLOW_CONTACT_LOG_KILLS");
  const int kills = env != nullptr ? std::max(1, std::atoi(env)) : 12;
  for (int t = 0; t < kills; ++t) {
    const std::string path = dir.path_of("crash" + std::to_string(t) + ".h5");
    int reported = reports(gen);
    const int delay = delays(gen);
    std::int64_t resume = -1;
    if (t % 3 == 2 && previous_rows > 0) {
      // Resume the previous trial's log; killed soon after the fork, the
      // kill may land in the repair or the cut.
      fs::copy_file(previous, path);
      resume = previous_rows / 3;
      reported = t % 2 == 0 ? -1 : reported;
    }
    bool partial = false;
    const std::int64_t last = kill_during_appends(path, reported, delay, resume, &partial);
    if (last == -2) continue;
    partial_count += partial ? 1 : 0;
    previous = path;
    previous_rows = static_cast<std::int64_t>(read_contact_log(path).id_a.size());
    specs.push_back(path + ":" + std::to_string(std::max<std::int64_t>({last, resume, 0})) + ":" +
                    (resume >= 0 ? "1" : "0"));
  }
  MESSAGE(partial_count << " of " << kills << " kills left a partly written batch on disk (cut off by the rule)");
  if (have_h5py())
    CHECK(run_h5py_check(dir, specs) == 0);
  else
    MESSAGE("h5py not available: skipped the h5py check");
}

TEST_CASE("contact log: bad input is an InputError") {
  ScratchDir dir;
  const std::string missing = dir.path_of("missing.h5");
  CHECK_THROWS_AS(ContactLogWriter::reopen(missing, 0), InputError);
  CHECK_THROWS_AS(read_contact_log(missing), InputError);

  const std::string text = dir.path_of("text.h5");
  std::ofstream(text) << "not an HDF5 file\n";
  CHECK_THROWS_AS(ContactLogWriter::reopen(text, 0), InputError);
  CHECK_THROWS_AS(read_contact_log(text), InputError);

  // HDF5 files that are not contact logs: no /contacts (old and new format);
  // a /contacts without end_step; end_step of the wrong type.
  const std::string other = dir.path_of("other.h5");
  {
    const hid_t f = H5Fcreate(other.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(f >= 0);
    H5Fclose(f);
  }
  CHECK_THROWS_AS(ContactLogWriter::reopen(other, 0), InputError);
  CHECK_THROWS_AS(read_contact_log(other), InputError);
  const auto latest_file = [](const std::string& p) {
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
    const hid_t f = H5Fcreate(p.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
    H5Pclose(fapl);
    return f;
  };
  const std::string partial = dir.path_of("partial.h5");
  {
    const hid_t f = latest_file(partial);
    REQUIRE(f >= 0);
    const hid_t g = H5Gcreate2(f, "contacts", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    for (const char* name : kNames) {
      if (std::strcmp(name, "end_step") == 0) continue;
      const hsize_t dims[1] = {0};
      const hid_t space = H5Screate_simple(1, dims, nullptr);
      H5Dclose(H5Dcreate2(g, name, H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
      H5Sclose(space);
    }
    H5Gclose(g);
    H5Fclose(f);
  }
  CHECK_THROWS_AS(ContactLogWriter::reopen(partial, 0), InputError);
  CHECK_THROWS_AS(read_contact_log(partial), InputError);
  const std::string wrong = dir.path_of("wrong_type.h5");
  {
    const hid_t f = latest_file(wrong);
    REQUIRE(f >= 0);
    const hid_t g = H5Gcreate2(f, "contacts", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    for (const char* name : kNames) {
      const hsize_t dims[1] = {0};
      const hid_t space = H5Screate_simple(1, dims, nullptr);
      H5Dclose(H5Dcreate2(g, name, H5T_NATIVE_FLOAT, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
      H5Sclose(space);
    }
    H5Gclose(g);
    H5Fclose(f);
  }
  CHECK_THROWS_AS(read_contact_log(wrong), InputError);

  // A good log asked for more rows than it holds, or a negative count.
  const std::string good = dir.path_of("good.h5");
  {
    ContactLogWriter w(good, kDt, "overlap", 70, 100);
    append_range(w, 0, 10);
  }
  CHECK_THROWS_AS(ContactLogWriter::reopen(good, 11), InputError);
  CHECK_THROWS_AS(ContactLogWriter::reopen(good, -1), InputError);
  CHECK(read_contact_log(good).id_a.size() == 10);  // untouched by the refusals

  // Bad arguments to the constructor.
  CHECK_THROWS_AS(ContactLogWriter(dir.path_of("a.h5"), kDt, "touching", 70, 100), InputError);
  CHECK_THROWS_AS(ContactLogWriter(dir.path_of("b.h5"), 0.0, "overlap", 70, 100), InputError);
  CHECK_THROWS_AS(ContactLogWriter(dir.path_of("c.h5"), kDt, "overlap", 100, 70), InputError);
  CHECK_FALSE(fs::exists(dir.path_of("a.h5")));

  // A row that ends before step 0 is refused, and nothing is appended.
  ContactLogWriter w(dir.path_of("d.h5"), kDt, "overlap", 70, 100);
  std::vector<ContactEnd> rows{make_row(0), make_row(1)};
  rows[1].end_step = -1;
  CHECK_THROWS_AS(w.append(rows), std::invalid_argument);
  CHECK(w.rows() == 0);
}

#include "io/checkpoint.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cereal/archives/binary.hpp>
#include <cereal/types/string.hpp>
#include <cereal/types/vector.hpp>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <streambuf>
#include <utility>
#include <fstream>
#include <sstream>
#include <system_error>

#include "io/build_info.hpp"

namespace fs = std::filesystem;

namespace plugflow {

namespace {
// The format version of the archive being read (older versions lack the
// fields their successors added at the end of a record); writing: this
// build's.
thread_local std::uint32_t archive_version = kCheckpointFormatVersion;
}  // namespace

// cereal serialisation of the engine's plain state, field by field.
template <class Archive>
void serialize(Archive& ar, GrainStore& g) {
  g.for_each_field([&](std::string_view, auto& field) { ar(field); });
}
template <class Archive>
void serialize(Archive& ar, ContactRecord& r) {
  ar(r.id_a, r.id_b, r.ux, r.uy, r.uz, r.begin_step, r.begin_height);
}
template <class Archive>
void serialize(Archive& ar, ContactEnd& e) {
  ar(e.id_a, e.id_b, e.begin_step, e.end_step, e.begin_height, e.end_height);
}
template <class Archive>
void serialize(Archive& ar, SimulationSettings& s) {
  ar(s.dt, s.gravity_g, s.angle_deg, s.tilt_step, s.skin, s.sort_every_builds, s.runaway_overlap, s.log_contacts,
     s.cohesive_contacts);
  if (archive_version >= 3) ar(s.list_follows_flow);
  if (archive_version >= 4) {
    ar(s.adapt_skin, s.base_skin);
  } else {  // (the skin was the scene's, fixed)
    s.adapt_skin = false;
    s.base_skin = s.skin;
  }
}
template <class Archive>
void serialize(Archive& ar, EnergyBudget& b) {
  ar(b.work_gravity, b.work_normal_spring, b.work_normal_damping, b.work_tangential, b.work_cohesion,
     b.initial_kinetic, b.initial_telescoping);
}
template <class Archive>
void serialize(Archive& ar, EnergyTally& t) {
  ar(t.work_gravity, t.work_normal_spring, t.work_normal_damping, t.work_tangential, t.work_cohesion, t.pending,
     t.telescoping, t.max_overlap, t.energy_normal_spring, t.energy_tangential_spring, t.energy_cohesion, t.contacts);
}
template <class Archive>
void serialize(Archive& ar, Box& b) {
  ar(b.lx, b.ly);
}
template <class Archive>
void serialize(Archive& ar, FlowReference& f) {  // the per-grain velocities follow from z_built
  ar(f.z_min, f.layer, f.vx, f.vy, f.vz, f.ax, f.ay, f.az, f.slope, f.speed, f.slope_a, f.speed_a, f.pair_reach,
     f.drifts, f.reorder_every, f.next_reorder);
}
// The held contacts of a simulation's list, written as cereal writes a
// std::vector<ContactRecord> (its size, then each record) but one record at
// a time, in store order, without a table (56 B per contact) in memory.
struct HeldContacts {
  const NeighbourList& list;
  const GrainStore& grains;
  template <class Archive>
  void save(Archive& ar) const {
    ar(cereal::make_size_tag(static_cast<cereal::size_type>(list.held_count())));
    list.for_each_held(grains, [&](const ContactRecord& r) { ar(const_cast<ContactRecord&>(r)); });
  }
};

// The list's slot order (NeighbourList::slot_order), written as cereal
// writes a std::vector<std::uint32_t> (its size, then the values as one
// binary run) but a few thousand values at a time, without the vector.
struct StreamedSlotOrder {
  const NeighbourList& list;
  template <class Archive>
  void save(Archive& ar) const {
    if (!list.reordered()) {
      ar(cereal::make_size_tag(static_cast<cereal::size_type>(0)));
      return;
    }
    ar(cereal::make_size_tag(static_cast<cereal::size_type>(list.slot_count())));
    std::uint32_t buffer[4096];
    std::size_t filled = 0;
    list.for_each_in_slot_order([&](std::uint32_t j) {
      buffer[filled++] = j;
      if (filled == std::size(buffer)) {
        ar(cereal::binary_data(buffer, sizeof buffer));
        filled = 0;
      }
    });
    if (filled > 0) ar(cereal::binary_data(buffer, filled * sizeof(std::uint32_t)));
  }
};

// The checkpoint's fields in file order, from a CheckpointState or (writing)
// straight from a Simulation: the same bytes either way (Contacts: a
// std::vector<ContactRecord> in store order, or HeldContacts; SlotOrder: a
// std::vector<std::uint32_t>, or StreamedSlotOrder).
template <class Archive, class Contacts, class SlotOrder>
void archive_fields(Archive& ar, std::string& scene_toml, Box& box, std::int64_t& step, SimulationSettings& settings,
                    GrainStore& grains, Contacts& contacts, std::int64_t& neighbour_builds,
                    EnergyBudget& budget, EnergyTally& last_tally, EnergyTally& last_measured,
                    std::vector<ContactEnd>& pending_contact_ends, std::int64_t& contact_log_rows,
                    FlowReference& flow, SlotOrder& slot_order) {
  ar(scene_toml, box, step, settings, grains, contacts, neighbour_builds, budget, last_tally, last_measured,
     pending_contact_ends, contact_log_rows);
  // Version 2 has no mean flow (the list resumes with V = 0 until its next
  // build) and its list is in build order.
  if (archive_version >= 3) ar(flow, slot_order);
}
template <class Archive>
void serialize(Archive& ar, CheckpointState& s) {
  archive_fields(ar, s.scene_toml, s.box, s.step, s.settings, s.grains, s.contacts, s.neighbour_builds, s.budget,
                 s.last_tally, s.last_measured, s.pending_contact_ends, s.contact_log_rows, s.flow, s.slot_order);
}

namespace {

constexpr char kMagic[16] = "PLUGFLOW-CKPT\n";

// FNV-1a over 64-bit words (then the tail bytes): detects flipped bytes and
// truncation at about 1 GB/s. Fed in pieces whose sizes are multiples of 8
// (all but the last), it gives the same value as over the whole.
class Checksum {
 public:
  void add(const char* data, std::size_t size) {
    const std::size_t words = size / 8;
    for (std::size_t k = 0; k < words; ++k) {
      std::uint64_t w;
      std::memcpy(&w, data + 8 * k, 8);
      h_ = (h_ ^ w) * 1099511628211ULL;
    }
    for (std::size_t k = 8 * words; k < size; ++k) h_ = (h_ ^ static_cast<unsigned char>(data[k])) * 1099511628211ULL;
  }
  std::uint64_t value() const { return h_; }

 private:
  std::uint64_t h_ = 1469598103934665603ULL;
};

std::uint64_t checksum(const std::string& bytes) {
  Checksum c;
  c.add(bytes.data(), bytes.size());
  return c.value();
}

template <class T>
void append_raw(std::string& out, const T& value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof(T));
}

[[noreturn]] void fail_io(const std::string& what, const std::string& path, int err) {
  throw CheckpointWriteError(what + " " + path + ": " + std::strerror(err));
}

// limit: bytes after which the write fails as if the disk were full.
void write_all(int fd, const char* data, std::size_t size, const std::string& path, std::size_t limit) {
  std::size_t done = 0;
  while (done < size) {
    if (done >= limit) fail_io("writing checkpoint", path, ENOSPC);
    const ssize_t n = ::write(fd, data + done, std::min(size - done, limit - done));
    if (n < 0) {
      if (errno == EINTR) continue;
      fail_io("writing checkpoint", path, errno);
    }
    done += static_cast<std::size_t>(n);
  }
}

// The payload goes to the file through this buffer as cereal writes it,
// summed on the way, so a checkpoint never holds a second copy of the state
// in memory (for 125000 grains that copy was 800 B per grain of peak).
class ChecksummedFileBuffer : public std::streambuf {
 public:
  ChecksummedFileBuffer(int fd, std::string path, std::size_t limit)
      : fd_(fd), path_(std::move(path)), limit_(limit), buffer_(kSize) {
    setp(buffer_.data(), buffer_.data() + buffer_.size());
  }
  // Writes what is buffered; returns the payload's size and checksum.
  std::pair<std::uint64_t, std::uint64_t> finish() {
    flush_buffer();
    return {written_, sum_.value()};
  }

 protected:
  int_type overflow(int_type c) override {
    flush_buffer();
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  std::streamsize xsputn(const char* data, std::streamsize n) override {
    std::streamsize done = 0;
    while (done < n) {
      if (pptr() == epptr()) flush_buffer();
      const std::streamsize room = epptr() - pptr();
      const std::streamsize take = std::min(room, n - done);
      std::memcpy(pptr(), data + done, static_cast<std::size_t>(take));
      pbump(static_cast<int>(take));
      done += take;
    }
    return n;
  }

 private:
  static constexpr std::size_t kSize = 1 << 20;  // a multiple of 8, for the checksum
  void flush_buffer() {
    const std::size_t size = static_cast<std::size_t>(pptr() - pbase());
    if (size == 0) return;
    sum_.add(pbase(), size);
    const std::size_t allowed = limit_ > written_ ? limit_ - written_ : 0;
    write_all(fd_, pbase(), size, path_, allowed);
    written_ += size;
    setp(buffer_.data(), buffer_.data() + buffer_.size());
  }
  int fd_;
  std::string path_;
  std::size_t limit_;
  std::vector<char> buffer_;
  Checksum sum_;
  std::uint64_t written_ = 0;
};

void sync_directory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) fail_io("opening folder", dir.string(), errno);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) fail_io("flushing folder", dir.string(), err);
}

}  // namespace

CheckpointState capture_checkpoint(const Simulation& sim, const std::string& scene_toml,
                                   std::int64_t contact_log_rows) {
  sim.require_between_steps("capture_checkpoint()");
  CheckpointState s;
  s.scene_toml = scene_toml;
  s.box = sim.box;
  s.step = sim.step;
  s.settings = sim.settings;
  s.grains = sim.grains;
  s.contacts = sim.list.held_records(sim.grains);  // in the order HeldContacts writes them
  s.neighbour_builds = sim.list.builds();
  s.budget = sim.budget;
  s.last_tally = sim.last_tally;
  s.last_measured = sim.last_measured;
  s.pending_contact_ends = sim.ended_contacts;
  s.contact_log_rows = contact_log_rows;
  s.flow = sim.list.flow;
  for (AlignedVector<float>* v : {&s.flow.grain_vx, &s.flow.grain_vy, &s.flow.grain_vz, &s.flow.grain_ax,
                                  &s.flow.grain_ay, &s.flow.grain_az})
    AlignedVector<float>().swap(*v);  // not kept: they follow from z_built (restore_list)
  s.slot_order = sim.list.slot_order();
  return s;
}

Simulation restore_checkpoint(CheckpointState state, const ContactParams& params) {
  Simulation sim;
  sim.box = state.box;
  sim.params = params;
  sim.settings = state.settings;
  sim.grains = std::move(state.grains);
  sim.step = state.step;
  sim.budget = state.budget;
  sim.last_tally = state.last_tally;
  sim.last_measured = state.last_measured;
  sim.ended_contacts = std::move(state.pending_contact_ends);
  sim.list.set_builds(state.neighbour_builds);
  sim.restore_list(ContactTable(std::move(state.contacts)), state.flow,
                   state.slot_order);  // (a build reads the records in any order)
  return sim;
}

namespace {
template <class Payload>
void write_checkpoint_file(const std::string& path, Payload&& archive_payload) {
  // Header, then the payload as cereal writes it; the payload's size and
  // checksum, which close the header, are filled in once it is written.
  const std::string stamp = build_stamp();
  std::string header(kMagic, sizeof kMagic);
  append_raw(header, kCheckpointFormatVersion);
  append_raw(header, static_cast<std::uint32_t>(stamp.size()));
  header += stamp;
  const std::size_t size_at = header.size();
  append_raw(header, std::uint64_t{0});  // payload size
  append_raw(header, std::uint64_t{0});  // payload checksum

  const fs::path target(path);
  std::error_code made;
  if (!target.parent_path().empty()) fs::create_directories(target.parent_path(), made);
  if (made) fail_io("creating folder", target.parent_path().string(), made.value());
  std::string temporary_name = target.filename().string();
  temporary_name.insert(0, 1, '.');
  temporary_name.append(".tmp");
  const fs::path temporary = target.parent_path() / temporary_name;
  const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) fail_io("creating checkpoint", temporary.string(), errno);
  // Fault injection for tests: PLUGFLOW_FAILPOINT_CHECKPOINT_ENOSPC=K makes
  // the K-th checkpoint of this process run out of disk space after its
  // first 4 KiB of payload.
  static int checkpoints_written = 0;
  ++checkpoints_written;
  std::size_t limit = std::numeric_limits<std::size_t>::max();
  if (const char* k = std::getenv("PLUGFLOW_FAILPOINT_CHECKPOINT_ENOSPC"); k && std::atoi(k) == checkpoints_written)
    limit = 4096;
  try {
    write_all(fd, header.data(), header.size(), temporary.string(), header.size());
    ChecksummedFileBuffer payload(fd, temporary.string(), limit);
    {
      std::ostream out(&payload);
      cereal::BinaryOutputArchive archive(out);
      archive_payload(archive);
    }
    const auto [size, sum] = payload.finish();
    char trailer[16];
    std::memcpy(trailer, &size, 8);
    std::memcpy(trailer + 8, &sum, 8);
    if (::pwrite(fd, trailer, sizeof trailer, static_cast<off_t>(size_at)) != static_cast<ssize_t>(sizeof trailer))
      fail_io("writing checkpoint", temporary.string(), errno);
    if (::fsync(fd) != 0) fail_io("flushing checkpoint", temporary.string(), errno);
  } catch (...) {
    ::close(fd);
    std::error_code ec;
    fs::remove(temporary, ec);
    throw;
  }
  if (::close(fd) != 0) fail_io("closing checkpoint", temporary.string(), errno);
  if (::rename(temporary.c_str(), target.c_str()) != 0) fail_io("renaming checkpoint to", target.string(), errno);
  sync_directory(target.parent_path().empty() ? fs::path(".") : target.parent_path());
}
}  // namespace

void write_checkpoint(const std::string& path, const CheckpointState& state) {
  write_checkpoint_file(path, [&](cereal::BinaryOutputArchive& ar) { ar(const_cast<CheckpointState&>(state)); });
}

void write_checkpoint(const std::string& path, const Simulation& sim, const std::string& scene_toml,
                      std::int64_t contact_log_rows) {
  sim.require_between_steps("write_checkpoint()");
  // The grains and the history go to the file from the simulation itself,
  // not from a copy.
  HeldContacts contacts{sim.list, sim.grains};
  std::string scene = scene_toml;
  Box box = sim.box;
  std::int64_t step = sim.step, builds = sim.list.builds(), rows = contact_log_rows;
  SimulationSettings settings = sim.settings;
  EnergyBudget budget = sim.budget;
  EnergyTally last_tally = sim.last_tally, last_measured = sim.last_measured;
  FlowReference& flow = const_cast<FlowReference&>(sim.list.flow);  // written, not changed
  StreamedSlotOrder slot_order{sim.list};
  write_checkpoint_file(path, [&](cereal::BinaryOutputArchive& ar) {
    archive_fields(ar, scene, box, step, settings, const_cast<GrainStore&>(sim.grains), contacts, builds, budget,
                   last_tally, last_measured, const_cast<std::vector<ContactEnd>&>(sim.ended_contacts), rows, flow,
                   slot_order);
  });
}

CheckpointState read_checkpoint(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CheckpointError(path + ": cannot open the checkpoint");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t at = 0;
  auto take = [&](void* out, std::size_t n, const char* what) {
    if (at + n > bytes.size())
      throw CheckpointError(path + ": truncated checkpoint (file ends inside the " + std::string(what) + ")");
    std::memcpy(out, bytes.data() + at, n);
    at += n;
  };
  char magic[sizeof kMagic];
  take(magic, sizeof magic, "header");
  if (std::memcmp(magic, kMagic, sizeof kMagic) != 0) throw CheckpointError(path + ": not a plugflow checkpoint");
  std::uint32_t version = 0, stamp_size = 0;
  take(&version, sizeof version, "header");
  if (version < kOldestReadableCheckpointVersion || version > kCheckpointFormatVersion)
    throw CheckpointError(path + ": checkpoint format version " + std::to_string(version) + ", this build reads " +
                              std::to_string(kOldestReadableCheckpointVersion) + " to " +
                              std::to_string(kCheckpointFormatVersion),
                          true);
  take(&stamp_size, sizeof stamp_size, "header");
  if (stamp_size > 4096) throw CheckpointError(path + ": corrupted checkpoint header");
  std::string stamp(stamp_size, '\0');
  take(stamp.data(), stamp_size, "header");
  std::uint64_t payload_size = 0, expected = 0;
  take(&payload_size, sizeof payload_size, "header");
  take(&expected, sizeof expected, "header");
  if (bytes.size() - at != payload_size)
    throw CheckpointError(path + ": truncated checkpoint: " + std::to_string(bytes.size() - at) + " of " +
                          std::to_string(payload_size) + " payload bytes (written by " + stamp + ")");
  const std::string payload = bytes.substr(at);
  if (checksum(payload) != expected)
    throw CheckpointError(path + ": checkpoint checksum mismatch: the file is corrupted (written by " + stamp + ")");
  CheckpointState state;
  struct VersionScope {
    explicit VersionScope(std::uint32_t v) { archive_version = v; }
    ~VersionScope() { archive_version = kCheckpointFormatVersion; }
  } reading(version);
  try {
    std::istringstream payload_stream(payload, std::ios::binary);
    cereal::BinaryInputArchive archive(payload_stream);
    archive(state);
  } catch (const std::exception& e) {
    throw CheckpointError(path + ": unreadable checkpoint payload: " + e.what());
  }
  return state;
}

std::string checkpoint_path(const std::string& run_dir, std::int64_t step) {
  char name[64];
  std::snprintf(name, sizeof name, "ckpt_%012lld.pfck", static_cast<long long>(step));
  return (fs::path(run_dir) / "checkpoints" / name).string();
}

std::vector<std::string> list_checkpoints(const std::string& run_dir) {
  std::vector<std::string> found;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(fs::path(run_dir) / "checkpoints", ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("ckpt_", 0) == 0 && entry.path().extension() == ".pfck") found.push_back(entry.path().string());
  }
  std::sort(found.rbegin(), found.rend());  // zero-padded steps: newest first
  return found;
}

void prune_checkpoints(const std::string& run_dir, int keep) {
  const std::vector<std::string> all = list_checkpoints(run_dir);
  std::error_code ec;
  for (std::size_t k = static_cast<std::size_t>(std::max(keep, 1)); k < all.size(); ++k) fs::remove(all[k], ec);
}

}  // namespace plugflow

#pragma once
// dump.h5: per-frame grain data and the observables time series in the H5MD
// 1.1 layout (SPEC 5).
//
//   /h5md                       version = [1, 1]; author/name; creator/{name, version}
//   /particles/grains/box       dimension = 3, boundary = [periodic, periodic, none],
//                               edges = [lx, ly, 0]
//   /particles/grains/E/{value, step, time}   for E in
//       position [frames, N, 3] float64   as stored (wrapped into the box)
//       velocity [frames, N, 3] float64
//       omega    [frames, N, 3] float64
//       id       [frames, N]    int64     grains are re-sorted between frames:
//                                         match rows across frames by id
//       image    [frames, N, 3] int32     (image_x, image_y, 0); unwrapped
//                                         x = x + image_x * lx
//       virial   [frames, N, 9] float64   xx xy xz yx yy yz zx zy zz
//       frozen   [frames, N]    uint8
//   /observables/F/{value, step, time}    value [rows], one F per Observables
//                                         field (int64 for counts, else float64)
//
// Crash safety: a killed writer (SIGKILL, OOM killer, SIGTERM without a
// handler, segfault) leaves a dump that opens, with every frame and
// observables row that was complete bit for bit as written. How:
//  - SWMR write mode (1.10 format; every dataset is created, then
//    H5Fstart_swmr_write): HDF5 orders its metadata writes so that the file
//    on disk is consistent at every moment.
//  - Paged file space (4 KiB pages): each metadata block lies inside one
//    page, so its write is a single-page write() that a kill cannot tear.
//    (Without it, about one kill in a few hundred tore an object header.)
//  - Per-grain data go straight to the file (no chunk cache) into chunks of
//    up to 64 frames / 1 MiB, so the chunk index stays small: the guarantee
//    holds while a dataset has fewer than ~8000 chunks (8000 frames for
//    N > 22k grains, far more for fewer grains; observables: 8M rows).
//  - A frame is written in two phases, each ended by H5Fflush: first value
//    and time of every element, then step of every element.
//
//   READERS: the number of complete frames is the minimum over the elements
//   of len(step); for observables, the minimum over the fields of len(step).
//   Rows past that (in value or time) are partial: garbage, not zeros, as
//   no fill value is written. Exact in every case, even after a kill in the
//   middle of reopen()'s cut: the longest prefix of those rows in which the
//   steps of all elements (fields) agree, are >= 0 and strictly increase
//   (complete_entries() below). A cut shrinks the step datasets first; a
//   kill during it can leave cut rows reading -1 (their fill value) while
//   the extent still counts them.
//
// A dump whose writer is running or was killed still carries HDF5's "open
// for writing" flag: open it with SWMR read (h5py.File(p, "r", swmr=True),
// H5F_ACC_RDONLY | H5F_ACC_SWMR_READ), which works on every dump, finished
// or not. Plain readers (h5py without swmr, h5dump, ParaView) refuse it
// until the flag is cleared: reopen() does that, and so does
// clear_crash_flags() (`h5clear -s` is not enough: it does not extend the
// end of allocated space over chunks the writer had allocated).
//
// Not covered: power loss or a kernel crash (nothing is fsync'ed).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "engine/box.hpp"
#include "engine/grain_store.hpp"

namespace plugflow {

struct Observables;

class H5mdWriter {
 public:
  // Creates path (replacing any file there). n_grains (> 0) is fixed for the
  // run. The file is built as path + ".new" and renamed to path once SWMR
  // writing has started, so a kill during creation leaves no broken dump at
  // path (at most a stray path + ".new").
  H5mdWriter(const std::string& path, const Box& box, std::size_t n_grains);
  // Re-opens an existing dump for appending (resume): cuts every time series
  // back to its complete entries with step <= last_step, then appends. Works
  // on a dump whose writer was killed (clears its flag, as
  // clear_crash_flags()). Throws InputError if path is not a plugflow dump.
  static H5mdWriter reopen(const std::string& path, std::int64_t last_step);
  // Makes a killed writer's dump readable by plain readers: clears the
  // "open for writing" flag and extends the end of allocated space over
  // every chunk, without changing any data. Do not call it while a writer
  // is running on the file.
  static void clear_crash_flags(const std::string& path);

  ~H5mdWriter();  // flushes and closes; errors are reported on stderr
  H5mdWriter(H5mdWriter&&) noexcept;
  H5mdWriter& operator=(H5mdWriter&&) noexcept;
  H5mdWriter(const H5mdWriter&) = delete;
  H5mdWriter& operator=(const H5mdWriter&) = delete;

  // Appends one frame and flushes (also writes any buffered observables).
  // virial holds 9 values per grain in store order. Steps must increase: a
  // frame with the step of the last frame is skipped (the state at one step
  // is written once), an earlier step throws std::invalid_argument.
  void write_frame(std::int64_t step, double time, const GrainStore& grains,
                   const std::vector<double>& virial);
  // The same, with the virial asked for piece by piece: virial(first,
  // count, out) puts the 9 values of grains first .. first + count - 1 in
  // `out`. The caller need not hold 72 B per grain for the frame (the
  // step-0 frame: Simulation::initial_virial).
  using VirialPieces = std::function<void(std::size_t first, std::size_t count, std::vector<double>& out)>;
  void write_frame(std::int64_t step, double time, const GrainStore& grains, const VirialPieces& virial);
  // Buffers one row of every Observables field; rows reach the file in
  // batches (every 256 rows, at each frame, at flush() and at close). Same
  // rule for steps as write_frame().
  void write_observables(const Observables& o);
  // Writes buffered observables and flushes the file (H5Fflush).
  void flush();
  // Flushes and closes, throwing on error; the writer is empty afterwards.
  void close();

  // Complete frames and observables rows of a dump on disk, by the full
  // rule above; opens it read-only with SWMR read (works while a writer
  // runs), or plain if this process has it open plain already.
  struct Entries {
    std::size_t frames = 0, observable_rows = 0;
  };
  static Entries complete_entries(const std::string& path);

  std::size_t frames() const;             // complete frames in the file
  std::size_t observable_rows() const;    // rows in the file plus buffered
  std::size_t n_grains() const;
  const std::vector<double>& frame_times() const;  // time of each frame, for write_xdmf()
  const std::string& path() const;

  struct Impl;

 private:
  explicit H5mdWriter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace plugflow

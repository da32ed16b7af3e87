#pragma once
// contacts.h5: the log of every contact that ended (SPEC 4 contact
// lifetimes, SPEC 5).
//
//   /contacts                  attributes: dt (float64), definition
//                              ("overlap" | "cohesive"), zmin, zmax (float64,
//                              the height band), creator (build_stamp())
//   /contacts/id_a, id_b       [rows] int64   the pair (id_a < id_b as the
//                                             engine reports it)
//   /contacts/begin_step, end_step  [rows] int64
//   /contacts/begin_time, end_time  [rows] float64  = step * dt
//   /contacts/begin_height, end_height [rows] float64  height of the contact
//                                             point at begin and end
//
// All eight datasets are 1-D, extensible, in the same row order.
//
// Crash safety: exactly as dump.h5 (see io/h5md_writer.hpp): SWMR write
// mode, paged file space, no chunk cache, created under path + ".new" and
// renamed once SWMR writing has started. Rows reach the file in batches, each
// in two phases ended by H5Fflush: first every dataset except end_step, then
// end_step. A SIGKILL at any moment leaves a file that SWMR readers open
// (h5py.File(p, "r", swmr=True)), holding every row up to the last flush
// bit for bit; reopen() repairs it (clears HDF5's "open for writing" flag
// and cuts back). The guarantee holds while a dataset has fewer than ~8000
// chunks of 16384 rows (about 130 million rows).
//
//   READERS: the complete rows are the first len(end_step) rows. Rows past
//   that in the other datasets are partial (garbage: no fill value). Exact
//   in every case, even after a kill in the middle of reopen()'s cut: the
//   longest prefix of the first min(len(every dataset)) rows in which
//   end_step >= 0 (a kill during the cut can leave cut end_step rows that
//   read -1, the fill value, while the extent still counts them).
//   read_contact_log() applies that rule.
//
// Not covered: power loss or a kernel crash (nothing is fsync'ed).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "engine/force_loop.hpp"

namespace plugflow {

class ContactLogWriter {
 public:
  // Creates path (replacing any file there) for a run with time step dt
  // (> 0), contact definition "overlap" or "cohesive" and height band
  // zmin <= zmax (stored as attributes). Throws InputError on a bad
  // argument, std::runtime_error if the file cannot be made.
  ContactLogWriter(const std::string& path, double dt, const std::string& definition, double zmin, double zmax);
  // Re-opens for appending after a resume: keeps exactly the first `rows`
  // rows (the count the checkpoint recorded, committed_rows() at that time),
  // cuts the rest. Works on a log whose writer was killed. Throws
  // InputError if path is not a plugflow contact log, holds fewer complete
  // rows than `rows`, or rows < 0.
  static ContactLogWriter reopen(const std::string& path, std::int64_t rows);

  ~ContactLogWriter();  // flushes and closes; errors are reported on stderr
  ContactLogWriter(ContactLogWriter&&) noexcept;
  ContactLogWriter& operator=(ContactLogWriter&&) noexcept;
  ContactLogWriter(const ContactLogWriter&) = delete;
  ContactLogWriter& operator=(const ContactLogWriter&) = delete;

  // Buffers the rows (in the given order); they reach the file at flush(),
  // at close, or as a committed batch once 65536 rows are buffered. Throws
  // std::invalid_argument on a row with end_step < 0 (nothing is appended).
  void append(const std::vector<ContactEnd>& ended);
  // Writes the buffer and flushes the file: the crash-safe commit point.
  // Record committed_rows() in a checkpoint only after a flush().
  void flush();
  // Flushes and closes, throwing on error; the writer is empty afterwards.
  void close();

  std::int64_t rows() const;            // rows committed + buffered
  std::int64_t committed_rows() const;  // rows complete in the file
  double dt() const;
  const std::string& path() const;

  struct Impl;

 private:
  explicit ContactLogWriter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The complete rows of a contact log (the readers' rule above), read with
// SWMR read (works while a writer runs or after it was killed). Throws
// InputError if path is missing or not a plugflow contact log.
struct ContactLogRows {
  std::vector<std::int64_t> id_a, id_b, begin_step, end_step;
  std::vector<double> begin_time, end_time, begin_height, end_height;
  double dt = 0;
  std::string definition;
  double zmin = 0, zmax = 0;
  std::string creator;
};
ContactLogRows read_contact_log(const std::string& path);
// The same rows, `chunk_rows` at a time, in row order, for logs too big to
// hold: visit() sees each chunk (attributes filled in every time; an empty
// log gives one empty chunk). Same errors as read_contact_log.
void read_contact_log_chunks(const std::string& path, std::size_t chunk_rows,
                             const std::function<void(const ContactLogRows&)>& visit);

}  // namespace plugflow

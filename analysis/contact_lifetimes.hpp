#pragma once
// Contact-lifetime histogram from a contact log (SPEC 4; paper fig. 7:
// 70 <= z <= 100, 10 tau, bins of 0.01 tau, first bin dropped).
//
// A logged contact has a begin and an end step (lifetime L = (end - begin)
// dt) and the height of its contact point at both. The histogram keeps the
// contacts that pass the band test and the window rule:
//
//  Band (--zmin/--zmax, default the band the run logged), rule `band_rule`:
//    both   begin and end heights inside [zmin, zmax] (default)
//    begin  the begin height inside;   end  the end height inside
//    either one of the two inside
//  Window [t0, t1] (tau) and contacts cut by its edges, rule `censoring`:
//    end    (default) contacts that END in (t0, t1], counted with their whole
//           lifetime, also the part before t0. Nothing is cut off: the log
//           holds every ended contact whole. In steady flow as many contacts
//           of lifetime L end per unit time as begin, so this is the
//           lifetime distribution without a bias for short or long ones.
//           Contacts still open at t1 count in the window in which they end.
//    begin  contacts that BEGIN in [t0, t1), whole lifetime. A contact still
//           open when the log stops (t_log) is not in the log: lifetimes
//           above t_log - t1 are undercounted; `complete_below` says where.
//    inside contacts that begin and end inside [t0, t1]. Lifetimes near the
//           window length are undercounted (a contact of lifetime L fits in
//           a fraction (W - L) / W of the window's positions).
//  Bins: (k bin, (k + 1) bin], k = 0, 1, ... up to max_lifetime (default:
//  the longest counted lifetime, rounded up to a whole bin; common to all
//  runs of one table). Contacts longer than max_lifetime are `overflow`.
//  The first bin (0, bin] is dropped from the table unless keep_first_bin,
//  but its count is reported and stays in the normalisation:
//    pdf = count / (counted * bin),  pdf_err = sqrt(count) / (counted * bin)
//  with `counted` every contact that passed band and window (Poisson error).
//  Mean lifetime and long-lived fraction (lifetime > long_lived): their
//  errors come from `blocks` (default 5) consecutive sub-windows of equal
//  length, each contact in the sub-window of the time the censoring rule
//  uses (its end time for `end`, its begin time for `begin` and `inside`):
//    err = std(block values) / sqrt(number of blocks with contacts)
//  (std with n - 1). Contacts are not independent (a jammed cluster keeps
//  many contacts alive together), so the binomial error sqrt(f (1 - f) / n)
//  is several times too small; it is kept as long_fraction_err_binomial.
//  With fewer than 2 blocks holding contacts the block errors are NaN.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace plugflow::analysis {

struct LifetimeOptions {
  std::optional<double> zmin, zmax;    // band, d (default: the log's band)
  std::string band_rule = "both";      // both | begin | end | either
  double from = 0, to = 0;             // window [t0, t1], tau (from < to)
  std::string censoring = "end";       // end | begin | inside
  double bin = 0.01;                   // tau (> 0)
  double long_lived = 0.3;             // tau: threshold for the long-lived fraction (paper: ~0.3 tau)
  int blocks = 5;                      // sub-windows for the errors of mean and long-lived fraction (>= 2)
  // InputError naming the option when a value is out of range (the window
  // is checked by sample_lifetimes).
  void validate() const;
  // One paragraph stating band, window and censoring rule with the numbers.
  std::string describe() const;
};

// The contacts of one log that pass band and window (their lifetimes, tau).
struct LifetimeSample {
  std::string path, definition;
  double dt = 0;
  double zmin = 0, zmax = 0;           // the band used
  double log_zmin = 0, log_zmax = 0;   // the band the run logged
  std::int64_t rows = 0;               // contacts in the log
  std::int64_t in_band = 0;            // passed the band test
  std::vector<double> lifetimes;       // passed band and window
  std::vector<double> times;           // for each of them the time the censoring rule used (end or begin), tau
  double from = 0, to = 0;             // the window used, tau
  double t_log = 0;                    // time up to which the log is complete (given)
  double complete_below = 0;           // lifetimes below this are complete (inf unless censoring begin)
};

// Streams DIR's contacts.h5 (path) a chunk at a time. t_log: the time the
// run (and so the log) reached. Throws InputError on a missing or bad log,
// or a band outside the logged one (a contact outside the log's band was
// never written).
LifetimeSample sample_lifetimes(const std::string& path, double t_log, const LifetimeOptions& options);

struct LifetimeHistogram {
  double bin = 0;
  std::size_t first_row = 1;           // bins before it are dropped (0 with keep_first_bin)
  std::vector<double> lo, hi;          // bin edges of the rows kept
  struct Column {
    std::vector<std::int64_t> count;
    std::vector<double> pdf, pdf_err;
    std::int64_t counted = 0, first_bin = 0, overflow = 0;
    double mean = 0, mean_err = 0;     // mean lifetime of the counted contacts, tau (block error)
    double long_fraction = 0;          // fraction with lifetime > long_lived
    double long_fraction_err = 0;      // std of the block fractions / sqrt(blocks)
    double long_fraction_err_binomial = 0;  // sqrt(f (1 - f) / counted), independent contacts
    int blocks = 0;                    // blocks with contacts (those the errors use)
    std::vector<double> block_long_fraction, block_mean;  // per block (NaN for an empty one)
  };
  std::vector<Column> columns;         // one per sample
};

// One table for all samples with common bins. max_lifetime: upper end of
// the last bin (default: the longest lifetime, rounded up to a bin).
LifetimeHistogram histogram(const std::vector<LifetimeSample>& samples, const LifetimeOptions& options,
                            std::optional<double> max_lifetime, bool keep_first_bin);

}  // namespace plugflow::analysis

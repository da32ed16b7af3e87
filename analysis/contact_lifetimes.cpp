#include "analysis/contact_lifetimes.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "io/contact_log_writer.hpp"
#include "io/input_error.hpp"

namespace plugflow::analysis {

namespace {

constexpr std::size_t kChunkRows = 1 << 20;  // rows read at a time: ~64 MB of columns

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

bool inside(double z, double lo, double hi) { return z >= lo && z <= hi; }

// Bin k holds lifetimes in (k bin, (k + 1) bin]; a lifetime that is a whole
// number of bins up to rounding (0.01 = 100 * 1e-4) goes to the lower bin.
std::size_t bin_index(double lifetime, double bin) {
  const double q = lifetime / bin * (1.0 - 1e-9);
  return q <= 0.0 ? 0 : static_cast<std::size_t>(std::ceil(q)) - 1;
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// std (n - 1) / sqrt(n) of the block values; NaN for fewer than 2.
double block_error(const std::vector<double>& v) {
  if (v.size() < 2) return kNaN;
  double m = 0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  double ss = 0;
  for (double x : v) ss += (x - m) * (x - m);
  return std::sqrt(ss / static_cast<double>(v.size() - 1)) / std::sqrt(static_cast<double>(v.size()));
}

}  // namespace

void LifetimeOptions::validate() const {
  if (!(bin > 0.0) || !std::isfinite(bin)) throw InputError("--bin must be a positive number of tau, got " + fmt(bin));
  if (zmin && zmax && !(*zmin < *zmax))
    throw InputError("the band must have --zmin < --zmax, got " + fmt(*zmin) + ", " + fmt(*zmax));
  if (band_rule != "both" && band_rule != "begin" && band_rule != "end" && band_rule != "either")
    throw InputError("--band-rule must be both, begin, end or either, got \"" + band_rule + "\"");
  if (censoring != "end" && censoring != "begin" && censoring != "inside")
    throw InputError("--censoring must be end, begin or inside, got \"" + censoring + "\"");
  if (!(long_lived > 0.0)) throw InputError("--long-lived must be positive, got " + fmt(long_lived));
  if (blocks < 2) throw InputError("--blocks must be at least 2, got " + std::to_string(blocks));
}

std::string LifetimeOptions::describe() const {
  std::ostringstream s;
  s << "band: contact point height in [" << (zmin ? fmt(*zmin) : std::string("log's zmin")) << ", "
    << (zmax ? fmt(*zmax) : std::string("log's zmax")) << "] d at "
    << (band_rule == "both"    ? "begin and end"
        : band_rule == "either" ? "begin or end"
                                : band_rule)
    << "; window [" << fmt(from) << ", " << fmt(to) << "] tau; ";
  if (censoring == "end")
    s << "censoring end: contacts that end inside the window, each with its whole lifetime (also the part before the "
         "window); none is cut";
  else if (censoring == "begin")
    s << "censoring begin: contacts that begin inside the window, whole lifetime; contacts still open when the log "
         "stops are missing, so lifetimes above complete_below are undercounted";
  else
    s << "censoring inside: contacts that begin and end inside the window; lifetimes near the window length are "
         "undercounted by (W - L) / W";
  s << "; bins (k bin, (k+1) bin] of " << fmt(bin) << " tau; pdf = count / (counted * bin); errors of mean "
       "lifetime and long-lived fraction: std over "
    << blocks << " equal sub-windows (by " << (censoring == "end" ? "end" : "begin")
    << " time) / sqrt(" << blocks << ")";
  return s.str();
}

LifetimeSample sample_lifetimes(const std::string& path, double t_log, const LifetimeOptions& o) {
  o.validate();
  if (!(o.from < o.to))
    throw InputError(path + ": the window must have from < to, got [" + fmt(o.from) + ", " + fmt(o.to) + "] tau");
  LifetimeSample out;
  out.path = path;
  out.t_log = t_log;
  out.from = o.from;
  out.to = o.to;
  out.complete_below = o.censoring == "begin" ? t_log - o.to : std::numeric_limits<double>::infinity();
  bool first = true;
  read_contact_log_chunks(path, kChunkRows, [&](const ContactLogRows& c) {
    if (first) {
      first = false;
      out.definition = c.definition;
      out.dt = c.dt;
      out.log_zmin = c.zmin;
      out.log_zmax = c.zmax;
      out.zmin = o.zmin.value_or(c.zmin);
      out.zmax = o.zmax.value_or(c.zmax);
      if (out.zmin < c.zmin || out.zmax > c.zmax)
        throw InputError(path + ": the band [" + fmt(out.zmin) + ", " + fmt(out.zmax) +
                         "] d reaches outside the band the run logged, [" + fmt(c.zmin) + ", " + fmt(c.zmax) +
                         "] (contacts.zmin/zmax of the scene): contacts there were never written");
    }
    out.rows += static_cast<std::int64_t>(c.id_a.size());
    for (std::size_t r = 0; r < c.id_a.size(); ++r) {
      const bool b_in = inside(c.begin_height[r], out.zmin, out.zmax);
      const bool e_in = inside(c.end_height[r], out.zmin, out.zmax);
      const bool band = o.band_rule == "both"    ? b_in && e_in
                        : o.band_rule == "begin" ? b_in
                        : o.band_rule == "end"   ? e_in
                                                 : b_in || e_in;
      if (!band) continue;
      ++out.in_band;
      const double t_begin = c.begin_time[r], t_end = c.end_time[r];
      const bool window = o.censoring == "end"     ? t_end > o.from && t_end <= o.to
                          : o.censoring == "begin" ? t_begin >= o.from && t_begin < o.to
                                                   : t_begin >= o.from && t_end <= o.to;
      if (!window) continue;
      out.lifetimes.push_back(static_cast<double>(c.end_step[r] - c.begin_step[r]) * c.dt);
      out.times.push_back(o.censoring == "end" ? t_end : t_begin);
    }
  });
  return out;
}

LifetimeHistogram histogram(const std::vector<LifetimeSample>& samples, const LifetimeOptions& o,
                            std::optional<double> max_lifetime, bool keep_first_bin) {
  o.validate();
  LifetimeHistogram h;
  h.bin = o.bin;
  h.first_row = keep_first_bin ? 0 : 1;
  std::size_t bins = 1;
  if (max_lifetime) {
    if (!(*max_lifetime > 0.0)) throw InputError("--max must be positive, got " + fmt(*max_lifetime));
    bins = std::max<std::size_t>(1, bin_index(*max_lifetime, o.bin) + 1);
  } else {
    for (const LifetimeSample& s : samples)
      for (double l : s.lifetimes) bins = std::max(bins, bin_index(l, o.bin) + 1);
  }
  for (std::size_t k = h.first_row; k < bins; ++k) {
    h.lo.push_back(static_cast<double>(k) * o.bin);
    h.hi.push_back(static_cast<double>(k + 1) * o.bin);
  }
  for (const LifetimeSample& s : samples) {
    LifetimeHistogram::Column col;
    std::vector<std::int64_t> all(bins, 0);
    double sum = 0;
    std::int64_t longer = 0;
    for (double l : s.lifetimes) {
      const std::size_t k = bin_index(l, o.bin);
      if (k < bins) ++all[k];
      else ++col.overflow;
      sum += l;
      if (l > o.long_lived) ++longer;
    }
    col.counted = static_cast<std::int64_t>(s.lifetimes.size());
    col.first_bin = all[0];
    const double n = static_cast<double>(col.counted);
    col.mean = col.counted > 0 ? sum / n : std::numeric_limits<double>::quiet_NaN();
    col.long_fraction = col.counted > 0 ? static_cast<double>(longer) / n : std::numeric_limits<double>::quiet_NaN();
    col.long_fraction_err_binomial =
        col.counted > 0 ? std::sqrt(col.long_fraction * (1.0 - col.long_fraction) / n) : col.long_fraction;
    // Block errors: sub-windows of the window by the censoring rule's time.
    const int nb = o.blocks;
    std::vector<double> bsum(nb, 0.0);
    std::vector<std::int64_t> bn(nb, 0), blong(nb, 0);
    const double span = s.to - s.from;
    for (std::size_t i = 0; i < s.lifetimes.size(); ++i) {
      const double t = i < s.times.size() ? s.times[i] : s.from;
      int b = span > 0 ? static_cast<int>(std::floor((t - s.from) / span * nb)) : 0;
      b = std::clamp(b, 0, nb - 1);  // t = to (end rule: (from, to]) goes to the last block
      ++bn[b];
      bsum[b] += s.lifetimes[i];
      if (s.lifetimes[i] > o.long_lived) ++blong[b];
    }
    std::vector<double> fr, mn;
    for (int b = 0; b < nb; ++b) {
      const double f = bn[b] > 0 ? static_cast<double>(blong[b]) / static_cast<double>(bn[b]) : kNaN;
      const double m = bn[b] > 0 ? bsum[b] / static_cast<double>(bn[b]) : kNaN;
      col.block_long_fraction.push_back(f);
      col.block_mean.push_back(m);
      if (bn[b] > 0) fr.push_back(f), mn.push_back(m);
    }
    col.blocks = static_cast<int>(fr.size());
    col.long_fraction_err = block_error(fr);
    col.mean_err = block_error(mn);
    const double norm = col.counted > 0 ? 1.0 / (n * o.bin) : 0.0;
    for (std::size_t k = h.first_row; k < bins; ++k) {
      col.count.push_back(all[k]);
      col.pdf.push_back(static_cast<double>(all[k]) * norm);
      col.pdf_err.push_back(std::sqrt(static_cast<double>(all[k])) * norm);
    }
    h.columns.push_back(std::move(col));
  }
  return h;
}

}  // namespace plugflow::analysis

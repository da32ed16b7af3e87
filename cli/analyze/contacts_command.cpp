// plugflow-analyze contacts DIR... [--zmin Z] [--zmax Z] [--band-rule R] [--from T] [--to T] [--unsteady]
//   [--censoring C] [--bin B] [--max L] [--keep-first-bin] [--long-lived L] [--out FILE] [--json]
// (SPEC 4, 5): the contact-lifetime histogram of DIR/contacts.h5, with the
// band, window, bins and censoring rule of analysis/contact_lifetimes.hpp.
// The window, per run: --from/--to when given (the other end open: the tilt,
// the end of the run), else the run's steady window (thresholds
// --steady-*; a run that is not steady is an error unless --unsteady asks
// for the whole flow). Several DIRs give one table, a column group each
// (label: the folder name), so that runs can be compared. Writes the first
// DIR's analysis/contacts.csv (or --out): '#' comment lines with every
// choice, then t_lo,t_hi,t_mid and <label>_count,<label>_pdf,<label>_pdf_err.
// Errors of mean lifetime and long-lived fraction from --blocks sub-windows
// (analysis/contact_lifetimes.hpp); the binomial error is given beside.
#include <nlohmann/json.hpp>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "analysis/contact_lifetimes.hpp"
#include "analysis/steady_state.hpp"
#include "cli/analyze/commands.hpp"
#include "io/input_error.hpp"

namespace plugflow::analyze {

namespace {

struct ContactsCli {
  analysis::LifetimeOptions lifetimes;
  std::optional<double> from, to, max_lifetime;
  bool unsteady = false, keep_first_bin = false;
  SteadyTestOptions test;
  std::string out;
};

nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

// A column label from the folder name: letters, digits, '.', '-' and '_'
// kept, the rest '_'; made unique with a suffix.
std::vector<std::string> labels_for(const std::vector<std::string>& dirs) {
  std::vector<std::string> labels;
  std::set<std::string> seen;
  for (const std::string& dir : dirs) {
    std::string name = std::filesystem::path(dir).lexically_normal().filename().string();
    if (name.empty() || name == ".")
      name = std::filesystem::absolute(dir).lexically_normal().parent_path().filename().string();
    for (char& c : name)
      if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '-' && c != '_') c = '_';
    if (name.empty()) name = "run";
    std::string label = name;
    for (int k = 2; seen.count(label) != 0; ++k) label = name + "_" + std::to_string(k);
    seen.insert(label);
    labels.push_back(label);
  }
  return labels;
}

struct Run {
  std::string dir, label, window_rule;
  analysis::LifetimeOptions options;
  analysis::LifetimeSample sample;
};

Run sample_run(const std::string& dir, const std::string& label, const ContactsCli& cli) {
  namespace fs = std::filesystem;
  Run run{dir, label, "", cli.lifetimes, {}};
  const std::string log_path = (fs::path(dir) / "contacts.h5").string();
  if (!fs::exists(log_path))
    throw InputError(log_path + ": no such file (the contact log; the run writes it when the scene sets "
                                "[contacts] log = true)");
  const analysis::RunSeries series = analysis::read_run_series(dir);
  if (series.time.empty())
    throw InputError(dir + "/dump.h5: no observables after the tilt, so the run has no flow to take contacts from");
  const double t_log = series.time.back();
  if (cli.from || cli.to) {
    run.options.from = cli.from.value_or(series.t_tilt);
    run.options.to = cli.to.value_or(t_log);
    run.window_rule = "--from/--to";
  } else if (cli.unsteady) {
    run.options.from = series.t_tilt;
    run.options.to = t_log;
    run.window_rule = "--unsteady: the whole flow, from the tilt to the end of the run";
  } else {
    const analysis::SteadyResult r = analysis::classify_steady(series.time, series.kinetic_per_grain, cli.test.for_run(dir));
    analysis::require_steady(r, dir,
                             "contacts takes the steady window by default: give the window with --from/--to, or "
                             "pass --unsteady to take the whole flow");
    run.options.from = r.t0;
    run.options.to = r.t1;
    run.window_rule = "steady window of the kinetic-energy test";
  }
  if (run.options.from >= run.options.to)
    throw InputError(dir + ": the window [" + format_number(run.options.from) + ", " + format_number(run.options.to) +
                     "] tau is empty (the flow runs from t = " + format_number(series.t_tilt) + " to " +
                     format_number(t_log) + ")");
  run.sample = analysis::sample_lifetimes(log_path, t_log, run.options);
  return run;
}

void write_csv(const std::string& path, const std::vector<Run>& runs, const analysis::LifetimeHistogram& h,
               const ContactsCli& cli) {
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(path).parent_path(), ec);
  std::ofstream out(path);
  if (!out) throw InputError(path + ": cannot write the file");
  out << "# plugflow-analyze contacts: contact-lifetime histogram (SPEC 4)\n";
  out << "# bin " << format_number(h.bin) << " tau, bins (t_lo, t_hi]; first bin (0, " << format_number(h.bin)
      << "] " << (cli.keep_first_bin ? "kept" : "dropped (its count is below, and stays in the normalisation)")
      << "; pdf = count / (counted * bin), pdf_err = sqrt(count) / (counted * bin)\n";
  out << "# errors of the mean lifetime and the long-lived fraction: std of the values in " << cli.lifetimes.blocks
      << " equal consecutive sub-windows of the window (each contact in the sub-window of its "
      << (cli.lifetimes.censoring == "end" ? "end" : "begin")
      << " time, as the censoring rule) / sqrt(sub-windows with contacts); the binomial error (independent "
         "contacts, too small) is given beside\n";
  for (std::size_t r = 0; r < runs.size(); ++r) {
    const Run& run = runs[r];
    const auto& c = h.columns[r];
    out << "# run " << run.label << " (" << run.dir << "): definition " << run.sample.definition << "; "
        << run.options.describe() << "; band used [" << format_number(run.sample.zmin) << ", "
        << format_number(run.sample.zmax) << "] (logged [" << format_number(run.sample.log_zmin) << ", "
        << format_number(run.sample.log_zmax) << "]); window rule: " << run.window_rule << "; log complete to t = "
        << format_number(run.sample.t_log) << "; complete_below " << format_number(run.sample.complete_below)
        << " tau; contacts in log " << run.sample.rows << ", in band " << run.sample.in_band << ", counted "
        << c.counted << ", first bin " << c.first_bin << ", overflow " << c.overflow << "; mean lifetime "
        << format_number(c.mean) << " +- " << format_number(c.mean_err) << " tau; fraction longer than "
        << format_number(run.options.long_lived) << " tau " << format_number(c.long_fraction) << " +- "
        << format_number(c.long_fraction_err) << " (std of " << c.blocks << " sub-window values / sqrt(" << c.blocks
        << "); binomial, independent contacts: +- " << format_number(c.long_fraction_err_binomial) << ")\n";
  }
  out << "t_lo,t_hi,t_mid";
  for (const Run& run : runs) out << ',' << run.label << "_count," << run.label << "_pdf," << run.label << "_pdf_err";
  out << '\n';
  for (std::size_t k = 0; k < h.lo.size(); ++k) {
    out << format_number(h.lo[k]) << ',' << format_number(h.hi[k]) << ',' << format_number(0.5 * (h.lo[k] + h.hi[k]));
    for (const auto& c : h.columns)
      out << ',' << c.count[k] << ',' << format_number(c.pdf[k]) << ',' << format_number(c.pdf_err[k]);
    out << '\n';
  }
  if (!out) throw InputError(path + ": write failed");
}

}  // namespace

Command add_contacts(CLI::App& cmd) {
  auto cli = std::make_shared<ContactsCli>();
  analysis::LifetimeOptions& o = cli->lifetimes;
  cmd.add_option("--zmin", o.zmin, "band: lowest contact-point height, d (default: the band the run logged)");
  cmd.add_option("--zmax", o.zmax, "band: highest contact-point height, d (default: the band the run logged)");
  cmd.add_option("--band-rule", o.band_rule, "which heights must lie in the band: both, begin, end, either")
      ->capture_default_str();
  cmd.add_option("--from", cli->from, "window start, tau (default: the steady window; with --to alone: the tilt)");
  cmd.add_option("--to", cli->to, "window end, tau (default: the steady window; with --from alone: the end)");
  cmd.add_flag("--unsteady", cli->unsteady,
               "without --from/--to: the whole flow, from the tilt to the end, even if the run is not steady");
  cmd.add_option("--censoring", o.censoring,
                 "contacts cut by the window edges: end (those ending inside, whole lifetime), begin (those "
                 "beginning inside), inside (beginning and ending inside)")
      ->capture_default_str();
  cmd.add_option("--bin", o.bin, "bin width, tau")->capture_default_str();
  cmd.add_option("--max", cli->max_lifetime, "upper end of the last bin, tau (default: the longest lifetime)");
  cmd.add_flag("--keep-first-bin", cli->keep_first_bin, "keep the first bin (0, bin] (the paper drops it)");
  cmd.add_option("--long-lived", o.long_lived, "threshold of the long-lived fraction, tau")->capture_default_str();
  cmd.add_option("--blocks", o.blocks,
                 "sub-windows (by the censoring rule's time) for the errors of mean lifetime and long-lived fraction")
      ->capture_default_str()
      ->check(CLI::Range(2, 1000000));
  cmd.add_option("--out", cli->out, "CSV to write (default: the first DIR's analysis/contacts.csv)");
  add_steady_test_options(cmd, cli->test, "steady-");
  return [cli](const CommonOptions& common) {
    try {
      const std::vector<std::string> labels = labels_for(common.dirs);
      std::vector<Run> runs;
      std::vector<analysis::LifetimeSample> samples;
      for (std::size_t r = 0; r < common.dirs.size(); ++r) {
        runs.push_back(sample_run(common.dirs[r], labels[r], *cli));
        samples.push_back(runs.back().sample);
      }
      const analysis::LifetimeHistogram h = analysis::histogram(samples, cli->lifetimes, cli->max_lifetime,
                                                                cli->keep_first_bin);
      const std::string path =
          cli->out.empty() ? (std::filesystem::path(common.dirs.front()) / "analysis" / "contacts.csv").string()
                           : cli->out;
      write_csv(path, runs, h, *cli);
      if (common.json) {
        nlohmann::json jr = nlohmann::json::array();
        for (std::size_t r = 0; r < runs.size(); ++r) {
          const Run& run = runs[r];
          const auto& c = h.columns[r];
          jr.push_back({{"dir", run.dir},
                        {"label", run.label},
                        {"definition", run.sample.definition},
                        {"band", {number(run.sample.zmin), number(run.sample.zmax)}},
                        {"band_logged", {number(run.sample.log_zmin), number(run.sample.log_zmax)}},
                        {"window", {run.options.from, run.options.to}},
                        {"window_rule", run.window_rule},
                        {"t_log", run.sample.t_log},
                        {"complete_below", number(run.sample.complete_below)},
                        {"rows", run.sample.rows},
                        {"in_band", run.sample.in_band},
                        {"counted", c.counted},
                        {"first_bin", c.first_bin},
                        {"overflow", c.overflow},
                        {"mean_lifetime", number(c.mean)},
                        {"mean_lifetime_err", number(c.mean_err)},
                        {"long_fraction", number(c.long_fraction)},
                        {"long_fraction_err", number(c.long_fraction_err)},
                        {"long_fraction_err_binomial", number(c.long_fraction_err_binomial)},
                        {"blocks", c.blocks},
                        {"count", c.count},
                        {"pdf", c.pdf},
                        {"pdf_err", c.pdf_err},
                        {"rules", run.options.describe()}});
        }
        std::cout << nlohmann::json{{"csv", path},
                                    {"bin", h.bin},
                                    {"first_bin_dropped", !cli->keep_first_bin},
                                    {"band_rule", cli->lifetimes.band_rule},
                                    {"censoring", cli->lifetimes.censoring},
                                    {"long_lived", cli->lifetimes.long_lived},
                                    {"error_blocks", cli->lifetimes.blocks},
                                    {"t_lo", h.lo},
                                    {"t_hi", h.hi},
                                    {"runs", jr}}
                         .dump(2)
                  << "\n";
      } else {
        std::printf("%-24s %12s %12s %10s %10s %12s %22s\n", "run", "window", "counted", "first_bin", "overflow",
                    "mean_tau", "long-lived fraction");
        for (std::size_t r = 0; r < runs.size(); ++r) {
          const auto& c = h.columns[r];
          char window[64];
          std::snprintf(window, sizeof window, "%.4g..%.4g", runs[r].options.from, runs[r].options.to);
          std::printf("%-24s %12s %12lld %10lld %10lld %12.4g %12.4g +- %.2g (> %g tau; binomial +- %.2g)\n",
                      runs[r].label.c_str(), window, static_cast<long long>(c.counted),
                      static_cast<long long>(c.first_bin), static_cast<long long>(c.overflow), c.mean,
                      c.long_fraction, c.long_fraction_err, cli->lifetimes.long_lived, c.long_fraction_err_binomial);
        }
        std::printf("%zu bins of %g tau (first %s) -> %s\n", h.lo.size(), h.bin,
                    cli->keep_first_bin ? "kept" : "dropped", path.c_str());
        std::printf("rules: %s\n", runs.front().options.describe().c_str());
      }
      return 0;
    } catch (const InputError& e) {
      std::cout.flush();
      std::cerr << "plugflow-analyze contacts: " << e.what() << "\n";
      return 2;
    }
  };
}

}  // namespace plugflow::analyze

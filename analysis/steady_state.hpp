#pragma once
// Steady state from the kinetic-energy series (SPEC 4). One classifier,
// classify_steady(), used by `plugflow-analyze steady`, by the other
// analysis commands (require_steady) and by the engine's run.until_steady,
// so it takes plain vectors: the flow phase only (the rows after the tilt).
//
// The test, in words (SteadyTest::describe() prints it with the numbers):
//  - Too short: fewer than min_windows windows of flow (t_end - t_start <
//    min_windows * window), or fewer than 2 * blocks samples in the last
//    window -> undetermined.
//  - no_flow: every sample of the last window has KE per grain below
//    rest_energy. The window reported is the trailing stretch below it.
//  - steady: the last window passes the trend test: KE is averaged in
//    `blocks` consecutive blocks of equal sample count (block means are
//    close to independent when a block is much longer than the correlation
//    time, which is how the error accounts for autocorrelation), the block
//    means are fitted by a straight line KE = a + b t, and the slope's
//    standard error comes from the residuals of that fit (blocks - 2
//    degrees of freedom). The window passes if the trend is not significant,
//    |b| < sigmas * err(b), OR if the relative change across the window is
//    small, |b| (t1 - t0) / mean < tolerance. The window reported is the
//    longest trailing stretch of whole windows (k = 1, 2, ... windows back
//    from the end, within the data) that still passes the same test as one
//    stretch, each added window passing the test on its own and its mean
//    agreeing with the stretch's (within sigmas combined errors, or within
//    tolerance); mean, slope and their errors are over the stretch.
//  - unstable: the last window fails with b > 0 (significant, and growing
//    by more than tolerance across it), and the growth does not die out:
//    the slope of the last window is not significantly (at sigmas) below
//    accel_ratio times the slope of the window before (a flow still
//    accelerating towards a plateau slows down; one that accelerates for
//    ever does not).
//  - undetermined otherwise: still decaying but above rest_energy, or
//    growing and slowing down; the message says which.
// Block errors are trustworthy when a block (window / blocks) is much
// longer than the correlation time of the KE fluctuations; the result
// carries that time (integrated autocorrelation of the last window's
// residuals, summed up to the first negative value) and a warning when a
// block is shorter than 5 of them.
#include <cstddef>
#include <string>
#include <vector>

namespace plugflow::analysis {

enum class SteadyClass { undetermined, no_flow, steady, unstable };
const char* to_string(SteadyClass c);

struct SteadyTest {
  double window = 20.0;       // tau: length of one window
  double sigmas = 3.0;        // a trend is significant at |slope| >= sigmas * err
  double tolerance = 0.05;    // relative change across the window that counts as no change
  double rest_energy = 1e-4;  // m g d per grain: below it the grains are at rest
  int blocks = 10;            // blocks per stretch for the error (>= 3)
  double min_windows = 2.0;   // flow shorter than this many windows: undetermined
  double accel_ratio = 0.8;   // growth "slowing" if last-window slope < accel_ratio * the window before's
  // One paragraph stating the test and every threshold.
  std::string describe() const;
  // InputError if a threshold is out of range (window <= 0, blocks < 3, ...).
  void validate() const;
};

struct SteadyResult {
  SteadyClass cls = SteadyClass::undetermined;
  double t0 = 0, t1 = 0;       // the window: steady or no_flow stretch; else the last window tested
  std::size_t samples = 0;     // samples in [t0, t1]
  double windows = 0;          // (t1 - t0) / window
  double mean = 0, mean_err = 0;    // KE per grain over [t0, t1] (error from the block means)
  double slope = 0, slope_err = 0;  // of the block-mean fit, m g d per grain per tau
  double relative_change = 0;  // slope * (t1 - t0) / mean
  double significance = 0;     // |slope| / slope_err (inf if err = 0 and slope != 0)
  double t_start = 0, t_end = 0;  // the flow series given
  double correlation_time = 0;  // integrated autocorrelation time of KE about the fit line in the last window, tau
  std::string warning;          // non-empty when blocks are shorter than 5 correlation times (errors too small)
  std::string message;         // the verdict in words, with the numbers
  std::string test;            // SteadyTest::describe()
};

// time: increasing; kinetic_per_grain: KE per mobile grain (translational +
// rotational), same length. Throws std::invalid_argument on mismatched
// lengths or decreasing time; an empty or short series is undetermined.
SteadyResult classify_steady(const std::vector<double>& time, const std::vector<double>& kinetic_per_grain,
                             const SteadyTest& test);

// Throws InputError "DIR: the run never reached steady state (...)" unless
// r is steady; for commands that need steady flow (exit status 2).
void require_steady(const SteadyResult& r, const std::string& dir);

// From a run directory: DIR/dump.h5 observables (kinetic_translational +
// kinetic_rotational over the mobile grains, rows after the tilt: the
// trailing rows whose angle_deg equals the last row's) and classify_steady.
// Mobile grains: the first dump frame, else DIR/scene.toml pile.count.
struct RunSeries {
  std::vector<double> time, kinetic_per_grain;
  double t_tilt = 0;          // time of the first flow row
  std::size_t mobile = 0;
  double angle_deg = 0;
};
RunSeries read_run_series(const std::string& dir);
SteadyResult classify_run(const std::string& dir, const SteadyTest& test);

}  // namespace plugflow::analysis

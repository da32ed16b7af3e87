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
//    degrees of freedom). With the relative change across the window
//    |b| (t1 - t0) / mean, the window passes iff
//        |change| < tolerance
//     OR (|b| < sigmas * err(b)  AND  |change| < 2 * tolerance):
//    a small change passes whatever its significance, an insignificant trend
//    passes only if its change is not large either (a noisy window with a
//    13% change is not steady just because the noise hides the trend). The
//    window reported is the
//    longest trailing stretch of whole windows (k = 1, 2, ... windows back
//    from the end, within the data) that still passes the same test as one
//    stretch, each added window passing the test on its own and its mean
//    agreeing with the stretch's (within sigmas combined errors, or within
//    tolerance); mean, slope and their errors are over the stretch.
//  - unstable: sustained growth. The last window fails with b > 0
//    significant (at sigmas), the window before also has a significantly
//    positive slope, and the slope of the last window is not significantly
//    (at sigmas) below accel_ratio times that of the window before (a flow
//    still accelerating towards a plateau slows down; one that accelerates
//    for ever does not).
//  - undetermined otherwise, the message says which: still decaying (with
//    how many samples of the last window are above rest_energy), growing
//    but slowing down, growing over the last window only (the window before
//    has no significant growth: a fluctuation, not sustained growth), or no
//    significant trend but a change above 2 * tolerance (too noisy).
// Block errors are trustworthy when a block (window / blocks) is much
// longer than the correlation time of the KE fluctuations; the result
// carries that time (integrated autocorrelation of the last window's
// residuals, summed up to the first negative value) and a warning when a
// block is shorter than 5 of them.
#include <cstddef>
#include <string>
#include <vector>

namespace plugflow {
struct Scene;
}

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
// A scene's [steady] table (engine/scene.hpp steady_*) as the test: what
// run.until_steady applies and what the analysis commands start from.
SteadyTest steady_test_of(const Scene& scene);

SteadyResult classify_steady(const std::vector<double>& time, const std::vector<double>& kinetic_per_grain,
                             const SteadyTest& test);

// Throws InputError "DIR: the run never reached steady state (...)" unless
// r is steady; for commands that need steady flow (exit status 2). A
// non-empty hint (what to do instead) ends the message.
void require_steady(const SteadyResult& r, const std::string& dir, const std::string& hint = "");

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

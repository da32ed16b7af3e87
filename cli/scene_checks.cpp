#include "cli/scene_checks.hpp"

#include <cmath>
#include <iomanip>
#include <numbers>
#include <string_view>

#include "engine/grain_store.hpp"

namespace plugflow {

namespace {
// Throughput of a dense chute run, per thread, measured on the 2-core
// reference machine with bench/ (grain-steps per second; session 9):
// 2.0e7 to 2.9e7 at A = 0 with one thread (bench/README.md: vs LAMMPS and
// scaling; the lower end flowing, with list builds), 1.5e7 to 1.7e7 with
// cohesion (A = 0.8 on chute_20000, and the demo). The lower ends.
constexpr double kGrainStepsPerSecondPerThread = 2.0e7;
constexpr double kCohesiveGrainStepsPerSecondPerThread = 1.5e7;
// A dense packing lists about 9 neighbours per grain within 1 + skin
// (g(r) peaks at contact); the cohesive reach adds a few.
constexpr double kNeighboursPerGrain = 10.0;
constexpr double kSettledVolumeFraction = 0.58;

double store_bytes_per_grain() {
  GrainStore probe;
  double bytes = 0;
  probe.for_each_field([&](std::string_view, auto& field) { bytes += sizeof(field[0]); });
  return bytes;
}
}  // namespace

SceneEstimates estimate(const Scene& s, std::int64_t imported_grains, int threads) {
  SceneEstimates e;
  e.collision = collision_estimates(s.contact, 1.0, s.dt);
  e.threads = std::max(1, threads);
  const double grain_volume = std::numbers::pi / 6.0;
  if (s.imports_grains()) {
    e.grains = imported_grains;
  } else {
    const double base = s.base_thickness * s.lx * s.ly * 0.6 / grain_volume;
    e.grains = s.pile_count + static_cast<std::int64_t>(base);
    e.pile_height = static_cast<double>(s.pile_count) * grain_volume / (kSettledVolumeFraction * s.lx * s.ly);
    e.settle_steps = static_cast<std::int64_t>(s.pile_settle_time / s.dt);
  }
  if (s.contact.has_cohesion())
    e.plug_width = s.contact.cohesion_A * (1.0 - std::exp(-1.0)) /
                   (s.contact.cohesion_ell * std::sin(s.angle_deg * std::numbers::pi / 180.0));
  // A slot (NeighbourList): partner index, history u, flags, and with the
  // contact log the begin step and height.
  const double slot_bytes = sizeof(std::uint32_t) + 3 * sizeof(double) + 1 +
                            (s.contacts_log ? sizeof(std::int64_t) + sizeof(double) : 0.0);
  const double neighbours = kNeighboursPerGrain * (1.0 + 3.0 * s.contact.cohesion_reach());
  // Store + list slots (padded) + slot count + the kernel's second velocity
  // and position buffers + the dump-time virial (when dumping) + cell list +
  // the list's mean flow at each grain (FlowReference: V and A as floats) +
  // at a rebuild or checkpoint, the contact table (56 B per contact, about
  // 2 contacts per grain in a dense packing). `plugflow run` prints what it
  // held at its end (MemoryCensus).
  e.bytes_per_grain = store_bytes_per_grain() + neighbours * slot_bytes + 4 + 9 * 8 +
                      (s.dump_every > 0 ? 9 * 8 : 0) + 8 + 6 * sizeof(float) + 2.0 * 56;
  // Plus what any run holds: code and libraries (HDF5 and the libraries it
  // loads), malloc's and OpenMP's own, partly used huge pages: about 20
  // MiB (the memory census at the end of a run, bench/README.md "Memory").
  constexpr double kFixedBytes = 20.0 * 1048576.0;
  e.memory_bytes = e.bytes_per_grain * static_cast<double>(e.grains) + kFixedBytes;
  e.grain_steps = static_cast<double>(e.grains) * static_cast<double>(e.settle_steps + s.steps);
  e.rate_per_thread = s.contact.has_cohesion() ? kCohesiveGrainStepsPerSecondPerThread : kGrainStepsPerSecondPerThread;
  e.seconds_estimate = e.grain_steps / (e.rate_per_thread * e.threads);
  return e;
}

void print_estimates(std::ostream& out, const Scene& s, const SceneEstimates& e) {
  const auto& c = e.collision;
  out << std::setprecision(4);
  out << "contact law     kn " << s.contact.kn << "  kt " << s.contact.kt << "  gamma_n " << s.contact.gamma_n
      << "  gamma_t " << s.contact.gamma_t << "  mu " << s.contact.mu << "\n";
  out << "cohesion        A " << s.contact.cohesion_A << "  ell " << s.contact.cohesion_ell << "  cutoff "
      << s.contact.cohesion_cutoff << (s.contact.has_cohesion() ? "" : "  (off)") << "\n";
  out << "collision time  t_c = " << c.contact_time << " tau (" << c.steps_per_collision << " steps of dt = " << s.dt
      << ")\n";
  out << "restitution     e_n = " << c.restitution << "\n";
  out << "time step       dt = " << s.dt << ", stability limit " << c.stability_limit << " ("
      << (s.dt <= c.stability_limit ? "ok, " : "ABOVE THE LIMIT, ") << c.stability_limit / s.dt
      << " x margin; limit = 2/omega_max, omega_max^2 = 24 k/m)\n";
  if (c.steps_per_collision < 20)
    out << "warning         fewer than 20 steps per collision: e_n and t_c lose accuracy (see bench/)\n";
  out << "grains          " << e.grains << (s.imports_grains() ? " (imported)" : " (pile + estimated base)") << "\n";
  if (!s.imports_grains())
    out << "pile height     H ~ " << e.pile_height << " d settled (volume fraction " << kSettledVolumeFraction
        << ")\n";
  if (s.contact.has_cohesion())
    out << "plug width      w = A (1 - 1/e) / (ell sin theta) = " << e.plug_width << " d (paper eq. 10)"
        << (!s.imports_grains() && e.plug_width > e.pile_height ? ": wider than the pile, expect no flow" : "")
        << "\n";
  out << "memory          ~" << e.memory_bytes / 1048576.0 << " MiB (" << e.bytes_per_grain << " bytes per grain)\n";
  out << "run time        ~" << e.seconds_estimate / 3600.0 << " h on " << e.threads << " thread(s) for "
      << e.grain_steps << " grain-steps (" << (e.settle_steps > 0 ? "settling at most " : "") ;
  if (e.settle_steps > 0) out << e.settle_steps << " + ";
  out << s.steps << " flow steps; assumes " << e.rate_per_thread << " grain-steps/s per thread)\n";
  if (s.until_steady)
    out << "until steady    stops once steady for run.sample_time = " << s.sample_time
        << " tau (or at rest), at most run.steps; test: window " << s.steady_window << " tau, " << s.steady_sigmas
        << " sigma, tolerance " << s.steady_tolerance << ", rest energy " << s.steady_rest_energy << ", "
        << s.steady_blocks << " blocks, min " << s.steady_min_windows << " windows, accel ratio "
        << s.steady_accel_ratio << " (plugflow-analyze steady applies the same test)\n";
}

bool dt_above_limit(const Scene& s, const SceneEstimates& e, std::ostream& err) {
  if (s.dt <= e.collision.stability_limit) return false;
  err << s.source << ": run.dt = " << s.dt << " is above the stability limit " << e.collision.stability_limit
      << " of the contact law (2/omega_max with omega_max^2 = 24 k/m); lower run.dt or pass --force\n";
  return true;
}

}  // namespace plugflow

// Head-on collision of two free grains against the closed form of SPEC 3
// (damped linear spring, gamma_n a rate: omega0^2 = kn/meff, eta = gamma_n/2,
// t_c = pi / sqrt(omega0^2 - eta^2), e_n = exp(-eta t_c)), for each dt given.
// Contact time from the overlap's zero crossings, interpolated linearly
// (as tests/test_collision.cpp does). The result depends on where in a step
// the contact begins, so each dt is run from kOffsets initial gaps spread
// over one step: mean, and the largest deviation from the closed form.
//
//   build/bench/head_on [DT ...]     (default 2.5e-5 5e-5 1e-4 2e-4 4e-4 8e-4)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "engine/simulation.hpp"
#include "engine/stability.hpp"

using namespace plugflow;

namespace {
struct Outcome {
  double restitution, contact_time;
};

std::size_t index_of(const GrainStore& g, std::int64_t id) {
  for (std::size_t i = 0; i < g.size(); ++i)
    if (g.id[i] == id) return i;
  return g.size();
}

constexpr int kOffsets = 16;

// Grains of diameter 1, mass 1, approaching along x at relative speed 1,
// gap d apart; no gravity.
Outcome head_on(double dt, double gap) {
  Simulation sim;
  sim.box = Box{10.0, 10.0};
  sim.settings.dt = dt;
  sim.settings.gravity_g = 0.0;
  sim.settings.angle_deg = 0.0;
  std::size_t i = sim.grains.add(1, 4.0, 5.0, 5.0, 0.5, 1.0, false);
  sim.grains.vx[i] = 0.5;
  i = sim.grains.add(2, 5.0 + gap, 5.0, 5.0, 0.5, 1.0, false);
  sim.grains.vx[i] = -0.5;
  sim.setup();
  double t_begin = -1, t_end = -1, prev_overlap = -gap;
  while (sim.time() < 0.05) {
    sim.advance();
    const std::size_t a = index_of(sim.grains, 1), b = index_of(sim.grains, 2);
    const double overlap = 1.0 - std::fabs(sim.grains.x[b] - sim.grains.x[a]);
    if (prev_overlap <= 0 && overlap > 0) t_begin = sim.time() - dt * overlap / (overlap - prev_overlap);
    if (prev_overlap > 0 && overlap <= 0) t_end = sim.time() - dt * overlap / (overlap - prev_overlap);
    prev_overlap = overlap;
  }
  const std::size_t a = index_of(sim.grains, 1), b = index_of(sim.grains, 2);
  return {sim.grains.vx[b] - sim.grains.vx[a], t_end - t_begin};
}
}  // namespace

int main(int argc, char** argv) {
  std::vector<double> dts;
  for (int k = 1; k < argc; ++k) dts.push_back(std::atof(argv[k]));
  if (dts.empty()) dts = {2.5e-5, 5e-5, 1e-4, 2e-4, 4e-4, 8e-4};
  const ContactParams params;
  const CollisionEstimates exact = collision_estimates(params, 1.0, 1e-4);
  std::printf("# head-on pair, kn %g, gamma_n %g: closed form e_n %.6f, t_c %.6e tau; %d contact phases per dt\n",
              params.kn, params.gamma_n, exact.restitution, exact.contact_time, kOffsets);
  std::printf("%10s %8s %10s %12s %12s %12s %12s %12s\n", "dt", "t_c/dt", "e_n", "e_n rel err", "e_n max err",
              "t_c", "t_c rel err", "t_c max err");
  for (double dt : dts) {
    double en = 0, tc = 0, en_max = 0, tc_max = 0;
    for (int k = 0; k < kOffsets; ++k) {
      const Outcome o = head_on(dt, 0.01 + dt * k / kOffsets);
      en += o.restitution / kOffsets;
      tc += o.contact_time / kOffsets;
      en_max = std::max(en_max, std::fabs(o.restitution / exact.restitution - 1.0));
      tc_max = std::max(tc_max, std::fabs(o.contact_time / exact.contact_time - 1.0));
    }
    std::printf("%10.3e %8.2f %10.6f %12.3e %12.3e %12.6e %12.3e %12.3e\n", dt, exact.contact_time / dt, en,
                en / exact.restitution - 1.0, en_max, tc, tc / exact.contact_time - 1.0, tc_max);
  }
}

// Head-on collision of two free grains against the closed form of SPEC 3
// (damped linear spring, gamma_n a rate: omega0^2 = kn/meff, eta = gamma_n/2,
// t_c = pi / sqrt(omega0^2 - eta^2), e_n = exp(-eta t_c)), for each dt given.
// Measured by engine/stability.hpp measure_head_on, as tests/test_collision.cpp
// does (contact time from the overlap's interpolated zero crossings). The result depends on where in a step
// the contact begins, so each dt is run from kOffsets initial gaps spread
// over one step: mean, and the largest deviation from the closed form.
//
//   build/bench/head_on [DT ...]     (default 2.5e-5 5e-5 1e-4 2e-4 4e-4 8e-4)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "engine/contact_params.hpp"
#include "engine/stability.hpp"

using namespace plugflow;

namespace {
constexpr int kOffsets = 16;  // contact phases per dt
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
      const MeasuredCollision o = measure_head_on(params, dt, 0.01 + dt * k / kOffsets);
      en += o.restitution / kOffsets;
      tc += o.contact_time / kOffsets;
      en_max = std::max(en_max, std::fabs(o.restitution / exact.restitution - 1.0));
      tc_max = std::max(tc_max, std::fabs(o.contact_time / exact.contact_time - 1.0));
    }
    std::printf("%10.3e %8.2f %10.6f %12.3e %12.3e %12.6e %12.3e %12.3e\n", dt, exact.contact_time / dt, en,
                en / exact.restitution - 1.0, en_max, tc, tc / exact.contact_time - 1.0, tc_max);
  }
}

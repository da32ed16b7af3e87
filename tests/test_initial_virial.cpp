// The step-0 frame's virial, asked for piece by piece after setup()
// (Simulation::initial_virial): the same values, bit for bit, as one
// evaluation of all grains with a virial, in pieces of any size; and
// asking for it leaves the run as it was.
#include <doctest/doctest.h>

#include <vector>

#include "engine/force_loop.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

namespace {

// A cohesive, damped pile after 20000 steps (2 tau: it has landed) (contacts, sliding, cohesive
// pairs), taken as the start of a new run: setup() evaluates it once.
Simulation settled_start() {
  Simulation sim = falling_pile(300, 0.8);
  sim.params.gamma_t = 20.0;
  sim.setup();
  for (int k = 1; k <= 20000; ++k) sim.advance(false, nullptr, true);
  sim.records.write_back(sim.grains, sim.list.flow);
  Simulation start = falling_pile(300, 0.8);
  start.params.gamma_t = 20.0;
  start.grains = sim.grains;
  start.setup();
  return start;
}

std::vector<double> state(const Simulation& sim) {
  std::vector<double> s;
  const GrainStore& g = sim.grains;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (double v : {g.x[i], g.y[i], g.z[i], g.vx[i], g.vy[i], g.vz[i], g.wx[i], g.wy[i], g.wz[i]}) s.push_back(v);
  return s;
}

}  // namespace

TEST_CASE("initial virial: in pieces of any size, bit for bit the virial of one evaluation of all grains") {
  Simulation sim = settled_start();
  const std::size_t n = sim.grains.size();
  REQUIRE(sim.last_measured.contacts > 100);

  // The evaluation setup() made, once more on a copy, with the whole virial.
  Simulation copy = sim;
  ForceRequest r;
  r.dt = copy.settings.dt;
  copy.gravity_vector(r.gravity);
  r.advance_history = false;
  r.measure = true;
  std::vector<double> whole;
  r.virial = &whole;
  compute_forces(copy.grains, copy.list, copy.box, copy.params, r);
  REQUIRE(whole.size() == 9 * n);
  double largest = 0.0;
  for (double v : whole) largest = std::max(largest, std::abs(v));
  CHECK(largest > 1.0);  // real contact forces (m g d), not zeros

  for (std::size_t piece : {n, std::size_t{1}, std::size_t{5}, std::size_t{13}, std::size_t{64}, n - 3}) {
    std::vector<double> joined, part;
    for (std::size_t first = 0; first < n; first += piece) {
      const std::size_t count = std::min(piece, n - first);
      sim.initial_virial(first, count, part);
      REQUIRE(part.size() == 9 * count);
      joined.insert(joined.end(), part.begin(), part.end());
    }
    CHECK_MESSAGE(joined == whole, "pieces of " << piece << " grains");
  }
}

TEST_CASE("initial virial: asking for it leaves the run bit for bit as it was, and only before the first step") {
  Simulation asked = settled_start(), not_asked = asked;
  std::vector<double> part;
  for (std::size_t first = 0; first < asked.grains.size(); first += 50)
    asked.initial_virial(first, std::min<std::size_t>(50, asked.grains.size() - first), part);
  for (int k = 1; k <= 500; ++k) {
    asked.advance(k % 100 == 0, nullptr, k % 100 != 99);
    not_asked.advance(k % 100 == 0, nullptr, k % 100 != 99);
  }
  asked.records.write_back(asked.grains, asked.list.flow);
  not_asked.records.write_back(not_asked.grains, not_asked.list.flow);
  CHECK(state(asked) == state(not_asked));
  CHECK(asked.budget.initial_kinetic == not_asked.budget.initial_kinetic);
  CHECK_THROWS_AS(asked.initial_virial(0, 10, part), std::logic_error);
}

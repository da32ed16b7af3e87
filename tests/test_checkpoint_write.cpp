// The run loop writes checkpoints straight from the simulation (no copy of
// the state); the file must be the one a captured CheckpointState gives, and
// read back to the same state.
#include <doctest/doctest.h>

#include "cli_runner.hpp"
#include "io/checkpoint.hpp"
#include "sim_fixtures.hpp"

using namespace plugflow;
using namespace plugflow::testing;

TEST_CASE("checkpoint: written from the simulation, byte for byte the file of a captured state") {
  Simulation sim = falling_pile(300, 0.8);
  sim.settings.log_contacts = true;
  sim.setup();
  while (sim.time() < 3.0) sim.advance();
  REQUIRE(sim.list.extract_history(sim.grains).records().size() > 50);  // history to write
  ScratchDir dir;
  const std::string direct = dir.path_of("direct.pfck"), captured = dir.path_of("captured.pfck");
  write_checkpoint(direct, sim, "scene text", 17);
  write_checkpoint(captured, capture_checkpoint(sim, "scene text", 17));
  const std::string a = read_file(direct), b = read_file(captured);
  REQUIRE(a.size() > 300 * 8 * 20);
  CHECK(a == b);
  const CheckpointState back = read_checkpoint(direct);
  CHECK(back.step == sim.step);
  CHECK(back.contact_log_rows == 17);
  CHECK(back.grains.x == sim.grains.x);
  CHECK(back.contacts.size() == sim.list.extract_history(sim.grains).records().size());
}

TEST_CASE("checkpoint: a reordered list's slot order streams to the file as the captured state writes it") {
  Simulation sim = falling_pile(2500, 0.0, 10.0);
  sim.setup();
  while (sim.time() < 0.3) sim.advance();
  sim.list.reorder(sim.grains, sim.box);  // as a long-lived list is (FlowReference)
  REQUIRE(sim.list.reordered());
  REQUIRE(sim.list.slot_count() > 2 * 4096);  // more than one of the writer's pieces, and a partial last one
  ScratchDir dir;
  const std::string direct = dir.path_of("direct.pfck"), captured = dir.path_of("captured.pfck");
  write_checkpoint(direct, sim, "scene text", 0);
  const CheckpointState state = capture_checkpoint(sim, "scene text", 0);
  REQUIRE(state.slot_order.size() == sim.list.slot_count());
  write_checkpoint(captured, state);
  CHECK(read_file(direct) == read_file(captured));
  CHECK(read_checkpoint(direct).slot_order == sim.list.slot_order());
}

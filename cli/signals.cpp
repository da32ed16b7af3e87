#include "cli/signals.hpp"

#include <csignal>

namespace plugflow::signals {

namespace {
volatile std::sig_atomic_t g_stop = 0;
volatile std::sig_atomic_t g_checkpoint = 0;

extern "C" void on_stop(int sig) { g_stop = sig; }
extern "C" void on_checkpoint(int) { g_checkpoint = 1; }
}  // namespace

void install() {
  struct sigaction stop {};
  stop.sa_handler = on_stop;
  sigemptyset(&stop.sa_mask);
  sigaction(SIGTERM, &stop, nullptr);
  sigaction(SIGINT, &stop, nullptr);
  struct sigaction checkpoint {};
  checkpoint.sa_handler = on_checkpoint;
  sigemptyset(&checkpoint.sa_mask);
  checkpoint.sa_flags = SA_RESTART;
  sigaction(SIGUSR1, &checkpoint, nullptr);
}

int stop_requested() { return g_stop; }

bool checkpoint_requested() { return g_checkpoint != 0; }

bool take_checkpoint_request() {
  if (!g_checkpoint) return false;
  g_checkpoint = 0;
  return true;
}

}  // namespace plugflow::signals

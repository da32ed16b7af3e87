#pragma once
// SIGTERM / SIGINT: checkpoint and stop; SIGUSR1: checkpoint and carry on.
// The handlers only set flags; the run loop acts on them between steps.

namespace plugflow::signals {

void install();
// The signal that asked the run to stop (SIGTERM or SIGINT), or 0.
int stop_requested();
// True once per SIGUSR1.
bool take_checkpoint_request();
// Whether a SIGUSR1 waits to be taken (does not take it).
bool checkpoint_requested();

}  // namespace plugflow::signals

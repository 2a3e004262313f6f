// SIGINT and SIGTERM for a run: stop cleanly at any moment. The signals are blocked in
// every thread and taken by one watcher thread (sigwait), so no code runs in a signal
// handler. During setup (meshing, settling: long calls that cannot be interrupted) the
// watcher runs the stop action (e.g. write summary.json), removes the temporary files
// in progress (tools/io/atomic_file.h) and ends the process with 128 + the signal;
// without a stop action (the loop polls StopSignal() after each frame) it only records
// the signal.
#pragma once

#include <functional>

namespace softservo::signals {

// Blocks SIGINT and SIGTERM in the calling thread (and so in the threads it starts
// later: call it before any) and starts the watcher. Ignores SIGXFSZ, so a write over a
// file size limit (ulimit -f) fails with EFBIG instead of ending the process. Once.
void StartStopWatcher();

// The first stop signal received (SIGINT, SIGTERM), 0 while none.
int StopSignal();

// From now on a stop signal runs action(signal) on the watcher thread, then ends the
// process; if one came already, that happens now. ClearStopAction: back to recording.
void SetStopAction(std::function<void(int)> action);
void ClearStopAction();

// "SIGINT", "SIGTERM".
const char* StopSignalName(int sig);

}  // namespace softservo::signals

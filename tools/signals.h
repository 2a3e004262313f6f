// The signals of the whole program, for every command (main starts it before any
// thread):
//   * SIGINT, SIGTERM, SIGHUP, SIGQUIT stop cleanly: they are blocked in every thread and
//     taken by one watcher thread (sigwait), so no code runs in a signal handler. The
//     watcher first runs the stop hooks (the rig's: stop the arm, at once), then, during
//     setup (meshing, settling: long calls that cannot be interrupted), the stop action
//     (e.g. write summary.json), removes the temporary files in progress
//     (io/atomic_file.h) and ends the process with 128 + the signal (the default,
//     with an empty action, until a command sets its own); after ClearStopAction (a loop
//     polls StopSignal() after each frame) it only records the signal.
//   * SIGTSTP (Ctrl-Z), SIGTTIN, SIGTTOU (the terminal's suspend signals) are taken by the
//     watcher too. With no stop hook (nothing moves) it suspends the process at once
//     (SIGSTOP), as their default action would. With one (an arm moving), the signal is
//     recorded as the stop signal, the hooks run (the arm stops), and only then is the
//     process suspended; resumed (SIGCONT), the command ends as for a stop signal (exit
//     128 + the signal). A suspended process cannot stop a robot that still moves: the
//     arm is stopped before the process stops. (SIGSTOP and SIGKILL cannot be caught:
//     there the hardware E-stop is the guard, docs/commands.md#estop.)
//   * SIGABRT, SIGSEGV, SIGBUS (best effort, as ViSP's vpRobotViper850 does): a handler
//     runs the stop hooks in the failing thread, then the signal's default action (the
//     process still dies of it: a sweep records it "crashed").
//   * SIGPIPE is ignored: a write to a closed pipe fails with EPIPE (the console's
//     progress lines stop, the run goes on); SIGXFSZ too: a write over a file size limit
//     (ulimit -f) fails with EFBIG.
#pragma once

#include <functional>

namespace softservo::signals {

// Blocks the stop signals in the calling thread (and so in the threads it starts later:
// call it before any), starts the watcher, installs the fatal handlers, ignores SIGPIPE
// and SIGXFSZ. Once; later calls do nothing.
void StartStopWatcher();

// Installs the SIGABRT / SIGSEGV / SIGBUS handlers again (a driver that installed its
// own, as vpRobotViper850's constructor does).
void InstallFatalHandlers();

// In a forked child before exec: the stop signals unblocked, SIGPIPE and the fatal
// signals back to their defaults. Async-signal-safe.
void PrepareChildProcess();

// The first stop signal received (SIGINT, SIGTERM, SIGHUP, SIGQUIT; a suspend signal
// while a stop hook was installed), 0 while none.
int StopSignal();

// A stop hook: called with the signal on the watcher thread when a stop signal arrives
// (once, for the first), or in the failing thread on SIGABRT / SIGSEGV / SIGBUS. It must
// not wait on anything another thread may hold (the rig's stops the arm through its
// lock-free Stop). Returns a handle for RemoveStopHook; at most 8 at once. A hook added
// after a stop signal came runs at once, on the calling thread.
using StopHook = void (*)(void* context, int sig);
int AddStopHook(StopHook hook, void* context);
void RemoveStopHook(int handle);

// From now on a stop signal runs action(signal) on the watcher thread, then ends the
// process; if one came already, that happens now. ClearStopAction: back to recording.
void SetStopAction(std::function<void(int)> action);
void ClearStopAction();

// "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGTSTP", "SIGABRT", ...
const char* StopSignalName(int sig);

}  // namespace softservo::signals

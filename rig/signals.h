// SIGINT and SIGTERM for the rig: the handler only records the signal; the Watchdog's
// thread (rig/safety.h) sees it within milliseconds and stops the arm (zero velocity,
// STATE_STOP), and the run ends `safety_stop` (reason "signal") before summary.json is
// written. vpRobotViper850 installs its own handlers (they SIGKILL the process):
// InstallStopSignals() again after constructing it.
#pragma once

namespace softservo::rig {

void InstallStopSignals();   // SIGINT and SIGTERM -> PendingStopSignal()
void RestoreStopSignals();   // the handlers that were there before the first Install
int PendingStopSignal();     // the signal received (SIGINT, SIGTERM), 0 if none
void ClearStopSignal();
const char* StopSignalName(int signal);  // "SIGINT", "SIGTERM"

}  // namespace softservo::rig

#include "rig/signals.h"

#include <atomic>
#include <csignal>

namespace softservo::rig {
namespace {

std::atomic<int> g_signal{0};
struct sigaction g_previous_int, g_previous_term;
bool g_installed = false;

extern "C" void SoftservoRigOnStopSignal(int signal) { g_signal.store(signal); }

}  // namespace

void InstallStopSignals() {
  struct sigaction action = {};
  action.sa_handler = SoftservoRigOnStopSignal;
  sigemptyset(&action.sa_mask);
  if (!g_installed) {
    sigaction(SIGINT, &action, &g_previous_int);
    sigaction(SIGTERM, &action, &g_previous_term);
    g_installed = true;
  } else {
    sigaction(SIGINT, &action, nullptr);
    sigaction(SIGTERM, &action, nullptr);
  }
}

void RestoreStopSignals() {
  if (!g_installed) return;
  sigaction(SIGINT, &g_previous_int, nullptr);
  sigaction(SIGTERM, &g_previous_term, nullptr);
  g_installed = false;
}

int PendingStopSignal() { return g_signal.load(); }
void ClearStopSignal() { g_signal.store(0); }

const char* StopSignalName(int signal) {
  if (signal == SIGINT) return "SIGINT";
  if (signal == SIGTERM) return "SIGTERM";
  return "signal";
}

}  // namespace softservo::rig

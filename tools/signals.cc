#include "tools/signals.h"

#include <pthread.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <mutex>
#include <thread>

#include "tools/io/atomic_file.h"

namespace softservo::signals {
namespace {

std::atomic<int> g_signal{0};
std::mutex g_mutex;  // guards g_action; held while the action runs
std::function<void(int)> g_action;

sigset_t StopSet() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  return set;
}

[[noreturn]] void StopNow(int sig) {
  try {
    g_action(sig);
  } catch (...) {
    // (the action reports its own failures; the process ends regardless)
  }
  io::RemoveTemporaryFiles();
  ::_exit(128 + sig);
}

extern "C" void Pending(int) {}  // (never runs: the signals are blocked, sigwait takes them)

void Watch() {
  const sigset_t set = StopSet();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    int none = 0;
    g_signal.compare_exchange_strong(none, sig);
    std::lock_guard<std::mutex> lock(g_mutex);
    if (g_action) StopNow(g_signal.load());
  }
}

}  // namespace

void StartStopWatcher() {
  static std::once_flag once;
  std::call_once(once, [] {
    std::signal(SIGXFSZ, SIG_IGN);
    // a handler, not SIG_IGN (a background job's SIGINT): an ignored signal never reaches sigwait
    std::signal(SIGINT, Pending);
    std::signal(SIGTERM, Pending);
    const sigset_t set = StopSet();
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    std::thread(Watch).detach();
  });
}

int StopSignal() { return g_signal.load(); }

void SetStopAction(std::function<void(int)> action) {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_action = std::move(action);
  if (g_action && g_signal.load() != 0) StopNow(g_signal.load());
}

void ClearStopAction() {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_action = nullptr;
}

const char* StopSignalName(int sig) { return sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : "a signal"; }

}  // namespace softservo::signals

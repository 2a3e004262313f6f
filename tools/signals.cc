#include "tools/signals.h"

#include <pthread.h>
#include <string.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <mutex>
#include <thread>

#include "io/atomic_file.h"

namespace softservo::signals {
namespace {

constexpr int kStopSignals[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT};
constexpr int kSuspendSignals[] = {SIGTSTP, SIGTTIN, SIGTTOU};  // (the terminal's; SIGSTOP cannot be caught)
constexpr int kFatalSignals[] = {SIGABRT, SIGSEGV, SIGBUS};
constexpr int kMaxHooks = 8;

std::atomic<int> g_signal{0};
std::mutex g_mutex;  // guards g_action; held while the action runs
std::function<void(int)> g_action;

// the hooks: a slot is free while its function is null (lock-free: the fatal handler reads them)
struct Hook {
  std::atomic<StopHook> fn{nullptr};
  std::atomic<void*> context{nullptr};
};
Hook g_hooks[kMaxHooks];
std::atomic<bool> g_hooks_ran{false};
std::atomic<int> g_hooks_running{0};  // watcher calls in progress (RemoveStopHook waits for them)

// The signals the watcher takes: the stop signals and the suspend signals.
sigset_t StopSet() {
  sigset_t set;
  sigemptyset(&set);
  for (int sig : kStopSignals) sigaddset(&set, sig);
  for (int sig : kSuspendSignals) sigaddset(&set, sig);
  return set;
}

bool IsSuspendSignal(int sig) {
  for (int s : kSuspendSignals)
    if (s == sig) return true;
  return false;
}

bool AnyHook() {
  for (const Hook& h : g_hooks)
    if (h.fn.load() != nullptr) return true;
  return false;
}

void RunHooks(int sig) {
  for (Hook& h : g_hooks) {
    void* context = h.context.load();
    if (StopHook fn = h.fn.load()) fn(context, sig);
  }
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

extern "C" void OnFatalSignal(int sig) {
  // best effort: the hooks stop what moves, then the default action ends the process
  RunHooks(sig);
  signal(sig, SIG_DFL);
  raise(sig);
}

void Watch() {
  const sigset_t set = StopSet();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    if (IsSuspendSignal(sig) && !AnyHook()) {  // nothing moves: suspend, as the default action would
      kill(getpid(), SIGSTOP);
      continue;
    }
    // (a suspend signal with something that moves: that is stopped first, the process
    // then suspended; resumed, the command ends as for a stop signal)
    int none = 0;
    g_signal.compare_exchange_strong(none, sig);
    if (!g_hooks_ran.exchange(true)) {
      ++g_hooks_running;
      RunHooks(sig);
      --g_hooks_running;
    }
    if (IsSuspendSignal(sig)) kill(getpid(), SIGSTOP);
    std::lock_guard<std::mutex> lock(g_mutex);
    if (g_action) StopNow(g_signal.load());
  }
}

}  // namespace

void InstallFatalHandlers() {
  struct sigaction action = {};
  action.sa_handler = OnFatalSignal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_NODEFER;
  for (int sig : kFatalSignals) sigaction(sig, &action, nullptr);
}

void StartStopWatcher() {
  static std::once_flag once;
  std::call_once(once, [] {
    std::signal(SIGXFSZ, SIG_IGN);
    std::signal(SIGPIPE, SIG_IGN);
    // a handler, not SIG_IGN (a background job's SIGINT): an ignored signal never reaches sigwait
    for (int sig : kStopSignals) std::signal(sig, Pending);
    for (int sig : kSuspendSignals) std::signal(sig, Pending);
    const sigset_t set = StopSet();
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    InstallFatalHandlers();
    {
      std::lock_guard<std::mutex> lock(g_mutex);
      g_action = [](int) {};  // until a command says otherwise: a stop signal ends the process
    }
    std::thread(Watch).detach();
  });
}

void PrepareChildProcess() {
  const sigset_t set = StopSet();
  pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_DFL);
  for (int sig : kFatalSignals) signal(sig, SIG_DFL);
}

int StopSignal() { return g_signal.load(); }

int AddStopHook(StopHook hook, void* context) {
  static std::mutex add_mutex;  // (one writer at a time; readers need no lock)
  std::lock_guard<std::mutex> lock(add_mutex);
  for (int i = 0; i < kMaxHooks; ++i) {
    if (g_hooks[i].fn.load() != nullptr) continue;
    g_hooks[i].context.store(context);
    g_hooks[i].fn.store(hook);
    if (const int sig = g_signal.load(); sig != 0 && g_hooks_ran.load()) hook(context, sig);
    return i;
  }
  return -1;
}

void RemoveStopHook(int handle) {
  if (handle < 0 || handle >= kMaxHooks) return;
  g_hooks[handle].fn.store(nullptr);
  while (g_hooks_running.load() != 0) std::this_thread::yield();  // (its context may end after this)
  g_hooks[handle].context.store(nullptr);
}

void SetStopAction(std::function<void(int)> action) {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_action = std::move(action);
  if (g_action && g_signal.load() != 0) StopNow(g_signal.load());
}

void ClearStopAction() {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_action = nullptr;
}

const char* StopSignalName(int sig) {
  switch (sig) {
    case SIGINT: return "SIGINT";
    case SIGTERM: return "SIGTERM";
    case SIGHUP: return "SIGHUP";
    case SIGQUIT: return "SIGQUIT";
    case SIGTSTP: return "SIGTSTP";
    case SIGTTIN: return "SIGTTIN";
    case SIGTTOU: return "SIGTTOU";
    case SIGABRT: return "SIGABRT";
    case SIGSEGV: return "SIGSEGV";
    case SIGBUS: return "SIGBUS";
  }
  return "a signal";
}

}  // namespace softservo::signals

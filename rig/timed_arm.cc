#include "rig/timed_arm.h"

#include <pthread.h>
#include <semaphore.h>

#include <atomic>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <ctime>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>

namespace softservo::rig {
namespace {

enum RequestKind { kCommand = 0, kRead = 1 };  // a command is dropped once the arm is stopped

// [ns] CLOCK_MONOTONIC (async-signal-safe, unlike what the standard promises of its clocks)
int64_t MonotonicNs() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return int64_t(t.tv_sec) * 1000000000 + t.tv_nsec;
}

constexpr int64_t kStopPollNs = 100000;  // [ns] Stop()'s poll while the thread serves it

struct Request {
  const char* what = "";
  int kind = kRead;
  std::function<void()> run;  // stores its own result or exception
  bool started = false, done = false;
};

}  // namespace

// The driver thread's state, shared with the thread (a thread left inside a hung call
// keeps it, and the arm it owns, alive).
struct TimedArm::Worker {
  Arm* arm = nullptr;
  std::unique_ptr<Arm> owned;  // (destroyed on the thread)
  std::atomic<double> timeout_s{1};
  pthread_t thread_id{};

  std::mutex mutex;                // queue, quit, exited, the requests' flags
  std::condition_variable changed;  // a request done, the thread ended
  std::deque<std::shared_ptr<Request>> queue;
  bool quit = false, exited = false;

  sem_t wake;  // a request posted, a stop requested, quit (sem_post: async-signal-safe)
  std::atomic<bool> stop_requested{false}, stop_served{false};
  // over a public Arm (its Stop thread-safe by core/devices/arm.h): a stop the thread
  // cannot serve goes to the arm's Stop from the stopping thread; over a driver (owned):
  // never
  bool stop_from_any_thread = false;
  std::atomic<bool> stop_direct{false};  // the stop reached the arm that way
  std::atomic<bool> hung{false};                 // a call outlived the timeout: the thread is given up
  std::atomic<const char*> in_call{nullptr};     // the driver call in flight (a literal)
  std::atomic<int64_t> in_call_since_ns{0};
  std::atomic<const char*> hung_call{nullptr};   // the call that outlived the timeout

  Worker() { sem_init(&wake, 0, 0); }
  ~Worker() { sem_destroy(&wake); }

  void Wake() { sem_post(&wake); }
  void Enter(const char* what) {
    in_call_since_ns.store(MonotonicNs());
    in_call.store(what);
  }
  void Leave() { in_call.store(nullptr); }
  void GiveUp(const char* call) {  // (async-signal-safe)
    const char* none = nullptr;
    hung_call.compare_exchange_strong(none, call);
    hung.store(true);
  }

  // Serves the stop first, then the queue in order, until quit.
  void Run() {
    bool ending = false;
    while (!ending) {
      while (sem_wait(&wake) != 0 && errno == EINTR) {
      }
      for (;;) {
        if (stop_requested.load() && !stop_served.load()) {
          Enter("Stop");
          arm->Stop();
          Leave();
          stop_served.store(true);
          continue;
        }
        std::shared_ptr<Request> r;
        {
          std::lock_guard<std::mutex> lock(mutex);
          if (stop_requested.load() && !stop_served.load()) continue;  // (came meanwhile: it goes first)
          if (queue.empty()) {
            ending = quit;
            break;
          }
          r = std::move(queue.front());
          queue.pop_front();
          if (r->kind == kCommand && stop_served.load()) {  // dropped: a stop came first
            r->done = true;
            changed.notify_all();
            continue;
          }
          r->started = true;
        }
        Enter(r->what);
        r->run();
        Leave();
        std::lock_guard<std::mutex> lock(mutex);
        r->done = true;
        changed.notify_all();
      }
    }
    End();
  }
  void End() {
    owned.reset();  // (the arm's own destructor, on its driver thread)
    std::lock_guard<std::mutex> lock(mutex);
    exited = true;
    changed.notify_all();
  }

  std::string Problem() const {
    const char* call = in_call.load();
    if (call) {
      char s[200];
      std::snprintf(s, sizeof s, "its driver thread is inside %s, which has not returned for %.3f s", call,
                    1e-9 * double(MonotonicNs() - in_call_since_ns.load()));
      return s;
    }
    if (const char* h = hung_call.load()) return std::string("its driver thread was given up (its ") + h + " hung)";
    return "";
  }
};

TimedArm::TimedArm(Arm& arm, double timeout_s) : worker_(std::make_shared<Worker>()) {
  worker_->arm = &arm;
  worker_->stop_from_any_thread = true;
  worker_->timeout_s.store(timeout_s);
  std::thread t([w = worker_] { w->Run(); });
  worker_->thread_id = t.native_handle();
  t.detach();  // (joined through Worker::exited: a hung thread is left to its call)
}

TimedArm::TimedArm(std::unique_ptr<Arm> arm, double timeout_s) : TimedArm(*arm, timeout_s) {
  worker_->owned = std::move(arm);
  worker_->stop_from_any_thread = false;
}

TimedArm::~TimedArm() {
  {
    std::lock_guard<std::mutex> lock(worker_->mutex);
    worker_->quit = true;
  }
  worker_->Wake();
  if (worker_->hung.load()) return;  // (the thread ends with its call, if ever)
  std::unique_lock<std::mutex> lock(worker_->mutex);
  const double wait_s = std::max(2.0, 2 * worker_->timeout_s.load());
  worker_->changed.wait_for(lock, std::chrono::duration<double>(wait_s), [&] { return worker_->exited; });
}

template <class F>
auto TimedArm::Call(const char* what, int kind, double timeout_s, F&& f) {
  using R = decltype(f());
  Worker& w = *worker_;
  auto result = std::make_shared<std::optional<std::conditional_t<std::is_void_v<R>, bool, R>>>();
  auto error = std::make_shared<std::exception_ptr>();
  auto request = std::make_shared<Request>();
  request->what = what;
  request->kind = kind;
  request->run = [result, error, f = std::forward<F>(f)]() mutable {
    try {
      if constexpr (std::is_void_v<R>) {
        f();
        *result = true;
      } else {
        *result = f();
      }
    } catch (...) {
      *error = std::current_exception();
    }
  };
  const std::string name = w.arm->Name();
  {
    std::lock_guard<std::mutex> lock(w.mutex);
    if (w.hung.load())
      throw ArmError(name + ": " + what + " refused: " + w.Problem() +
                     "; a stop cannot reach the driver (the hardware E-stop is the guard)");
    if (kind == kCommand && (w.stop_served.load() || w.stop_direct.load())) throw ArmError(name + ": stopped");
    w.queue.push_back(request);
  }
  w.Wake();
  std::unique_lock<std::mutex> lock(w.mutex);
  if (!w.changed.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return request->done; })) {
    // in flight, or queued behind a call in flight: either way that call outlived the timeout
    const char* stuck = request->started ? what : w.in_call.load();
    if (!request->started) std::erase(w.queue, request);
    w.GiveUp(stuck ? stuck : what);
    char s[160];
    std::snprintf(s, sizeof s, " did not return within %.3f s", timeout_s);
    throw ArmError(name + ": the driver's " + (stuck ? stuck : what) + s +
                   (request->started ? "" : std::string(" (") + what + " waited behind it)") +
                   "; the driver's thread is given up: every later call is refused and a stop cannot reach the "
                   "driver (the hardware E-stop is the guard)");
  }
  if (!request->started) throw ArmError(name + ": stopped (" + what + " dropped: a stop came first)");
  if (*error) std::rethrow_exception(*error);
  if constexpr (!std::is_void_v<R>) return std::move(**result);
}

std::string TimedArm::Name() const { return worker_->arm->Name(); }
bool TimedArm::RealTime() const { return worker_->arm->RealTime(); }
Eigen::Vector3d TimedArm::LastCommand() const { return worker_->arm->LastCommand(); }
double TimedArm::timeout_s() const { return worker_->timeout_s.load(); }
void TimedArm::set_timeout_s(double timeout_s) { worker_->timeout_s.store(timeout_s); }
bool TimedArm::StopReached() const noexcept { return worker_->stop_served.load() || worker_->stop_direct.load(); }
int TimedArm::queued() const {
  std::lock_guard<std::mutex> lock(worker_->mutex);
  return static_cast<int>(worker_->queue.size());
}

std::string TimedArm::StopProblem() const {
  if (!worker_->stop_requested.load() || StopReached()) return "";
  const std::string p = worker_->Problem();
  return "the stop has not reached the driver: " + (p.empty() ? std::string("it is pending") : p);
}

// Waits while the thread serves the stop: at most until the call in flight has run for
// the timeout (then it is hung), at most the timeout in all.
void TimedArm::Stop() noexcept {
  Worker& w = *worker_;
  w.stop_requested.store(true);
  if (StopReached()) return;
  w.Wake();
  const bool on_driver_thread = pthread_equal(pthread_self(), w.thread_id);  // (a fatal signal's handler)
  const int64_t start = MonotonicNs(), timeout = int64_t(1e9 * w.timeout_s.load());
  const timespec poll{0, kStopPollNs};
  while (!w.stop_served.load()) {
    const int64_t now = MonotonicNs();
    const char* call = w.in_call.load();
    if (w.hung.load() || on_driver_thread || now - start >= timeout ||
        (call && now - w.in_call_since_ns.load() >= timeout)) {
      if (!on_driver_thread) w.GiveUp(call ? call : "Stop");
      if (w.stop_from_any_thread && !w.stop_direct.exchange(true)) w.arm->Stop();
      return;
    }
    nanosleep(&poll, nullptr);
  }
}

void TimedArm::SetTipVelocity(const Eigen::Vector3d& v_b) {
  Call("SetTipVelocity", kCommand, timeout_s(), [a = worker_->arm, v_b] { a->SetTipVelocity(v_b); });
}
void TimedArm::SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) {
  Call("SetTipTwist", kCommand, timeout_s(), [a = worker_->arm, v_b, w_b] { a->SetTipTwist(v_b, w_b); });
}
// (an arm in wall time only sleeps in Wait, on the caller's thread; a kinematic arm's
// integrates on the driver thread, its timeout dt longer)
void TimedArm::Wait(double dt) {
  if (worker_->arm->RealTime()) return worker_->arm->Wait(dt);
  Call("Wait", kRead, timeout_s() + dt, [a = worker_->arm, dt] { a->Wait(dt); });
}
Eigen::Vector3d TimedArm::TipPosition() {
  return Call("TipPosition", kRead, timeout_s(), [a = worker_->arm] { return a->TipPosition(); });
}
Eigen::Vector3d TimedArm::StickDirection() {
  return Call("StickDirection", kRead, timeout_s(), [a = worker_->arm] { return a->StickDirection(); });
}
Eigen::Isometry3d TimedArm::TipPose() {
  return Call("TipPose", kRead, timeout_s(), [a = worker_->arm] { return a->TipPose(); });
}
ArmJoints TimedArm::Joints() {
  return Call("Joints", kRead, timeout_s(), [a = worker_->arm] { return a->Joints(); });
}

}  // namespace softservo::rig

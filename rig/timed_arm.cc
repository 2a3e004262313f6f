#include "rig/timed_arm.h"

#include <chrono>
#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>

namespace softservo::rig {

// One call at a time: the caller posts a job and waits for it; a job that does not end
// within the timeout poisons the worker (it is left to its call, detached).
struct TimedArm::Worker {
  std::mutex mutex;
  std::condition_variable changed;
  std::function<void()> job;
  bool done = false, quit = false, hung = false;
  std::string hung_call;

  void Run() {
    std::unique_lock<std::mutex> lock(mutex);
    for (;;) {
      changed.wait(lock, [&] { return quit || job; });
      if (quit) return;
      std::function<void()> next = std::move(job);
      job = nullptr;
      lock.unlock();
      next();  // (the job stores its own result or exception)
      lock.lock();
      done = true;
      changed.notify_all();
    }
  }
};

TimedArm::TimedArm(Arm& arm, double timeout_s)
    : arm_(arm), timeout_s_(timeout_s), worker_(std::make_shared<Worker>()) {
  std::thread([w = worker_] { w->Run(); }).detach();
}

TimedArm::~TimedArm() {
  std::lock_guard<std::mutex> lock(worker_->mutex);
  worker_->quit = true;  // (a hung worker ends with its call, if ever)
  worker_->changed.notify_all();
}

template <class F>
auto TimedArm::Call(const char* what, double timeout_s, F&& f) {
  using R = decltype(f());
  auto result = std::make_shared<std::optional<std::conditional_t<std::is_void_v<R>, bool, R>>>();
  auto error = std::make_shared<std::exception_ptr>();
  std::unique_lock<std::mutex> lock(worker_->mutex);
  if (worker_->hung)
    throw ArmError(arm_.Name() + ": " + what + " refused: the driver's " + worker_->hung_call + " never returned");
  worker_->done = false;
  worker_->job = [result, error, f = std::forward<F>(f)]() mutable {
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
  worker_->changed.notify_all();
  if (!worker_->changed.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return worker_->done; })) {
    worker_->hung = true;
    worker_->hung_call = what;
    throw ArmError(arm_.Name() + ": the driver's " + what + " did not return within " + std::to_string(timeout_s) +
                   " s");
  }
  if (*error) std::rethrow_exception(*error);
  if constexpr (!std::is_void_v<R>) return std::move(**result);
}

void TimedArm::SetTipVelocity(const Eigen::Vector3d& v_b) {
  Call("SetTipVelocity", timeout_s_, [a = &arm_, v_b] { a->SetTipVelocity(v_b); });
}
// (Wait sleeps for dt on a real-time arm: its timeout is dt longer)
void TimedArm::Wait(double dt) {
  Call("Wait", timeout_s_ + dt, [a = &arm_, dt] { a->Wait(dt); });
}
Eigen::Vector3d TimedArm::TipPosition() {
  return Call("TipPosition", timeout_s_, [a = &arm_] { return a->TipPosition(); });
}
Eigen::Vector3d TimedArm::StickDirection() {
  return Call("StickDirection", timeout_s_, [a = &arm_] { return a->StickDirection(); });
}
void TimedArm::SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) {
  Call("SetTipTwist", timeout_s_, [a = &arm_, v_b, w_b] { a->SetTipTwist(v_b, w_b); });
}
Eigen::Isometry3d TimedArm::TipPose() {
  return Call("TipPose", timeout_s_, [a = &arm_] { return a->TipPose(); });
}
ArmJoints TimedArm::Joints() {
  return Call("Joints", timeout_s_, [a = &arm_] { return a->Joints(); });
}

}  // namespace softservo::rig

#include "rig/arm_guard.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "rig/timed_arm.h"

namespace softservo::rig {
namespace {

double NowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

double WatchdogPeriod(const SafetyLimits& limits, const Arm& arm, double command_dt) {
  const double k = limits.watchdog_frames * command_dt;
  return arm.RealTime() ? k : std::max(k, limits.watchdog_floor_simulated_s);
}

ArmGuard::ArmGuard(Arm& arm, ForceSource& force, SafetyLimits limits, double command_dt, StopHook on_stop)
    : arm_(arm), force_(force), rules_(std::move(limits)), on_stop_(std::move(on_stop)) {
  watchdog_s_ = WatchdogPeriod(rules_.limits(), arm_, command_dt);
  hold_s_ = arm_.RealTime() ? watchdog_s_ + kWatchdogPoll : command_dt;
  // every driver call on the arm's driver thread (its own, if it comes with one), each an
  // error after the watchdog's period (the watchdog has stopped the arm by then); the
  // stops too, served before any queued call
  timed_ = dynamic_cast<TimedArm*>(&arm_);
  if (!timed_) {
    own_timed_ = std::make_unique<TimedArm>(arm_, watchdog_s_);
    timed_ = own_timed_.get();
  }
  timed_->set_timeout_s(watchdog_s_);
  // the force rules on every sample, from the sensor's reader thread
  force_.SetMonitor([this](const ForceReading& r) {
    if (stopped_.load()) return;
    if (SafetyStop s = rules_.CheckForce(r)) Latch(s);
  });
  watchdog_ = std::make_unique<Watchdog>(*timed_, watchdog_s_, [this](const SafetyStop& s) { Latch(s); });
}

ArmGuard::~ArmGuard() { Shutdown(); }

void ArmGuard::Shutdown() noexcept {
  force_.SetMonitor(nullptr);
  watchdog_.reset();
  timed_->Stop();
}

void ArmGuard::Sent() {
  if (watchdog_) watchdog_->Kick();
  last_command_wall_.store(NowS());
}

void ArmGuard::Holding() {
  if (watchdog_) watchdog_->Disarm();
}

// The stop is recorded first (the first wins, whichever thread then waits longer for the
// driver), then sent; one that could not reach the driver says so in the reason; then
// the hook hears of it (after the arm's Stop: logging never delays a stop).
void ArmGuard::Latch(const SafetyStop& stop) noexcept {
  const double now = NowS();
  bool first = false;
  try {
    std::lock_guard<std::mutex> lock(stop_mutex_);
    if (!stop_) stop_ = stop, first = true;
  } catch (...) {  // (the arm is stopped below; only the record of why is lost)
  }
  if (!stopped_.exchange(true) && last_command_wall_.load() >= 0)
    stop_after_command_s_.store(now - last_command_wall_.load());
  timed_->Stop();  // (served before any queued driver call; waits at most the timeout)
  if (first && !timed_->StopReached()) {
    try {
      const std::string problem = timed_->StopProblem();
      std::lock_guard<std::mutex> lock(stop_mutex_);
      stop_.reason += "; " + problem + ": only the hardware E-stop stops the arm now (docs/commands.md#estop)";
    } catch (...) {
    }
  }
  if (!on_stop_) return;
  try {
    on_stop_(first ? this->stop() : stop, first);
  } catch (...) {  // (the arm is stopped; only the hook's work, a log line, is lost)
  }
}

SafetyStop ArmGuard::stop() const {
  std::lock_guard<std::mutex> lock(stop_mutex_);
  return stop_;
}

GuardedArm::GuardedArm(Arm& arm, ForceSource& force, SafetyLimits limits, double command_dt, StopHook on_stop)
    : guard_(arm, force, std::move(limits), command_dt, std::move(on_stop)) {}

template <class F>
auto GuardedArm::Guarded(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::exception& e) {
    guard_.Latch({SafetyStopKind::kDriverError, std::string("arm: ") + e.what()});
    throw;
  }
}

Eigen::Vector3d GuardedArm::TipPosition() { return Guarded([&] { return guard_.timed_arm().TipPosition(); }); }
Eigen::Vector3d GuardedArm::StickDirection() { return Guarded([&] { return guard_.timed_arm().StickDirection(); }); }
ArmJoints GuardedArm::Joints() { return Guarded([&] { return guard_.timed_arm().Joints(); }); }
Eigen::Isometry3d GuardedArm::TipPose() { return Guarded([&] { return guard_.timed_arm().TipPose(); }); }

void GuardedArm::SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) {
  auto refuse = [&](const SafetyStop& s) {
    guard_.Latch(s);
    throw ArmError(guard_.stop().reason);
  };
  if (guard_.stopped()) throw ArmError(guard_.stop().reason);  // (latched before: the arm stopped then)
  Arm& arm = guard_.timed_arm();
  const Eigen::Vector3d tip = TipPosition();
  SafetyStop stop = guard_.rules().Check(tip, Joints(), guard_.force().Latest());
  const Eigen::Vector3d held = tip + v_b * guard_.hold_s();
  const SafetyLimits& l = guard_.rules().limits();
  if (!stop && !((held.array() >= l.box_min.array()).all() && (held.array() <= l.box_max.array()).all())) {
    char s[300];
    std::snprintf(s, sizeof s, "the command would take the tip from (%.1f, %.1f, %.1f) mm to (%.1f, %.1f, %.1f) mm "
                  "within %.0f ms (the longest the arm holds a command), outside the workspace box",
                  1e3 * tip.x(), 1e3 * tip.y(), 1e3 * tip.z(), 1e3 * held.x(), 1e3 * held.y(), 1e3 * held.z(),
                  1e3 * guard_.hold_s());
    stop = {SafetyStopKind::kWorkspace, s};
  }
  if (stop) refuse(stop);
  Guarded([&] { arm.SetTipTwist(v_b, w_b); });
  if (v_b.isZero() && w_b.isZero()) {
    guard_.Holding();
  } else {
    guard_.Sent();
  }
  // a stop latched while the command was sent (the sensor's, the watchdog's thread): the
  // arm stopped again, after the command (the stop is already latched and handed on)
  if (guard_.stopped()) {
    arm.Stop();
    throw ArmError(guard_.stop().reason);
  }
}

void GuardedArm::Wait(double dt) {
  Guarded([&] { guard_.timed_arm().Wait(dt); });
  if (guard_.stopped()) throw ArmError(guard_.stop().reason);
}

}  // namespace softservo::rig

// The guards an arm moves under, for every command that moves one (`softservo rig`'s
// RigBackend, `softservo calibrate --capture`'s GuardedArm): built in one place, here.
//
//   * the driver's calls on the arm's driver thread, a TimedArm (rig/timed_arm.h): the
//     arm's own when it comes behind one (the ViSP robots, rig/visp_arms.h), else one made
//     here; its timeout is the watchdog's period: a hung call is an ArmError, not a hung
//     command;
//   * the Watchdog (rig/safety.h): no command within its period stops the arm;
//   * the force rules (SafetyLayer::CheckForce) on every sample, from the sensor's reader
//     thread (ForceSource::SetMonitor);
//   * a latched stop: the first SafetyStop wins, recorded first and then sent through the
//     driver thread (TimedArm::Stop: served before any queued call, it may wait at most
//     the timeout for a call in flight, so a later stop cannot overtake the record) from
//     whichever thread saw it — the watchdog's, the sensor's, a signal's hook (Latch) —
//     and the arm stays stopped; a stop that could not reach a hung driver says so in the
//     first stop's reason (TimedArm::StopProblem: only the hardware E-stop stops it);
//     every stop latched, the first and any later one, is then handed to the guard's
//     on_stop hook (the rig's lab log, rig/lab_log.h) from the thread that latched it:
//     one place every stop goes through.
// RigBackend adds the loop's per-frame rules (SafetyLayer::Check and Command); GuardedArm
// adds the same stop rules to every twist it is given.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>

#include "core/devices/arm.h"
#include "core/devices/force_source.h"
#include "rig/safety.h"
#include "rig/timed_arm.h"

namespace softservo::rig {

// The watchdog's period [s]: k command periods, at least limits.watchdog_floor_simulated_s
// for an arm that does not move in wall time.
double WatchdogPeriod(const SafetyLimits& limits, const Arm& arm, double command_dt);

// Called for every stop latched, after the arm's Stop, from the thread that latched it
// (the caller's, the force sensor's, the watchdog's, a signal's hook): `stop` as recorded
// (the first's reason with what kept it from a hung driver), `first`: the run's stop.
// Its exceptions are swallowed (the arm is stopped; only the hook's work is lost).
using StopHook = std::function<void(const SafetyStop& stop, bool first)>;

class ArmGuard {
 public:
  // Starts the force monitor and the watchdog (armed by the first Sent). `arm` and `force`
  // must outlive the guard; `command_dt` [s]: the period the caller commands the arm at;
  // `on_stop` (may be empty) is called for every stop latched from here on.
  ArmGuard(Arm& arm, ForceSource& force, SafetyLimits limits, double command_dt, StopHook on_stop = nullptr);
  ~ArmGuard();  // Shutdown()
  ArmGuard(const ArmGuard&) = delete;
  ArmGuard& operator=(const ArmGuard&) = delete;

  // The arm as a guarded caller calls it: its driver thread, each driver call with the
  // watchdog's period as its timeout.
  Arm& timed_arm() { return *timed_; }
  Arm& raw_arm() const { return arm_; }
  ForceSource& force() { return force_; }
  const SafetyLayer& rules() const { return rules_; }

  // A command was sent now: the watchdog restarts its period (and is armed).
  void Sent();
  // The arm holds zero velocity now: nothing moves until the next command, so the
  // watchdog waits for it (calibrate --capture holds the arm still while it grabs).
  void Holding();
  // Stops the arm now and latches `stop` (the first wins), then calls on_stop. Any
  // thread; never throws.
  void Latch(const SafetyStop& stop) noexcept;
  bool stopped() const { return stopped_.load(); }
  SafetyStop stop() const;  // the first stop, if any
  // The monitor and the watchdog end, the arm is stopped. Never throws; idempotent.
  void Shutdown() noexcept;

  double watchdog_s() const { return watchdog_s_; }
  // The longest the arm may hold a command [s]: one command period on an arm that does
  // not move in wall time, the watchdog's period (and its poll) on one that does.
  double hold_s() const { return hold_s_; }
  // [s] wall time from the last command sent to the first stop (-1: no stop, or none sent)
  double stop_after_last_command_s() const { return stop_after_command_s_.load(); }

 private:
  Arm& arm_;
  ForceSource& force_;
  SafetyLayer rules_;  // (const use only: CheckForce from the sensor's thread)
  StopHook on_stop_;   // (set before the threads start; const after)
  double watchdog_s_ = 0, hold_s_ = 0;
  std::unique_ptr<TimedArm> own_timed_;  // arm_'s driver thread, when it has none of its own
  TimedArm* timed_ = nullptr;             // the arm's driver thread (arm_ itself, or own_timed_)
  mutable std::mutex stop_mutex_;
  SafetyStop stop_;
  std::atomic<bool> stopped_{false};
  std::atomic<double> last_command_wall_{-1}, stop_after_command_s_{-1};  // [s]
  std::unique_ptr<Watchdog> watchdog_;
};

// An Arm under an ArmGuard, for a command that moves the arm itself (not through the
// loop's RigBackend): every twist passes the stop rules first — a stop latched by the
// guard's threads, the force (SafetyLayer::CheckForce), the tip inside the workspace box
// now and over the longest it may hold the twist (hold_s), the joints off their limits
// (SafetyLayer::Check) — and a stop is latched (the arm stopped) and thrown as ArmError
// with its reason (every later call of a command or a Wait throws it again), so the caller
// stops with it. The box is the limits' box at the arm's
// tip (TipPosition: the stick's tip, through the mount's eMc). A zero twist tells the
// guard the arm holds still (ArmGuard::Holding). Driver exceptions latch `driver_error`.
class GuardedArm final : public Arm {
 public:
  GuardedArm(Arm& arm, ForceSource& force, SafetyLimits limits, double command_dt, StopHook on_stop = nullptr);

  std::string Name() const override { return guard_.raw_arm().Name(); }
  void SetTipVelocity(const Eigen::Vector3d& v_b) override { SetTipTwist(v_b, Eigen::Vector3d::Zero()); }
  void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) override;
  void Wait(double dt) override;
  bool RealTime() const override { return guard_.raw_arm().RealTime(); }
  Eigen::Vector3d TipPosition() override;
  Eigen::Vector3d StickDirection() override;
  ArmJoints Joints() override;
  Eigen::Isometry3d TipPose() override;
  void Stop() noexcept override { guard_.timed_arm().Stop(); }
  Eigen::Vector3d LastCommand() const override { return guard_.raw_arm().LastCommand(); }

  ArmGuard& guard() { return guard_; }

 private:
  template <class F>
  auto Guarded(F&& f) -> decltype(f());

  ArmGuard guard_;
};

}  // namespace softservo::rig

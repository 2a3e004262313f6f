// The loop's Backend on a rig (docs/architecture.md#rig): Sense grabs a frame from the FrameSource and
// runs the same camera sensing as the simulated camera (core/loop/camera_sensing.h) with
// the stick where the arm's kinematics put it, and the force source's latest reading;
// Act passes the command through the SafetyLayer to the Arm and returns the tip's
// MEASURED displacement over the frame. Every exception of a driver (arm, camera,
// sensor) is caught here: the arm is stopped and the run ends `safety_stop`
// (driver_error). The arm's driver calls run on its driver thread (its own TimedArm, or
// one made here) with the watchdog's period as their timeout (rig/timed_arm.h); the
// force sensor's monitor, the watchdog and a signal's hook stop the arm through it (the
// stop served before any queued call; one that cannot reach a hung driver is named in
// the stop's reason); a start pose near the wrist singularity is refused before any
// command (SafetyLayer::CheckStart); an arm that moves in wall time counts
// the frames whose controller overran frame_dt. Eigen and core only; the devices come in
// through core/devices/arm.h, frame_source.h and force_source.h.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/loop/camera_sensing.h"
#include "core/loop/closed_loop.h"
#include "core/devices/arm.h"
#include "rig/arm_guard.h"
#include "core/devices/force_source.h"
#include "core/devices/frame_source.h"
#include "rig/safety.h"
#include "rig/timed_arm.h"

namespace softservo::rig {

struct RigParts {
  Arm* arm = nullptr;
  FrameSource* frames = nullptr;
  ForceSource* force = nullptr;
  CameraSensing* sensing = nullptr;  // with the calibrated camera pose
};

// What a simulated part of the rig needs (--camera virtual): the world follows the
// arm's measured tip, and the truth's feature for the records (NaN when empty).
struct RigHooks {
  std::function<void(const Eigen::Vector3d& delta, double dt)> on_moved;
  std::function<Eigen::Vector3d()> truth_feature;
  // Every stop latched (the first and any later one): the ArmGuard's hook (rig/arm_guard.h,
  // ArmGuard::Latch), called after the arm's Stop from the thread that latched it (the
  // loop, the force monitor, the watchdog, a signal's hook, the start check): the lab log
  // (rig/lab_log.h). Its exceptions are swallowed.
  StopHook on_stop;
  // Called on the first valid observation, before the loop may command anything: a
  // non-empty reason stops the arm (SafetyStopKind::kSightCheck) and the observation is
  // made invalid (rig/sight_check.h).
  std::function<std::string(const Observation& first)> first_sight;
};

// The rig's own counts, for summary.json.
struct RigStats {
  int64_t frames_grabbed = 0, grab_timeouts = 0, commands_sent = 0;
  int64_t overruns = 0;       // frames whose controller took longer than frame_dt (wall-time arms)
  int max_overruns_in_row = 0;
  double max_speed_sent = 0;  // [m/s]
  double max_frame_wall_s = 0;  // [s] the longest frame, Act to Act (wall-time arms)
};

class RigBackend final : public Backend {
 public:
  // Starts the watchdog (armed by the first command). `frame_dt`: the loop's.
  RigBackend(RigParts parts, SafetyLimits limits, double frame_dt, RigHooks hooks = {}, double grab_timeout_s = 1.0);
  ~RigBackend() override;

  Observation Sense() override;
  Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) override;
  std::string Fault() const override;
  bool SafetyStopped() const override;
  std::vector<std::pair<std::string, double>> StageTimes() const override { return stage_times_; }

  // The run's end, whatever its status: the watchdog and the force monitor end, the arm
  // is stopped (zero velocity, STATE_STOP). Never throws; idempotent.
  void Shutdown() noexcept;
  // Stops the arm now and latches `stop` (the first wins), from any thread (a signal's
  // hook). Never throws.
  void StopNow(const SafetyStop& stop) noexcept { guard_->Latch(stop); }
  // The arm's Stop alone, for a fatal signal's handler (no allocation, no lock:
  // rig/timed_arm.h's Stop is async-signal-safe).
  void EmergencyStop() noexcept { arm_->Stop(); }
  SafetyStop stop() const;  // the first stop, if any
  const RigStats& stats() const { return stats_; }
  // The longest the arm may hold a command [s]: one frame on an arm that does not move in
  // wall time, the watchdog's period (and its poll) on one that does.
  double hold_s() const { return guard_->hold_s(); }
  double watchdog_s() const { return guard_->watchdog_s(); }
  // [s] wall time from the last command sent to the first stop (-1: no stop, or none sent)
  double stop_after_last_command_s() const { return guard_->stop_after_last_command_s(); }
  // The arm as the loop calls it (each driver call with its timeout), for the run's
  // records after the loop.
  Arm& timed_arm() { return guard_->timed_arm(); }
  // The last Sense's frame and the tip it was perceived with (null frame: no frame grabbed
  // then); for a recording (rig/session.h's RecordingBackend).
  const RgbdFrame* last_frame() const { return last_grab_ok_ ? &frame_ : nullptr; }
  const Eigen::Vector3d& last_sensed_tip() const { return sensed_tip_; }

 private:
  void Latch(const SafetyStop& stop) noexcept { guard_->Latch(stop); }  // the first stop wins; stops the arm
  Eigen::Vector3d ActSafely(const Eigen::Vector3d& velocity, double frame_dt);
  void CountOverrun(double frame_dt);

  RigParts parts_;
  SafetyLayer safety_;
  RigHooks hooks_;
  double grab_timeout_s_;
  // the arm's guards (rig/arm_guard.h): the arm's driver thread, the watchdog, the force
  // monitor, the latched stop
  std::unique_ptr<ArmGuard> guard_;
  Arm* arm_ = nullptr;              // what the loop calls: the guard's driver thread (ArmGuard::timed_arm)
  bool safety_reset_ = false;       // the SafetyLayer saw the stop (the loop's thread)
  double last_act_wall_ = -1;       // [s] steady clock at the previous Act
  int overruns_in_row_ = 0;
  RgbdFrame frame_;
  bool last_grab_ok_ = false;
  bool first_sight_done_ = false;
  Eigen::Vector3d sensed_tip_ = Eigen::Vector3d::Zero();  // [m] the tip at the last grab
  Eigen::Vector3d tip_at_act_ = Eigen::Vector3d::Zero();  // [m] measured at the last Act's end
  RigStats stats_;
  std::vector<std::pair<std::string, double>> stage_times_;
};

}  // namespace softservo::rig

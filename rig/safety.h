// The rig's safety layer, shared by every arm (kinematic, the ViSP simulator, the real
// Viper 850): what is sent to the arm and when the arm is stopped.
//
//   * every command: the tool's speed and acceleration limits and the workspace floor
//     (core/control/tool_limits.h, the simulated robot's own), zero in a dry run;
//   * stops, checked before a command is sent (the first that holds wins): the force
//     sensor's reading too old or missing, the force above the cutoff, the tip leaving
//     its workspace box (now, or within the time the arm may hold the command: until the
//     next command on the kinematic arm, one frame; until the watchdog's stop on an arm
//     that moves in wall time, its period), a joint within its margin of a limit of the
//     kinematic model, the wrist within its stop margin of its singularity (below); the
//     floor is kept over that same time (the command's downward part ends the hold on it);
//   * the wrist singularity (ArmJoints::wrist_joint: the Viper 850's q5; at 0 or 180 deg
//     joints 4 and 6 align and holding the tool's orientation asks unbounded joint rates):
//     a start pose closer than wrist_slow_rad is refused (RigBackend: before any
//     command); in motion the speed limit falls linearly from v_max at wrist_slow_rad to
//     a tenth of it at wrist_stop_rad (kWristSlowestScale: it reaches the margin rather
//     than creeping toward it), where the arm stops (`wrist_singularity`, the joint and
//     its angle named);
//   * the force rules again on every sample of a sensor with a reader thread, from that
//     thread (ForceSource::SetMonitor): the arm stops within a sample, not a frame;
//   * the Watchdog (a thread): no command within k frames (ViSP holds the last velocity,
//     so a stalled loop would keep the arm moving): the arm is stopped at once, from that
//     thread; the program's stop signals reach the RigBackend through its hook
//     (tools/signals.h, RigBackend::StopNow);
//   * the RigBackend adds the driver's exceptions (caught at its edge), driver calls
//     that hang (rig/timed_arm.h) and frame overruns.
// A stop is latched: the arm is stopped (zero velocity, STATE_STOP) and stays so; the
// run ends `safety_stop` with the stop's kind and reason (summary.json).
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "core/control/tool_limits.h"
#include "core/devices/arm.h"
#include "core/util/enum_names.h"
#include "core/devices/force_source.h"

namespace softservo::rig {

enum class SafetyStopKind {
  kNone,
  kForceCutoff,   // |F| above the cutoff
  kForceSensor,   // no reading, a failed sensor or one silent for longer than its timeout
  kWorkspace,     // the tip left (or was about to leave) its box
  kJointLimit,    // a joint within its margin of a limit
  kWristSingularity,  // the wrist joint within its margin of 0 or 180 deg (or a start within the slow margin)
  kWatchdog,      // no command within k frames
  kDriverError,   // the arm's, the camera's or the sensor's driver threw, or a call hung
  kSignal,        // a stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT, ...)
  kOverrun,       // frames slower than frame_dt, overrun_frames in a row
  kSightCheck,    // the first frame seen disagrees with the task (rig/sight_check.h): before any command
};
// summary.json's rig.safety_stop, the lab log's stops (docs/architecture.md#names)
inline constexpr EnumName<SafetyStopKind> kSafetyStopNames[] = {
    {SafetyStopKind::kNone, "none"},
    {SafetyStopKind::kForceCutoff, "force_cutoff"},
    {SafetyStopKind::kForceSensor, "force_sensor"},
    {SafetyStopKind::kWorkspace, "workspace"},
    {SafetyStopKind::kJointLimit, "joint_limit"},
    {SafetyStopKind::kWristSingularity, "wrist_singularity"},
    {SafetyStopKind::kWatchdog, "watchdog"},
    {SafetyStopKind::kDriverError, "driver_error"},
    {SafetyStopKind::kSignal, "signal"},
    {SafetyStopKind::kOverrun, "overrun"},
    {SafetyStopKind::kSightCheck, "sight_check"}};
static_assert(NamesEveryValue(kSafetyStopNames));
constexpr const char* SafetyStopName(SafetyStopKind kind) { return NameOf(kSafetyStopNames, kind); }

struct SafetyStop {
  SafetyStopKind kind = SafetyStopKind::kNone;
  std::string reason;
  explicit operator bool() const { return kind != SafetyStopKind::kNone; }
};

// [deg] the wrist margins' defaults (SafetyLimits::wrist_stop_rad, wrist_slow_rad; `rig
// --wrist-stop-deg`, `--wrist-slow-deg`)
inline constexpr double kWristStopDegDefault = 5, kWristSlowDegDefault = 15;

struct SafetyLimits {
  ToolLimits tool;                    // speed, acceleration, floor (the scenario's /robot)
  Eigen::Vector3d box_min = Eigen::Vector3d::Constant(-1e9);  // [m] the tip's workspace box, b
  Eigen::Vector3d box_max = Eigen::Vector3d::Constant(1e9);
  double joint_margin_rad = 5.0 * 3.14159265358979323846 / 180;  // [rad]
  // [rad] the wrist joint's angle d from its singularity (0 or 180 deg): the arm stops
  // closer than wrist_stop_rad; closer than wrist_slow_rad it slows (speed limit v_max *
  // (0.1 + 0.9 (d - stop) / (slow - stop))), and a start closer than that is refused
  double wrist_stop_rad = kWristStopDegDefault * 3.14159265358979323846 / 180;
  double wrist_slow_rad = kWristSlowDegDefault * 3.14159265358979323846 / 180;
  double force_cutoff_n = 40;         // [N]
  double force_timeout_s = 0.25;      // [s] a reading older than this stops the arm
  int watchdog_frames = 10;           // k
  // [s] an arm that does not move in wall time (the kinematic arm moves only inside
  // Arm::Wait) has a watchdog of at least this: it guards against a hung loop, not
  // against a loop slower than real time (a loaded machine, a debugger)
  double watchdog_floor_simulated_s = 10;
  // an arm that moves in wall time: a frame whose controller took longer than frame_dt
  // (the arm held its command longer than the model integrated) is an overrun; this many
  // in a row stop the arm (`overrun`)
  int overrun_frames = 5;
  bool dry_run = false;               // every command is zero
};

// the speed limit's factor at the wrist's stop margin (1 at its slow margin)
inline constexpr double kWristSlowestScale = 0.1;

// [rad] the wrist joint's angle from its singularity (0 or 180 deg), in [0, 90 deg];
// infinite when the arm has no wrist joint (ArmJoints::wrist_joint < 0)
double WristFromSingularity(const ArmJoints& joints);

class SafetyLayer {
 public:
  explicit SafetyLayer(SafetyLimits limits) : limits_(std::move(limits)) {}

  // The stop rules on what the rig measures now, before a command is sent.
  SafetyStop Check(const Eigen::Vector3d& tip, const ArmJoints& joints, const ForceReading& force) const;
  // The start pose: refused when the wrist is within wrist_slow_rad of its singularity.
  SafetyStop CheckStart(const ArmJoints& joints) const;
  // The speed limit's factor near the wrist singularity, in [0, 1] (1: no wrist joint,
  // or farther than wrist_slow_rad).
  double WristSpeedScale(const ArmJoints& joints) const;
  // The force rules alone (a missing or old reading, |F| above the cutoff), for every
  // sample. Thread-safe (reads only the limits).
  SafetyStop CheckForce(const ForceReading& force) const;
  // The velocity to send for a frame of dt from `wanted` (the controller's) at `tip`,
  // held by the arm for up to hold_s >= dt: the tool limits from the last velocity sent
  // (reaching the floor within the hold: the velocity that ends it there), zero in a dry
  // run. A stop when the motion over the hold would leave the box (then nothing is sent).
  // speed_scale in [0, 1] scales the speed limit (WristSpeedScale).
  Eigen::Vector3d Command(const Eigen::Vector3d& wanted, const Eigen::Vector3d& tip, double dt, double hold_s,
                          SafetyStop* stop, double speed_scale = 1);
  // The arm was stopped: the next command starts from rest. (The caller's thread only.)
  void Stopped() { sent_.setZero(); }

  const SafetyLimits& limits() const { return limits_; }

 private:
  SafetyLimits limits_;
  Eigen::Vector3d sent_ = Eigen::Vector3d::Zero();  // [m/s] the last velocity sent
};

// A thread that stops the arm when no command arrives within `period` of the previous one
// (armed by the first Kick), polled every kWatchdogPoll. It calls `on_stop` (from its
// thread: the ArmGuard records the stop first, so that a stop waiting on a driver call
// in flight is still the first) and then arm.Stop() (served before any queued driver
// call, rig/timed_arm.h) once, and then ends.
inline constexpr double kWatchdogPoll = 0.002;  // [s]
class Watchdog {
 public:
  Watchdog(Arm& arm, double period_s, std::function<void(const SafetyStop&)> on_stop);
  ~Watchdog();  // ends the thread (never stops the arm)
  Watchdog(const Watchdog&) = delete;
  Watchdog& operator=(const Watchdog&) = delete;

  void Kick();  // a command was sent now
  void Disarm();  // the arm holds zero velocity: no stop until the next Kick
  double period_s() const { return period_s_; }

 private:
  void Run();

  Arm& arm_;
  const double period_s_;
  std::function<void(const SafetyStop&)> on_stop_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool quit_ = false;
  bool armed_ = false;
  std::chrono::steady_clock::time_point last_kick_;
  std::thread thread_;
};

}  // namespace softservo::rig

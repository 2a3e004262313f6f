#include "rig/safety.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdio>

namespace softservo::rig {
namespace {

std::string Mm(const Eigen::Vector3d& p) {
  char s[96];
  std::snprintf(s, sizeof s, "(%.1f, %.1f, %.1f) mm", 1e3 * p.x(), 1e3 * p.y(), 1e3 * p.z());
  return s;
}

bool InBox(const Eigen::Vector3d& p, const SafetyLimits& l) {
  return (p.array() >= l.box_min.array()).all() && (p.array() <= l.box_max.array()).all();
}

SafetyStop WristStop(const ArmJoints& joints, double margin_rad, const char* what) {
  const double d = WristFromSingularity(joints);
  if (!(d >= margin_rad)) {  // (NaN stops too)
    char s[300];
    std::snprintf(s, sizeof s,
                  "joint %d at %.2f deg, %.2f deg from the wrist singularity (joint %d at 0 or 180 deg: the axes of "
                  "joints %d and %d aligned), within the %s %.1f deg",
                  joints.wrist_joint + 1, joints.q[joints.wrist_joint] * 180 / M_PI, d * 180 / M_PI,
                  joints.wrist_joint + 1, joints.wrist_joint, joints.wrist_joint + 2, what, margin_rad * 180 / M_PI);
    return {SafetyStopKind::kWristSingularity, s};
  }
  return {};
}

}  // namespace

double WristFromSingularity(const ArmJoints& joints) {
  if (joints.wrist_joint < 0 || joints.wrist_joint >= joints.q.size()) return std::numeric_limits<double>::infinity();
  return std::abs(std::remainder(joints.q[joints.wrist_joint], M_PI));
}

SafetyStop SafetyLayer::CheckForce(const ForceReading& force) const {
  using K = SafetyStopKind;
  const SafetyLimits& l = limits_;
  if (!force.valid) return {K::kForceSensor, "force sensor: " + force.error};
  if (force.age_s > l.force_timeout_s)
    return {K::kForceSensor, "force sensor silent for " + std::to_string(force.age_s) + " s (timeout " +
                                 std::to_string(l.force_timeout_s) + " s)"};
  if (force.force_n.norm() > l.force_cutoff_n) {
    char s[160];
    std::snprintf(s, sizeof s, "force %.3f N (%.3f, %.3f, %.3f) > cutoff %.3f N", force.force_n.norm(),
                  force.force_n.x(), force.force_n.y(), force.force_n.z(), l.force_cutoff_n);
    return {K::kForceCutoff, s};
  }
  return {};
}

SafetyStop SafetyLayer::Check(const Eigen::Vector3d& tip, const ArmJoints& joints, const ForceReading& force) const {
  using K = SafetyStopKind;
  const SafetyLimits& l = limits_;
  if (SafetyStop f = CheckForce(force)) return f;
  if (!InBox(tip, l))
    return {K::kWorkspace, "tip at " + Mm(tip) + " outside the workspace box " + Mm(l.box_min) + " - " + Mm(l.box_max)};
  for (int j = 0; j < joints.q.size(); ++j) {
    const double q = joints.q[j];
    if (q <= joints.q_min[j] + l.joint_margin_rad || q >= joints.q_max[j] - l.joint_margin_rad) {  // (an arm clamps at a limit)
      char s[160];
      std::snprintf(s, sizeof s, "joint %d at %.2f deg, within %.2f deg of its limits [%.2f, %.2f] deg", j + 1,
                    q * 180 / M_PI, l.joint_margin_rad * 180 / M_PI, joints.q_min[j] * 180 / M_PI,
                    joints.q_max[j] * 180 / M_PI);
      return {K::kJointLimit, s};
    }
  }
  return WristStop(joints, l.wrist_stop_rad, "stop margin");
}

SafetyStop SafetyLayer::CheckStart(const ArmJoints& joints) const {
  SafetyStop s = WristStop(joints, limits_.wrist_slow_rad, "start margin");
  if (s) s.reason = "start pose refused: " + s.reason + " (move the wrist away from it before the run)";
  return s;
}

double SafetyLayer::WristSpeedScale(const ArmJoints& joints) const {
  const double d = WristFromSingularity(joints), stop = limits_.wrist_stop_rad, slow = limits_.wrist_slow_rad;
  if (d >= slow) return 1;
  if (!(d > stop) || !(slow > stop)) return 0;
  return kWristSlowestScale + (1 - kWristSlowestScale) * (d - stop) / (slow - stop);
}

Eigen::Vector3d SafetyLayer::Command(const Eigen::Vector3d& wanted, const Eigen::Vector3d& tip, double dt,
                                     double hold_s, SafetyStop* stop, double speed_scale) {
  const Eigen::Vector3d command = limits_.dry_run ? Eigen::Vector3d::Zero() : wanted;
  ToolLimits tool = limits_.tool;
  tool.v_max *= std::clamp(speed_scale, 0.0, 1.0);
  const ToolMotion motion = LimitToolMotion(command, sent_, tip.z(), tool, dt);
  // reaching the floor: the velocity that ends the frame on it
  Eigen::Vector3d velocity = motion.reaches_floor ? Eigen::Vector3d(motion.delta / dt) : motion.velocity;
  Eigen::Vector3d held = motion.delta;  // [m] the motion until the arm gets its next command or its stop
  if (hold_s > dt) {
    // the floor over the hold: the downward part that ends the hold on it
    const double floor_z = std::min(tip.z(), limits_.tool.min_tip_z);
    if (tip.z() + velocity.z() * hold_s < floor_z) velocity.z() = (floor_z - tip.z()) / hold_s;
    held = velocity * hold_s;
  }
  if (!InBox(tip + held, limits_)) {
    char over[64];
    std::snprintf(over, sizeof over, "within %.0f ms (the longest the arm holds a command)", 1e3 * std::max(dt, hold_s));
    *stop = {SafetyStopKind::kWorkspace, "the command would take the tip from " + Mm(tip) + " to " + Mm(tip + held) +
                                             " " + over + ", outside the workspace box " + Mm(limits_.box_min) +
                                             " - " + Mm(limits_.box_max)};
    sent_.setZero();
    return Eigen::Vector3d::Zero();
  }
  sent_ = motion.velocity;
  if (hold_s > dt && !motion.reaches_floor) sent_.z() = velocity.z();  // (what the hold's floor left of it)
  return velocity;
}

Watchdog::Watchdog(Arm& arm, double period_s, std::function<void(const SafetyStop&)> on_stop)
    : arm_(arm), period_s_(period_s), on_stop_(std::move(on_stop)), thread_([this] { Run(); }) {}

Watchdog::~Watchdog() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    quit_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void Watchdog::Kick() {
  std::lock_guard<std::mutex> lock(mutex_);
  armed_ = true;
  last_kick_ = std::chrono::steady_clock::now();
}

void Watchdog::Disarm() {
  std::lock_guard<std::mutex> lock(mutex_);
  armed_ = false;
}

void Watchdog::Run() {
  // polls the time since the last command
  const auto poll = std::chrono::duration<double>(kWatchdogPoll);
  std::unique_lock<std::mutex> lock(mutex_);
  while (!quit_) {
    wake_.wait_for(lock, poll);
    if (quit_) return;
    SafetyStop stop;
    if (armed_) {
      const double quiet = std::chrono::duration<double>(std::chrono::steady_clock::now() - last_kick_).count();
      if (quiet > period_s_)
        stop = {SafetyStopKind::kWatchdog, "watchdog: no command for " + std::to_string(quiet) + " s (limit " +
                                               std::to_string(period_s_) + " s)"};
    }
    if (!stop) continue;
    lock.unlock();
    on_stop_(stop);  // (first: the RigBackend records the stop, then stops the arm, which may wait on a call in flight)
    arm_.Stop();
    return;
  }
}

}  // namespace softservo::rig

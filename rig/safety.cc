#include "rig/safety.h"

#include <cmath>
#include <cstdio>

#include "rig/signals.h"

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

}  // namespace

const char* SafetyStopName(SafetyStopKind kind) {
  switch (kind) {
    case SafetyStopKind::kNone: return "none";
    case SafetyStopKind::kForceCutoff: return "force_cutoff";
    case SafetyStopKind::kForceSensor: return "force_sensor";
    case SafetyStopKind::kWorkspace: return "workspace";
    case SafetyStopKind::kJointLimit: return "joint_limit";
    case SafetyStopKind::kWatchdog: return "watchdog";
    case SafetyStopKind::kDriverError: return "driver_error";
    case SafetyStopKind::kSignal: return "signal";
  }
  return "?";
}

SafetyStop SafetyLayer::Check(const Eigen::Vector3d& tip, const ArmJoints& joints, const ForceReading& force) const {
  using K = SafetyStopKind;
  const SafetyLimits& l = limits_;
  if (!force.valid) return {K::kForceSensor, "force sensor: " + force.error};
  if (force.age_s > l.force_timeout_s)
    return {K::kForceSensor, "force sensor silent for " + std::to_string(force.age_s) + " s (timeout " +
                                 std::to_string(l.force_timeout_s) + " s)"};
  if (force.force_n.norm() > l.force_cutoff_n)
    return {K::kForceCutoff, "force " + std::to_string(force.force_n.norm()) + " N > cutoff " +
                                 std::to_string(l.force_cutoff_n) + " N"};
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
  return {};
}

Eigen::Vector3d SafetyLayer::Command(const Eigen::Vector3d& wanted, const Eigen::Vector3d& tip, double dt,
                                     SafetyStop* stop) {
  const Eigen::Vector3d command = limits_.dry_run ? Eigen::Vector3d::Zero() : wanted;
  const ToolMotion motion = LimitToolMotion(command, sent_, tip.z(), limits_.tool, dt);
  if (!InBox(tip + motion.delta, limits_)) {
    *stop = {SafetyStopKind::kWorkspace, "the frame's motion would take the tip from " + Mm(tip) + " to " +
                                             Mm(tip + motion.delta) + ", outside the workspace box " +
                                             Mm(limits_.box_min) + " - " + Mm(limits_.box_max)};
    sent_.setZero();
    return Eigen::Vector3d::Zero();
  }
  // reaching the floor: the velocity that ends the frame on it
  sent_ = motion.velocity;
  return motion.reaches_floor ? Eigen::Vector3d(motion.delta / dt) : motion.velocity;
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

void Watchdog::Run() {
  // polls every 2 ms: a pending signal, then the time since the last command
  const auto poll = std::chrono::milliseconds(2);
  std::unique_lock<std::mutex> lock(mutex_);
  while (!quit_) {
    wake_.wait_for(lock, poll);
    if (quit_) return;
    SafetyStop stop;
    if (const int sig = PendingStopSignal(); sig != 0) {
      stop = {SafetyStopKind::kSignal, std::string("stopped by ") + StopSignalName(sig)};
    } else if (armed_) {
      const double quiet = std::chrono::duration<double>(std::chrono::steady_clock::now() - last_kick_).count();
      if (quiet > period_s_)
        stop = {SafetyStopKind::kWatchdog, "watchdog: no command for " + std::to_string(quiet) + " s (limit " +
                                               std::to_string(period_s_) + " s)"};
    }
    if (!stop) continue;
    lock.unlock();
    arm_.Stop();
    on_stop_(stop);
    return;
  }
}

}  // namespace softservo::rig

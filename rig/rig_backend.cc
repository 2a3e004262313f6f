#include "rig/rig_backend.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <limits>

#include "rig/timed_arm.h"

namespace softservo::rig {
namespace {

double NowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

SafetyStop DriverStop(const char* what, const std::string& message) {
  return {SafetyStopKind::kDriverError, std::string(what) + ": " + message};
}

// a frame longer than this many frame_dt is an overrun (the pacer's and the OS's jitter
// stay well below)
constexpr double kOverrunFactor = 1.1;

}  // namespace

RigBackend::RigBackend(RigParts parts, SafetyLimits limits, double frame_dt, RigHooks hooks, double grab_timeout_s)
    : parts_(parts), safety_(limits), hooks_(std::move(hooks)), grab_timeout_s_(grab_timeout_s) {
  // the guards every moving command shares (rig/arm_guard.h): every driver call on the
  // arm's driver thread (its own, if it comes with one), each an error after the
  // watchdog's period; the force rules on every sample from the sensor's reader thread;
  // the watchdog; every stop latched handed to hooks_.on_stop
  guard_ = std::make_unique<ArmGuard>(*parts_.arm, *parts_.force, std::move(limits), frame_dt, hooks_.on_stop);
  arm_ = &guard_->timed_arm();
  tip_at_act_ = arm_->TipPosition();
  // a start too near the wrist singularity: refused before any command
  if (SafetyStop s = safety_.CheckStart(arm_->Joints())) Latch(s);
}

RigBackend::~RigBackend() { Shutdown(); }

void RigBackend::Shutdown() noexcept { guard_->Shutdown(); }

SafetyStop RigBackend::stop() const { return guard_->stop(); }

std::string RigBackend::Fault() const { return stop().reason; }
bool RigBackend::SafetyStopped() const { return guard_->stopped(); }

Observation RigBackend::Sense() {
  Observation obs;
  const double t0 = NowS();
  double t1 = t0;
  try {
    std::string why;
    last_grab_ok_ = false;
    const GrabStatus status = parts_.frames->Grab(frame_, grab_timeout_s_, &why);
    t1 = NowS();
    if (status == GrabStatus::kTimeout) ++stats_.grab_timeouts;
    if (status != GrabStatus::kOk) {
      obs.invalid_reason = std::string("camera: ") + GrabStatusName(status) + (why.empty() ? "" : ": " + why);
      if (status == GrabStatus::kError) Latch(DriverStop("camera", why));
    } else {
      ++stats_.frames_grabbed;
      last_grab_ok_ = true;
      sensed_tip_ = arm_->TipPosition();
      const PerceptionClock clock = NowS;
      obs = parts_.sensing->Observe(frame_, sensed_tip_, arm_->StickDirection(), clock);
      if (obs.valid && !first_sight_done_) {
        first_sight_done_ = true;
        if (hooks_.first_sight) {
          if (const std::string disagrees = hooks_.first_sight(obs); !disagrees.empty()) {
            Latch({SafetyStopKind::kSightCheck, "first sight: " + disagrees});
            obs.valid = false;
            obs.invalid_reason = "first sight: " + disagrees;
          }
        }
      }
    }
    const ForceReading force = parts_.force->Latest();
    if (force.valid) obs.force_n = force.force_n.norm();
    obs.tool_at_floor = arm_->TipPosition().z() <= safety_.limits().tool.min_tip_z + 1e-9;
    if (hooks_.truth_feature) obs.truth_feature = hooks_.truth_feature();
  } catch (const std::exception& e) {
    Latch(DriverStop("sense", e.what()));
    obs = Observation{};
    obs.invalid_reason = std::string("driver error: ") + e.what();
  }
  const double t2 = NowS();
  std::erase_if(stage_times_, [](const auto& st) { return st.first != "truth"; });
  stage_times_.emplace_back("grab", 1e3 * (t1 - t0));
  stage_times_.emplace_back("perception", 1e3 * (t2 - t1));
  return obs;
}

void RigBackend::CountOverrun(double frame_dt) {
  const double now = NowS();
  const double frame_wall = last_act_wall_ < 0 ? 0 : now - last_act_wall_;
  last_act_wall_ = now;
  if (!parts_.arm->RealTime() || frame_wall == 0) return;
  stats_.max_frame_wall_s = std::max(stats_.max_frame_wall_s, frame_wall);
  if (frame_wall <= kOverrunFactor * frame_dt) {
    overruns_in_row_ = 0;
    return;
  }
  ++stats_.overruns;
  stats_.max_overruns_in_row = std::max(stats_.max_overruns_in_row, ++overruns_in_row_);
  if (overruns_in_row_ >= safety_.limits().overrun_frames && !SafetyStopped()) {
    char s[200];
    std::snprintf(s, sizeof s, "frame overrun: %d frames in a row took longer than %.1f ms (the last %.1f ms)",
                  overruns_in_row_, 1e3 * frame_dt, 1e3 * frame_wall);
    Latch({SafetyStopKind::kOverrun, s});
  }
}

Eigen::Vector3d RigBackend::ActSafely(const Eigen::Vector3d& velocity, double frame_dt) {
  Arm& arm = *arm_;
  CountOverrun(frame_dt);
  if (!SafetyStopped()) {
    const Eigen::Vector3d tip = arm.TipPosition();
    const ArmJoints joints = arm.Joints();
    SafetyStop stop = safety_.Check(tip, joints, parts_.force->Latest());
    Eigen::Vector3d sent = Eigen::Vector3d::Zero();
    if (!stop) sent = safety_.Command(velocity, tip, frame_dt, guard_->hold_s(), &stop, safety_.WristSpeedScale(joints));
    if (stop) {
      Latch(stop);
    } else {
      arm.SetTipVelocity(sent);
      guard_->Sent();
      ++stats_.commands_sent;
      stats_.max_speed_sent = std::max(stats_.max_speed_sent, sent.norm());
    }
  }
  if (SafetyStopped() && !safety_reset_) {  // (the layer's state, on this thread only)
    safety_.Stopped();
    safety_reset_ = true;
  }
  // time passes under the held command (the kinematic arm integrates it; a real-time
  // arm is paced here unless the camera paces the loop)
  if (!arm.RealTime() || !parts_.frames->Paced()) arm.Wait(frame_dt);
  const Eigen::Vector3d tip = arm.TipPosition();
  const Eigen::Vector3d delta = tip - tip_at_act_;
  tip_at_act_ = tip;
  return delta;
}

Eigen::Vector3d RigBackend::Act(const Eigen::Vector3d& velocity, double frame_dt) {
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();
  try {
    delta = ActSafely(velocity, frame_dt);
  } catch (const std::exception& e) {
    Latch(DriverStop("arm", e.what()));
    try {  // what the tool really made, if the arm still answers
      const Eigen::Vector3d tip = arm_->TipPosition();
      delta = tip - tip_at_act_;
      tip_at_act_ = tip;
    } catch (...) {
    }
  }
  // (the stages of Sense, then the simulated world's of this frame)
  std::erase_if(stage_times_, [](const auto& st) { return st.first == "truth"; });
  if (hooks_.on_moved) {
    const double t0 = NowS();
    hooks_.on_moved(delta, frame_dt);
    stage_times_.emplace_back("truth", 1e3 * (NowS() - t0));
  }
  return delta;
}

}  // namespace softservo::rig

// An Arm whose driver calls run on a thread of their own, each waited for at most a
// timeout: a driver call that hangs (a lost link, a controller that stopped answering)
// becomes an ArmError in the caller after the timeout, not a hung loop. Stop() and
// LastCommand() go straight to the arm (its Stop never waits on another call,
// core/devices/arm.h), so the stop path stays free while a call hangs. After a call timed out
// every later call throws at once (the hung one may still hold the driver).
#pragma once

#include <memory>

#include "core/devices/arm.h"

namespace softservo::rig {

class TimedArm final : public Arm {
 public:
  // `arm` must outlive this object and any call of it that hangs.
  TimedArm(Arm& arm, double timeout_s);
  ~TimedArm() override;
  TimedArm(const TimedArm&) = delete;
  TimedArm& operator=(const TimedArm&) = delete;

  std::string Name() const override { return arm_.Name(); }
  void SetTipVelocity(const Eigen::Vector3d& v_b) override;
  void Wait(double dt) override;
  bool RealTime() const override { return arm_.RealTime(); }
  Eigen::Vector3d TipPosition() override;
  Eigen::Vector3d StickDirection() override;
  ArmJoints Joints() override;
  void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) override;
  Eigen::Isometry3d TipPose() override;
  void Stop() noexcept override { arm_.Stop(); }
  Eigen::Vector3d LastCommand() const override { return arm_.LastCommand(); }

  double timeout_s() const { return timeout_s_; }
  struct Worker;  // the thread's state (rig/timed_arm.cc)

 private:
  template <class F>
  auto Call(const char* what, double timeout_s, F&& f);

  Arm& arm_;
  const double timeout_s_;
  std::shared_ptr<Worker> worker_;
};

}  // namespace softservo::rig

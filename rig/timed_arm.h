// An arm's driver thread: every call of the wrapped Arm (commands, reads, the stop) runs
// on one thread of its own, one at a time, in the order the thread takes them, so no two
// calls ever overlap (nothing says Inria's library allows a setVelocity while another
// thread is inside getPosition). Callers post a request and wait for it at most a
// timeout.
//
//   * Stop() pre-empts the queue: the thread serves it next, before any queued request
//     (a call already in flight runs to its end first: a driver call cannot be
//     interrupted). Once it is served, the commands still queued and every later one are
//     dropped (ArmError "stopped"); reads are still served (where the stopped tip is).
//   * A call that does not return within the timeout becomes an ArmError in its caller
//     ("the driver's X did not return within T s"), and the thread is given up: every
//     later call is refused at once. A stop cannot reach the arm by this thread then (it
//     is inside the hung call). Over a driver (the owning constructor: the ViSP robots,
//     rig/visp_arms.h) nothing else may call it: Stop() returns once the call in flight
//     has run for the timeout, StopReached() false and StopProblem() saying why; the
//     ArmGuard (rig/arm_guard.h) writes that into the stop's reason and the run ends,
//     and only the hardware E-stop stops the arm (docs/commands.md#estop). Over a public
//     Arm (the reference constructor: an arm whose own Stop is thread-safe,
//     core/devices/arm.h, as an arm behind its own driver thread is) the stop then goes
//     to the arm's Stop from the stopping thread.
//   * Stop() never throws, allocates nothing and takes no lock (atomic flags, a POSIX
//     semaphore, a poll with nanosleep: async-signal-safe, for a fatal signal's handler);
//     it returns once the stop reached the arm, or when it cannot (above), at most the
//     timeout after it was called.
//   * Wait(dt) of an arm that moves in wall time only sleeps (the arm moves by itself,
//     core/devices/arm.h): it runs on the caller's thread, so a stop is never delayed by
//     a frame's sleep; a kinematic arm's Wait integrates and is a call like the others.
//   * Name(), RealTime() and LastCommand() are the wrapped arm's, called on the caller's
//     thread (bookkeeping, no driver call; LastCommand is zero once the stop reached the
//     arm, the velocity the driver still holds if it could not).
#pragma once

#include <memory>
#include <string>

#include "core/devices/arm.h"

namespace softservo::rig {

class TimedArm final : public Arm {
 public:
  // `arm` must outlive this object and any call of it that hangs.
  TimedArm(Arm& arm, double timeout_s);
  // Owns `arm`, a driver whose calls may come from this thread only (destroyed on the
  // driver thread when this object is, or never if a call of it hung: the thread still
  // holds it).
  TimedArm(std::unique_ptr<Arm> arm, double timeout_s);
  ~TimedArm() override;  // the thread ends (joined unless a call of it hung)
  TimedArm(const TimedArm&) = delete;
  TimedArm& operator=(const TimedArm&) = delete;

  std::string Name() const override;
  void SetTipVelocity(const Eigen::Vector3d& v_b) override;
  void Wait(double dt) override;
  bool RealTime() const override;
  Eigen::Vector3d TipPosition() override;
  Eigen::Vector3d StickDirection() override;
  ArmJoints Joints() override;
  void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) override;
  Eigen::Isometry3d TipPose() override;
  void Stop() noexcept override;
  Eigen::Vector3d LastCommand() const override;

  // [s] the longest a caller waits for a call (a kinematic arm's Wait: dt longer)
  double timeout_s() const;
  void set_timeout_s(double timeout_s);
  // The stop was served on the driver thread (the wrapped arm's Stop returned).
  bool StopReached() const noexcept;
  // Empty, or why a requested stop has not reached the arm: the driver call the thread
  // is inside and for how long it has not returned.
  std::string StopProblem() const;
  // Requests waiting for the thread (a stop not counted).
  int queued() const;

  struct Worker;  // the thread's state (rig/timed_arm.cc)

 private:
  template <class F>
  auto Call(const char* what, int kind, double timeout_s, F&& f);

  std::shared_ptr<Worker> worker_;
};

}  // namespace softservo::rig

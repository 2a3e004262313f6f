// A device interface of the loop's edge (beside core/loop's Backend): the arm, as a rig
// needs it: command the stick tip's linear velocity in the
// control frame, read where the tip really is, stop. Eigen only. Implementations: the ViSP
// adapters (rig/visp_arms.h: the kinematic model, ViSP's simulator, the robot).
//
// Frames. b: the control frame of the loop (the scenario's table frame, z up). An arm's
// own reference frame (ViSP's REFERENCE_FRAME, the robot base) is fixed in b by its
// adapter (ArmMount); everything this interface takes and returns is in b [m, m/s].
// The stick is the arm's tool: a rigid rod whose tip is the manipulated point.
//
// Semantics every implementation keeps:
//   * SetTipVelocity holds the velocity until the next call (as ViSP's robots do);
//     a stalled caller therefore keeps the arm moving — the safety layer's watchdog
//     (rig/safety.h) exists for that;
//   * the orientation of the stick is held (zero angular velocity is commanded);
//   * Stop() commands zero velocity and puts the arm in its stopped state (ViSP's
//     STATE_STOP); it never throws, may be called from another thread (the watchdog, the
//     force sensor's reader, a signal's hook) and more than once, and never waits on a
//     lock another call may hold; an arm over a driver serves it on its driver thread
//     before any queued call (rig/timed_arm.h: it waits at most for the call in flight,
//     at most a timeout); after it SetTipVelocity is refused (throws ArmError) until the
//     arm is made again;
//   * driver failures are thrown as ArmError (or whatever the driver throws: the
//     RigBackend catches every exception at its edge).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <stdexcept>
#include <string>

namespace softservo {

class ArmError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Joint positions and the limits of the arm's kinematic model [rad] (revolute joints).
struct ArmJoints {
  Eigen::VectorXd q, q_min, q_max;
  // 0-based index of a spherical wrist's middle joint, whose sine 0 is the wrist
  // singularity (the joints before and after it aligned: the Viper 850's q5, as ViSP's
  // vpViper::getInverseKinematicsWrist treats s5 = 0); -1: none (rig/safety.h's wrist rule)
  int wrist_joint = -1;
};

class Arm {
 public:
  virtual ~Arm() = default;
  virtual std::string Name() const = 0;  // "kinematic", "viper850-sim", "viper850"

  // The stick tip's linear velocity [m/s] in b, held until the next call.
  virtual void SetTipVelocity(const Eigen::Vector3d& v_b) = 0;
  // Lets dt [s] of the arm's time pass under the held velocity. A kinematic arm
  // integrates dt at once (no wall time passes); an arm that moves in real time (the ViSP
  // simulator, the robot) sleeps until dt has passed since the previous Wait returned
  // (at once if the caller was slower).
  virtual void Wait(double dt) = 0;
  // True if the arm moves in wall-clock time (Wait sleeps).
  virtual bool RealTime() const = 0;

  // Where the tip is, measured (the robot's encoders through its kinematics) [m], b.
  virtual Eigen::Vector3d TipPosition() = 0;
  // Unit vector along the stick from the tip toward the arm, b (perception removes the
  // stick from the cloud with it).
  virtual Eigen::Vector3d StickDirection() = 0;
  virtual ArmJoints Joints() = 0;

  // Zero velocity, then the stopped state. Never throws; idempotent; thread-safe; waits
  // on no other call.
  virtual void Stop() noexcept = 0;
  // The last velocity commanded to the driver [m/s], b (zero after Stop).
  virtual Eigen::Vector3d LastCommand() const = 0;

  // The tool's twist: the tip's linear velocity v_b [m/s] and the stick's angular
  // velocity w_b [rad/s] about the tip, both in b, held until the next command (the
  // calibration's poses turn the tag the tool carries; the loop only translates). Arms
  // that cannot turn the stick throw ArmError.
  virtual void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) {
    if (w_b.isZero()) return SetTipVelocity(v_b);
    throw ArmError(Name() + ": cannot turn the stick");
  }
  // The tip's frame in b from the measured joints: the pose the robot reports (its
  // kinematics, the mount and eMc). Arms that cannot tell throw ArmError.
  virtual Eigen::Isometry3d TipPose() { throw ArmError(Name() + ": no tip pose"); }
};

}  // namespace softservo

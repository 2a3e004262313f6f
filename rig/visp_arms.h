// The arms over ViSP (rig/visp_arms.cc, the only file that includes ViSP's robot headers):
//   * kinematic: vpViper850's model stepped by the rig itself, q += h J+(q) [v; 0] in
//     substeps h <= 1 ms, then Newton steps onto the commanded pose (the tip makes the
//     commanded motion to round-off, the stick keeps its orientation), joints clamped to
//     their limits; deterministic, no wall time (tests, sweeps, `--arm kinematic`);
//   * viper850-sim: vpSimulatorViper850(false) (headless; its own thread integrates in
//     real time, every 10 ms), a stand-in for the robot;
//   * viper850: vpRobotViper850, built only where ViSP has it (VISP_HAVE_VIPER850: Inria's
//     controller library); elsewhere MakeViper850Arm throws ArmError saying so.
// All three command the stick tip in ViSP's REFERENCE_FRAME with the stick as eMc
// (END_EFFECTOR_FRAME velocity is not implemented in ViSP) and zero angular velocity.
// viper850-sim and viper850 come behind their driver thread (a TimedArm, rig/timed_arm.h,
// its timeout kDriverCallTimeoutS until an ArmGuard sets the watchdog's, rig/arm_guard.h): every call
// that reaches the robot, the stop too, runs on that one thread, the stop before any
// queued call. Their Joints name q5 as the wrist joint (ArmJoints::wrist_joint).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <vector>

#include "core/devices/arm.h"

namespace softservo::rig {

struct JointRange {
  int joint = 0;            // 0-based
  double min_rad = 0, max_rad = 0;
};

// Where the arm stands and what it holds.
struct ArmMount {
  Eigen::Isometry3d X_b_ref = Eigen::Isometry3d::Identity();  // the arm's reference frame in b
  Eigen::Isometry3d eMc = Eigen::Isometry3d::Identity();      // the stick tip's frame on the flange
  Eigen::VectorXd q_home;  // (6) [rad] the start of the kinematic arm and of the simulator
  std::vector<JointRange> joint_limits;  // narrower limits than the kinematic model's (the operator's)
  // poses only: the arm is read (TipPose, Joints), never moved — the driver is never put in
  // a motion state (an operator jogs the arm: calibrate --table-points / --pivot on the arm);
  // SetTipVelocity / SetTipTwist throw ArmError, Stop() sends nothing to the driver
  bool read_only = false;
};

// The home joints of a simulated Viper 850 holding a stick: the flange 0.49 m ahead of the
// base and 0.47 m above it, its axis 12 deg from vertical; the best conditioned fJe (its
// smallest singular value 0.22) of a grid over q2, q3, q5 with the flange there, inside
// vpSimulatorViper850's joint limits by >= 23 deg. (The first choice, (0, -0.3, 1.9, 0,
// 0.9, 0), had 0.017 and crossed a singularity within 0.3 s of motion.)
Eigen::VectorXd Viper850HomeJoints();

// A mount for the simulated arms (kinematic, viper850-sim) whose stick tip is at tip_b
// with the stick along stick_direction_b (unit, from the tip toward the arm) at home:
// the base turned about z to face the tip, the stick of stick_length_m as eMc.
ArmMount PlaceViper850(const Eigen::Vector3d& tip_b, const Eigen::Vector3d& stick_direction_b,
                       double stick_length_m, Eigen::VectorXd q_home = Viper850HomeJoints());

// Where the stick's tip of a Viper 850 on `mount` can be, as a ball in b (the workspace
// box's sanity check): centred on the shoulder (d1 above the base, vpViper850's
// parameters), of radius the wrist centre's largest distance from it (a1 + a2 +
// sqrt(a3^2 + d4^2) = 0.855 m, the Viper 850's published 0.854 m reach) plus the wrist to
// the end-effector frame (vpViper850's wMe) plus the stick (eMc).
struct ArmReach {
  Eigen::Vector3d shoulder_b = Eigen::Vector3d::Zero();  // [m]
  double radius_m = 0;                                   // [m]
  double wrist_reach_m = 0;                              // [m] the wrist centre's alone
};
ArmReach Viper850Reach(const ArmMount& mount);

// [s] a driver call of viper850-sim / viper850 that does not return within this is an
// error (rig/timed_arm.h), until the user of the arm sets its own timeout
inline constexpr double kDriverCallTimeoutS = 1.0;

std::unique_ptr<Arm> MakeKinematicArm(const ArmMount& mount);
std::unique_ptr<Arm> MakeViperSimArm(const ArmMount& mount);
// Throws ArmError when ViSP was built without the Viper 850 driver.
std::unique_ptr<Arm> MakeViper850Arm(const ArmMount& mount);
bool Viper850DriverBuilt();

}  // namespace softservo::rig

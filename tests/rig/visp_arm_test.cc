// The ViSP arms (rig/visp_arms.h): the kinematic arm follows commanded tip velocities
// (to round-off, its stick's orientation held, deterministically, joints clamped at their
// limits); the wrist-singularity guard on the kinematic arm placed near q5 = 0 (the start
// refused) and driven toward it (slowed, then stopped before the stop margin). ViSP's
// simulator arm, in wall time, is tested in viper_sim_test.cc.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>

#include "rig/rig_backend.h"
#include "rig/visp_arms.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

const Eigen::Vector3d kTip(0.01, -0.02, 0.055);
const Eigen::Vector3d kStick = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();

TEST(KinematicArm, PlacedAtTheTipWithTheStick) {
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  EXPECT_LT((arm->TipPosition() - kTip).norm(), 1e-12);
  EXPECT_LT((arm->StickDirection() - kStick).norm(), 1e-12);
}

// An arm made to read poses only (ArmMount::read_only: calibrate --table-points / --pivot
// on the arm): its poses are the arm's, every motion command is refused, nothing moves it.
TEST(KinematicArm, ReadOnlyReadsPosesAndRefusesMotion) {
  ArmMount mount = PlaceViper850(kTip, kStick, 0.25);
  auto movable = MakeKinematicArm(mount);
  mount.read_only = true;
  auto arm = MakeKinematicArm(mount);
  EXPECT_EQ(arm->TipPose().matrix(), movable->TipPose().matrix());
  try {
    arm->SetTipVelocity(Eigen::Vector3d(0.01, 0, 0));
    ADD_FAILURE() << "a read-only arm took a velocity";
  } catch (const ArmError& e) {
    EXPECT_NE(std::string(e.what()).find("made to read poses only"), std::string::npos) << e.what();
  }
  EXPECT_THROW(arm->SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 0.1)), ArmError);
  arm->Wait(1.0);
  arm->Stop();
  EXPECT_EQ(arm->TipPose().matrix(), movable->TipPose().matrix());
  EXPECT_TRUE(arm->LastCommand().isZero());
}

TEST(KinematicArm, FollowsTheCommandedVelocity) {
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  const Eigen::Vector3d v(0.02, -0.01, 0.015);
  arm->SetTipVelocity(v);
  for (int k = 0; k < 30; ++k) arm->Wait(1.0 / 30);
  EXPECT_LT((arm->TipPosition() - (kTip + v)).norm(), 1e-12);
  EXPECT_LT((arm->StickDirection() - kStick).norm(), 1e-12);  // orientation held
  arm->Stop();
  EXPECT_TRUE(arm->LastCommand().isZero());
  EXPECT_THROW(arm->SetTipVelocity(v), ArmError);
}

// Every frame's displacement is the command's (the loop's model advances with it): a
// changing command of 50 mm/s, 30 frames.
TEST(KinematicArm, EachFrameMakesTheCommandedMotion) {
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  double worst = 0;
  for (int k = 0; k < 30; ++k) {
    const double a = 0.4 * k;
    const Eigen::Vector3d v = 0.05 * Eigen::Vector3d(std::cos(a), std::sin(a), 0.5 * std::cos(2 * a)).normalized();
    const Eigen::Vector3d before = arm->TipPosition();
    arm->SetTipVelocity(v);
    arm->Wait(1.0 / 30);
    worst = std::max(worst, (arm->TipPosition() - before - v / 30).norm());
    EXPECT_LT((arm->StickDirection() - kStick).norm(), 1e-12) << "frame " << k;
  }
  EXPECT_LT(worst, 1e-14) << "worst frame's miss [m]";
}

// The tool's twist about the tip (the calibration's poses): the tip moves by v t, the
// stick turns by w t about it (Euler substeps of 1 ms: the tip within 20 um, the
// rotation within 0.05 deg after 1 s); the reported pose is at the tip.
TEST(KinematicArm, TurnsAboutTheTip) {
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  const Eigen::Isometry3d start = arm->TipPose();
  EXPECT_LT((start.translation() - kTip).norm(), 1e-12);
  const Eigen::Vector3d v(0.01, 0.0, -0.005), w(0.0, 0.15, 0.1);  // [m/s], [rad/s]
  arm->SetTipTwist(v, w);
  for (int k = 0; k < 30; ++k) arm->Wait(1.0 / 30);
  const Eigen::Isometry3d end = arm->TipPose();
  EXPECT_LT((end.translation() - (kTip + v)).norm(), 2e-5);
  const Eigen::AngleAxisd turned(end.linear() * start.linear().transpose());
  const Eigen::AngleAxisd wanted(w.norm(), w.normalized());
  EXPECT_LT(Eigen::AngleAxisd(turned.toRotationMatrix() * wanted.toRotationMatrix().transpose()).angle(),
            0.05 * M_PI / 180);
  EXPECT_LT((arm->TipPosition() - end.translation()).norm(), 1e-12);
  // a zero turn rate is the linear command
  arm->SetTipTwist(v, Eigen::Vector3d::Zero());
  EXPECT_EQ(arm->LastCommand(), v);
}

TEST(KinematicArm, Deterministic) {
  Eigen::Vector3d end[2];
  for (auto& e : end) {
    auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
    arm->SetTipVelocity(Eigen::Vector3d(0.03, 0.01, -0.02));
    for (int k = 0; k < 20; ++k) arm->Wait(1.0 / 30);
    e = arm->TipPosition();
  }
  EXPECT_EQ(end[0], end[1]);
}

TEST(KinematicArm, JointsStayWithinTheirLimits) {
  ArmMount mount = PlaceViper850(kTip, kStick, 0.25);
  mount.joint_limits = {{0, -0.01, 0.01}};  // the base may turn 0.57 deg
  auto arm = MakeKinematicArm(mount);
  const Eigen::Vector3d side = kStick.cross(Eigen::Vector3d::UnitZ()).normalized();  // turns the base
  arm->SetTipVelocity(0.05 * side);
  for (int k = 0; k < 30; ++k) arm->Wait(1.0 / 30);
  const ArmJoints j = arm->Joints();
  EXPECT_GE(j.q[0], -0.01);
  EXPECT_LE(j.q[0], 0.01);
  EXPECT_NEAR(std::abs(j.q[0]), 0.01, 1e-12);  // it went to the limit and stayed there
}

// The Viper 850's wrist: q5 named as the wrist joint; placed 3 deg from q5 = 0 the
// start is refused before any command (the tip does not move), the message naming joint 5
// and its angle.
TEST(KinematicArm, StartNearTheWristSingularityRefused) {
  Eigen::VectorXd q = Viper850HomeJoints();
  q[4] = 3.0 * M_PI / 180;
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25, q));
  EXPECT_EQ(arm->Joints().wrist_joint, 4);
  testing::BlankFrames frames;
  testing::ScriptedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  RigBackend b({arm.get(), &frames, &force, &sensing}, SafetyLimits{}, 1.0 / 30);
  EXPECT_TRUE(b.SafetyStopped());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kWristSingularity);
  EXPECT_NE(b.Fault().find("start pose refused: joint 5 at 3.00 deg"), std::string::npos) << b.Fault();
  EXPECT_TRUE(b.Act(Eigen::Vector3d(0.02, 0, 0), 1.0 / 30).isZero());
  EXPECT_EQ(b.stats().commands_sent, 0);
  EXPECT_LT((arm->TipPosition() - kTip).norm(), 1e-12);
}

// Driven toward q5 = 0 (the tip direction that lowers q5 fastest, from 25 deg, the tool's
// orientation held): full speed beyond the slow margin (15 deg), slower inside it, and
// stopped (`wrist_singularity`, joint 5 named) before q5 passes the stop margin (5 deg)
// by more than a frame's motion (1 deg allowed).
TEST(KinematicArm, SlowedAndStoppedNearTheWristSingularity) {
  Eigen::VectorXd q = Viper850HomeJoints();
  q[4] = 25.0 * M_PI / 180;
  const ArmMount mount = PlaceViper850(kTip, kStick, 0.25, q);
  // the direction: dq5 over 0.1 s at 10 mm/s along each axis
  Eigen::Vector3d toward = Eigen::Vector3d::Zero();
  double best = 0;
  for (int axis = 0; axis < 3; ++axis)
    for (const double sign : {-1.0, 1.0}) {
      auto probe = MakeKinematicArm(mount);
      const Eigen::Vector3d d = sign * Eigen::Vector3d::Unit(axis);
      probe->SetTipVelocity(0.01 * d);
      probe->Wait(0.1);
      const double dq5 = probe->Joints().q[4] - q[4];
      if (dq5 < best) best = dq5, toward = d;
    }
  ASSERT_LT(best, 0) << "no direction lowers q5";
  auto arm = MakeKinematicArm(mount);
  testing::BlankFrames frames;
  testing::ScriptedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  SafetyLimits limits;
  limits.tool.v_max = 0.05;
  limits.joint_margin_rad = 0;
  const double dt = 1.0 / 30;
  RigBackend b({arm.get(), &frames, &force, &sensing}, limits, dt);
  ASSERT_FALSE(b.SafetyStopped()) << b.Fault();
  // the speed limit inside the slow margin, as documented (rig/safety.h): v_max (0.1 +
  // 0.9 (q5 - 5 deg) / (15 deg - 5 deg))
  auto limit = [&](double q5) {
    return 0.05 * (0.1 + 0.9 * (q5 - limits.wrist_stop_rad) / (limits.wrist_slow_rad - limits.wrist_stop_rad));
  };
  double slowest_outside = 1, last_q5 = q[4], near_stop_speed = 0;
  int frames_run = 0, frames_inside = 0;
  for (; frames_run < 3000 && !b.SafetyStopped(); ++frames_run) {
    const double q5 = arm->Joints().q[4];
    b.Act(0.05 * toward, dt);
    const double speed = arm->LastCommand().norm();
    if (b.SafetyStopped()) break;
    if (frames_run >= 5 && q5 > limits.wrist_slow_rad) slowest_outside = std::min(slowest_outside, speed);
    if (q5 < limits.wrist_slow_rad) {
      ++frames_inside;
      EXPECT_LE(speed, limit(q5) + 1e-12) << "q5 = " << q5 * 180 / M_PI << " deg";
    }
    if (q5 < limits.wrist_stop_rad + M_PI / 180) near_stop_speed = std::max(near_stop_speed, speed);
    last_q5 = arm->Joints().q[4];
  }
  std::printf("wrist: stopped after %d frames (%d inside the slow margin) at q5 = %.2f deg; %.1f mm/s within 1 deg "
              "of the stop margin\n",
              frames_run, frames_inside, last_q5 * 180 / M_PI, 1e3 * near_stop_speed);
  ASSERT_TRUE(b.SafetyStopped()) << "q5 = " << last_q5 * 180 / M_PI << " deg";
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kWristSingularity) << b.Fault();
  EXPECT_NE(b.Fault().find("joint 5 at"), std::string::npos) << b.Fault();
  EXPECT_NEAR(slowest_outside, 0.05, 1e-9);  // full speed beyond the slow margin (after the ramp-up)
  EXPECT_GT(frames_inside, 10);
  EXPECT_GT(near_stop_speed, 0);
  EXPECT_LE(near_stop_speed, limit(limits.wrist_stop_rad + M_PI / 180) + 1e-12);  // a tenth and a bit
  const double q5 = arm->Joints().q[4];
  EXPECT_GT(q5, limits.wrist_stop_rad - 1.0 * M_PI / 180) << q5 * 180 / M_PI << " deg";  // (one frame past it)
  EXPECT_LT(q5, limits.wrist_stop_rad + 0.5 * M_PI / 180) << q5 * 180 / M_PI << " deg";
}

TEST(Viper850, RefusedWithoutTheDriver) {
  if (Viper850DriverBuilt()) GTEST_SKIP() << "the Viper 850 driver is built: this is a real-rig test";
  EXPECT_THROW(MakeViper850Arm(PlaceViper850(kTip, kStick, 0.25)), ArmError);
}

}  // namespace
}  // namespace softservo::rig

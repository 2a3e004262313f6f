// The ViSP arms (rig/visp_arms.h): the kinematic arm follows commanded tip velocities
// (to round-off, its stick's orientation held, deterministically, joints clamped at their
// limits); ViSP's simulator arm
// follows them within 2 % over 1 s (real time: the test takes ~1.5 s).
#include <gtest/gtest.h>

#include <chrono>

#include "rig/visp_arms.h"

namespace softservo::rig {
namespace {

const Eigen::Vector3d kTip(0.01, -0.02, 0.055);
const Eigen::Vector3d kStick = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();

TEST(KinematicArm, PlacedAtTheTipWithTheStick) {
  auto arm = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  EXPECT_LT((arm->TipPosition() - kTip).norm(), 1e-12);
  EXPECT_LT((arm->StickDirection() - kStick).norm(), 1e-12);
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

TEST(ViperSimArm, FollowsTheCommandedVelocityWithinTwoPercent) {
  auto arm = MakeViperSimArm(PlaceViper850(kTip, kStick, 0.25));
  EXPECT_TRUE(arm->RealTime());
  const Eigen::Vector3d start = arm->TipPosition();
  EXPECT_LT((start - kTip).norm(), 1e-6);
  const Eigen::Vector3d v(0.02, 0, -0.01);
  const auto t0 = std::chrono::steady_clock::now();
  arm->SetTipVelocity(v);
  for (int k = 0; k < 10; ++k) arm->Wait(0.1);  // 1 s of wall time
  const Eigen::Vector3d moved = arm->TipPosition() - start;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  arm->Stop();
  EXPECT_TRUE(arm->LastCommand().isZero());
  EXPECT_GE(elapsed, 1.0);
  EXPECT_LT((moved - v * elapsed).norm(), 0.02 * (v * elapsed).norm())
      << moved.transpose() * 1e3 << " mm in " << elapsed << " s";
}

TEST(Viper850, RefusedWithoutTheDriver) {
  if (Viper850DriverBuilt()) GTEST_SKIP() << "the Viper 850 driver is built: this is a real-rig test";
  EXPECT_THROW(MakeViper850Arm(PlaceViper850(kTip, kStick, 0.25)), ArmError);
}

}  // namespace
}  // namespace softservo::rig

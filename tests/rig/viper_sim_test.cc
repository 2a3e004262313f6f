// ViSP's simulated Viper 850 (vpSimulatorViper850, headless), which moves in wall time
// (its own thread integrates every 10 ms): label `walltime`, bounds generous for a loaded
// machine; the whole file takes ~4 s. What each test reads is the robot's position (its
// joints through the kinematics), never a flag:
//   * it follows a commanded tip velocity within 2 % over 1 s;
//   * Stop() halts it: 20 mm/s for 0.5 s, Stop(), then the tip moves < 0.1 mm over the
//     0.5 s after a settling time of 0.1 s (ten of its periods);
//   * made to read poses only (ArmMount::read_only), it is never put in velocity control:
//     a velocity is refused and the tip stays where it stood;
//   * the workspace box is predicted over the hold of a command (until the watchdog's stop,
//     10 frames + its poll), not one frame: 20 mm/s from 1 mm inside a face is refused and
//     the tip stays put.
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "rig/rig_backend.h"
#include "rig/timed_arm.h"
#include "rig/visp_arms.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

using Clock = std::chrono::steady_clock;
const Eigen::Vector3d kTip(0.01, -0.02, 0.055);
const Eigen::Vector3d kStick = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();

void Sleep(double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); }

TEST(ViperSimArm, FollowsTheCommandedVelocityWithinTwoPercent) {
  auto arm = MakeViperSimArm(PlaceViper850(kTip, kStick, 0.25));
  EXPECT_TRUE(arm->RealTime());
  const Eigen::Vector3d start = arm->TipPosition();
  EXPECT_LT((start - kTip).norm(), 1e-6);
  const Eigen::Vector3d v(0.02, 0, -0.01);
  const auto t0 = Clock::now();
  arm->SetTipVelocity(v);
  for (int k = 0; k < 10; ++k) arm->Wait(0.1);  // 1 s of wall time
  const Eigen::Vector3d moved = arm->TipPosition() - start;
  const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
  arm->Stop();
  EXPECT_TRUE(arm->LastCommand().isZero());
  EXPECT_GE(elapsed, 1.0);
  EXPECT_LT((moved - v * elapsed).norm(), 0.02 * (v * elapsed).norm())
      << moved.transpose() * 1e3 << " mm in " << elapsed << " s";
}

TEST(ViperSimArm, ReadOnlyRefusesMotionAndStaysPut) {
  ArmMount mount = PlaceViper850(kTip, kStick, 0.25);
  mount.read_only = true;
  auto arm = MakeViperSimArm(mount);
  const Eigen::Isometry3d start = arm->TipPose();
  EXPECT_LT((start.translation() - kTip).norm(), 1e-6);
  EXPECT_THROW(arm->SetTipVelocity(Eigen::Vector3d(0.02, 0, 0)), ArmError);
  EXPECT_THROW(arm->SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 0.1)), ArmError);
  Sleep(0.3);  // thirty of the simulator's periods
  EXPECT_LT((arm->TipPose().translation() - start.translation()).norm(), 1e-9);
  arm->Stop();
}

// The arm comes behind its driver thread (rig/timed_arm.h), the stop served on it.
TEST(ViperSimArm, StopHaltsTheRobot) {
  auto arm = MakeViperSimArm(PlaceViper850(kTip, kStick, 0.25));
  ASSERT_NE(dynamic_cast<TimedArm*>(arm.get()), nullptr);
  const Eigen::Vector3d start = arm->TipPosition();
  arm->SetTipVelocity(Eigen::Vector3d(0.02, 0, 0));
  Sleep(0.5);
  const Eigen::Vector3d before_stop = arm->TipPosition();
  ASSERT_GT((before_stop - start).norm(), 0.005) << "the robot did not move before the stop";
  const Clock::time_point t_stop = Clock::now();
  arm->Stop();
  const double stop_call_s = std::chrono::duration<double>(Clock::now() - t_stop).count();
  EXPECT_TRUE(static_cast<TimedArm&>(*arm).StopReached());
  Sleep(0.1);  // settling: ten of the simulator's periods
  const Eigen::Vector3d settled = arm->TipPosition();
  Sleep(0.5);
  const Eigen::Vector3d later = arm->TipPosition();
  std::printf("stop: Stop() took %.1f ms; the tip moved %.3f mm from the call to +0.1 s, %.4f mm over the next 0.5 s\n",
              1e3 * stop_call_s, 1e3 * (settled - before_stop).norm(), 1e3 * (later - settled).norm());
  EXPECT_LT((later - settled).norm(), 1e-4) << "the robot moves after Stop()";
  EXPECT_LT((settled - before_stop).norm(), 0.02 * (0.1 + stop_call_s) + 1e-3);  // at most the settling at 20 mm/s
  EXPECT_THROW(arm->SetTipVelocity(Eigen::Vector3d(0.02, 0, 0)), ArmError);
}

// 10 frames of 1/30 s + the watchdog's poll: the hold is 335 ms, 6.7 mm at 20 mm/s; a
// frame is 0.67 mm. From 1 mm inside the box's +x face: refused, nothing sent; the
// robot's tip 0.4 s later where it was.
TEST(ViperSimArm, BoxPredictedOverTheHoldNotOneFrame) {
  auto arm = MakeViperSimArm(PlaceViper850(kTip, kStick, 0.25));
  const Eigen::Vector3d start = arm->TipPosition();
  SafetyLimits limits;
  limits.box_min = start - Eigen::Vector3d::Constant(0.05);
  limits.box_max = start + Eigen::Vector3d(0.001, 0.05, 0.05);
  limits.tool.a_max = 10;
  testing::BlankFrames frames;
  testing::ScriptedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  const double dt = 1.0 / 30;
  RigBackend b({arm.get(), &frames, &force, &sensing}, limits, dt);
  EXPECT_NEAR(b.hold_s(), 10 * dt + kWatchdogPoll, 1e-12);
  b.Act(Eigen::Vector3d(0.02, 0, 0), dt);
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kWorkspace) << b.Fault();
  EXPECT_NE(b.Fault().find("within 335 ms"), std::string::npos) << b.Fault();
  EXPECT_EQ(b.stats().commands_sent, 0);
  Sleep(0.4);
  const Eigen::Vector3d end = arm->TipPosition();
  EXPECT_LT((end - start).norm(), 1e-5) << 1e3 * (end - start).transpose() << " mm";
}

}  // namespace
}  // namespace softservo::rig

// The guarded arm (rig/arm_guard.h), the safety layer of a command that moves the arm
// itself (`calibrate --capture`), on ViSP's kinematic Viper 850: a twist that would take
// the stick's tip out of the box within the time the arm may hold it is refused before it
// is sent; a force sample over the cutoff from the sensor's thread stops the arm, and the
// next command is refused with its reason; a joint near its limit refuses the twist; the
// stop latches (every later command throws); an arm behind its own driver thread is
// guarded through that thread; every stop latched, from whichever thread, is handed to
// the guard's on_stop hook once, after the arm's Stop. The CLI's guards on the calibrate path:
// tests/tools/calibrate_guards_test.sh.
#include <gtest/gtest.h>
#include <gmock/gmock.h>

#include <mutex>
#include <thread>
#include <vector>

#include "rig/arm_guard.h"
#include "rig/timed_arm.h"
#include "rig/visp_arms.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

using ::testing::HasSubstr;
using testing::PushedForce;

const Eigen::Vector3d kTip(0.01, -0.02, 0.055);
const Eigen::Vector3d kStick = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();
constexpr double kDt = 1.0 / 30;

SafetyLimits BoxAround(const Eigen::Vector3d& tip, double half) {
  SafetyLimits l;
  l.box_min = tip - Eigen::Vector3d::Constant(half);
  l.box_max = tip + Eigen::Vector3d::Constant(half);
  l.force_cutoff_n = 10;
  l.joint_margin_rad = 2 * M_PI / 180;
  return l;
}

std::string Thrown(const std::function<void()>& f) {
  try {
    f();
  } catch (const ArmError& e) {
    return e.what();
  }
  return "";
}

TEST(GuardedArm, MovesInsideTheBox) {
  auto device = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  PushedForce force;
  GuardedArm arm(*device, force, BoxAround(kTip, 0.01), kDt);
  arm.SetTipTwist(Eigen::Vector3d(0.02, 0, 0), Eigen::Vector3d::Zero());
  arm.Wait(kDt);
  EXPECT_NEAR(arm.TipPosition().x() - kTip.x(), 0.02 * kDt, 1e-9);
  EXPECT_FALSE(arm.guard().stopped());
}

// 5 mm from the +x face at 0.2 m/s: one command period (33 ms) would make 6.7 mm
TEST(GuardedArm, RefusesATwistThatWouldLeaveTheBoxOverItsHold) {
  auto device = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  PushedForce force;
  GuardedArm arm(*device, force, BoxAround(kTip, 0.005), kDt);
  const std::string why = Thrown([&] { arm.SetTipTwist(Eigen::Vector3d(0.2, 0, 0), Eigen::Vector3d::Zero()); });
  EXPECT_THAT(why, HasSubstr("outside the workspace box"));
  EXPECT_EQ(arm.guard().stop().kind, SafetyStopKind::kWorkspace);
  EXPECT_TRUE(device->LastCommand().isZero());
  arm.guard().Shutdown();
  EXPECT_LT((device->TipPosition() - kTip).norm(), 1e-12);  // nothing was sent
  // latched: a harmless command is refused too
  EXPECT_THAT(Thrown([&] { arm.SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()); }),
              HasSubstr("outside the workspace box"));
}

TEST(GuardedArm, AForceSampleOverTheCutoffStopsTheArmFromTheSensorsThread) {
  auto device = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  PushedForce force;
  GuardedArm arm(*device, force, BoxAround(kTip, 0.05), kDt);
  arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero());
  force.Sample({0, 0, 3});
  EXPECT_FALSE(arm.guard().stopped());
  std::thread([&] { force.Sample({0, 11, 0}); }).join();  // (no command in between)
  EXPECT_TRUE(arm.guard().stopped());
  EXPECT_EQ(arm.guard().stop().kind, SafetyStopKind::kForceCutoff);
  EXPECT_TRUE(device->LastCommand().isZero());
  EXPECT_THAT(Thrown([&] { arm.Wait(kDt); }), HasSubstr("> cutoff 10.000 N"));
  EXPECT_THAT(Thrown([&] { arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero()); }),
              HasSubstr("> cutoff 10.000 N"));
}

TEST(GuardedArm, AForceOverTheCutoffRefusesTheNextTwist) {
  auto device = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  testing::ScriptedForce force;  // (no reader thread: read at each command)
  GuardedArm arm(*device, force, BoxAround(kTip, 0.05), kDt);
  force.reading.force_n = Eigen::Vector3d(0, 0, -12);
  EXPECT_THAT(Thrown([&] { arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero()); }),
              HasSubstr("> cutoff"));
  EXPECT_TRUE(device->LastCommand().isZero());
}

TEST(GuardedArm, AJointNearItsLimitRefusesTheTwist) {
  ArmMount mount = PlaceViper850(kTip, kStick, 0.25);
  const double q1 = mount.q_home[0];
  mount.joint_limits.push_back({0, q1 - 0.01, q1 + 1.0});  // joint 1 0.6 deg above its lower limit
  auto device = MakeKinematicArm(mount);
  PushedForce force;
  GuardedArm arm(*device, force, BoxAround(kTip, 0.05), kDt);
  EXPECT_THAT(Thrown([&] { arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero()); }),
              HasSubstr("joint 1 at"));
  EXPECT_EQ(arm.guard().stop().kind, SafetyStopKind::kJointLimit);
}

// The one place every stop goes through (the rig's lab log hangs there): the force
// sample's stop from the sensor's thread, then a signal's latch from another, each handed
// to on_stop once, on the thread that latched it, with the arm already stopped; the
// first marked first; a refused twist after them adds nothing (nothing new latched).
TEST(ArmGuard, EveryStopIsHandedToOnStopOnceAfterTheArmStopped) {
  auto device = MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25));
  PushedForce force;
  struct Heard {
    SafetyStop stop;
    bool first;
    bool arm_stopped;
    std::thread::id thread;
  };
  std::mutex mutex;
  std::vector<Heard> heard;
  Arm* raw = device.get();
  GuardedArm arm(*device, force, BoxAround(kTip, 0.05), kDt, [&](const SafetyStop& s, bool first) {
    std::lock_guard<std::mutex> lock(mutex);
    heard.push_back({s, first, raw->LastCommand().isZero(), std::this_thread::get_id()});
  });
  arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero());
  ASSERT_FALSE(device->LastCommand().isZero());
  std::thread::id sensor_thread, signal_thread;
  std::thread sensor([&] {
    sensor_thread = std::this_thread::get_id();
    force.Sample({0, 11, 0});
  });
  sensor.join();
  std::thread signal([&] {
    signal_thread = std::this_thread::get_id();
    arm.guard().Latch({SafetyStopKind::kSignal, "stopped by SIGTERM"});
  });
  signal.join();
  EXPECT_THAT(Thrown([&] { arm.SetTipTwist(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero()); }),
              HasSubstr("> cutoff"));
  arm.guard().Shutdown();
  ASSERT_EQ(heard.size(), 2u);
  EXPECT_EQ(heard[0].stop.kind, SafetyStopKind::kForceCutoff);
  EXPECT_THAT(heard[0].stop.reason, HasSubstr("> cutoff 10.000 N"));
  EXPECT_TRUE(heard[0].first);
  EXPECT_TRUE(heard[0].arm_stopped);
  EXPECT_EQ(heard[0].thread, sensor_thread);
  EXPECT_EQ(heard[1].stop.kind, SafetyStopKind::kSignal);
  EXPECT_FALSE(heard[1].first);
  EXPECT_TRUE(heard[1].arm_stopped);
  EXPECT_EQ(heard[1].thread, signal_thread);
  EXPECT_EQ(arm.guard().stop().kind, SafetyStopKind::kForceCutoff) << "the first stop is the run's";
}

// An arm behind its own driver thread (a TimedArm owning it, as the ViSP robots come,
// rig/visp_arms.h): the guard calls through that thread (no second one over it), timed at
// the watchdog's period, and its stop goes through it (served, the arm stopped).
TEST(GuardedArm, UsesTheArmsOwnDriverThread) {
  auto device = std::make_unique<TimedArm>(MakeKinematicArm(PlaceViper850(kTip, kStick, 0.25)), 5.0);
  PushedForce force;
  GuardedArm arm(*device, force, BoxAround(kTip, 0.01), kDt);
  EXPECT_EQ(&arm.guard().timed_arm(), device.get());
  EXPECT_EQ(device->timeout_s(), arm.guard().watchdog_s());
  arm.SetTipTwist(Eigen::Vector3d(0.02, 0, 0), Eigen::Vector3d::Zero());
  arm.guard().Latch({SafetyStopKind::kSignal, "test stop"});
  EXPECT_TRUE(device->StopReached());
  EXPECT_EQ(arm.guard().stop().reason, "test stop");  // (reached: nothing added)
  EXPECT_TRUE(device->LastCommand().isZero());
}

}  // namespace
}  // namespace softservo::rig

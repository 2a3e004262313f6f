// The rig's safety layer and RigBackend on scripted parts (tests/rig/fake_rig.h): each
// stop rule, the command's limits, the watchdog on a stalled caller and on a signal,
// a driver exception caught at the backend's edge; every stop leaves zero velocity.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <thread>

#include "rig/rig_backend.h"
#include "rig/safety.h"
#include "rig/signals.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

using testing::BlankFrames;
using testing::ExactArm;
using testing::ScriptedForce;

SafetyLimits Box(double half) {
  SafetyLimits l;
  l.tool.v_max = 0.05;
  l.tool.a_max = 10;
  l.box_min = Eigen::Vector3d::Constant(-half);
  l.box_max = Eigen::Vector3d::Constant(half);
  l.joint_margin_rad = 0.1;
  l.force_cutoff_n = 5;
  return l;
}

ForceReading Force(double fz, double age = 0) {
  ForceReading r;
  r.valid = true;
  r.count = 1;
  r.force_n = {0, 0, fz};
  r.age_s = age;
  return r;
}

TEST(SafetyLayer, EachStopRule) {
  const SafetyLayer s(Box(0.1));
  const ArmJoints ok{Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(-1), Eigen::Vector3d::Constant(1)};
  EXPECT_FALSE(s.Check(Eigen::Vector3d::Zero(), ok, Force(1)));
  EXPECT_EQ(s.Check(Eigen::Vector3d::Zero(), ok, Force(6)).kind, SafetyStopKind::kForceCutoff);
  EXPECT_EQ(s.Check(Eigen::Vector3d::Zero(), ok, Force(1, 1.0)).kind, SafetyStopKind::kForceSensor);
  EXPECT_EQ(s.Check(Eigen::Vector3d::Zero(), ok, ForceReading{}).kind, SafetyStopKind::kForceSensor);
  EXPECT_EQ(s.Check(Eigen::Vector3d(0, 0.2, 0), ok, Force(1)).kind, SafetyStopKind::kWorkspace);
  ArmJoints near = ok;
  near.q[1] = 0.95;  // within 0.1 of +1
  const SafetyStop j = s.Check(Eigen::Vector3d::Zero(), near, Force(1));
  EXPECT_EQ(j.kind, SafetyStopKind::kJointLimit);
  EXPECT_NE(j.reason.find("joint 2"), std::string::npos) << j.reason;
}

TEST(SafetyLayer, CommandLimitsAndBox) {
  SafetyLayer s(Box(0.1));
  SafetyStop stop;
  // speed: saturated to v_max, direction kept
  const Eigen::Vector3d v = s.Command(Eigen::Vector3d(1, 0, 0), Eigen::Vector3d::Zero(), 0.01, &stop);
  EXPECT_FALSE(stop);
  EXPECT_NEAR(v.x(), 0.05, 1e-12);
  // a frame that would leave the box: stopped, nothing sent
  const Eigen::Vector3d out = s.Command(Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0.0999, 0, 0), 0.01, &stop);
  EXPECT_EQ(stop.kind, SafetyStopKind::kWorkspace);
  EXPECT_TRUE(out.isZero());
  // dry run: zero whatever is wanted
  SafetyLimits dry = Box(0.1);
  dry.dry_run = true;
  SafetyLayer d(dry);
  SafetyStop none;
  EXPECT_TRUE(d.Command(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero(), 0.01, &none).isZero());
  // the floor: the frame ends on it
  SafetyLimits fl = Box(0.1);
  fl.tool.min_tip_z = -0.0001;
  SafetyLayer f(fl);
  const Eigen::Vector3d down = f.Command(Eigen::Vector3d(0, 0, -0.05), Eigen::Vector3d::Zero(), 0.01, &none);
  EXPECT_NEAR(down.z() * 0.01, -0.0001, 1e-15);
}

struct Parts {
  ExactArm arm;
  BlankFrames frames;
  ScriptedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  RigParts rig() { return {&arm, &frames, &force, &sensing}; }
};

TEST(RigBackend, ActReturnsTheMeasuredDisplacementAndStopsOnForce) {
  Parts p;
  RigBackend b(p.rig(), Box(0.1), 0.01);
  const Eigen::Vector3d d = b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  EXPECT_NEAR(d.x(), 1e-4, 1e-15);
  EXPECT_TRUE(b.Fault().empty());
  p.force.reading = Force(9);
  const Eigen::Vector3d d2 = b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  EXPECT_TRUE(d2.isZero());
  EXPECT_TRUE(b.SafetyStopped());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kForceCutoff);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  EXPECT_TRUE(p.arm.stopped);
}

TEST(RigBackend, DriverExceptionIsCaughtAtTheEdge) {
  Parts p;
  RigBackend b(p.rig(), Box(0.1), 0.01);
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  p.arm.throw_on_command = true;
  EXPECT_NO_THROW(b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01));
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kDriverError);
  EXPECT_NE(b.Fault().find("scripted driver failure"), std::string::npos) << b.Fault();
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  // a camera that fails is a driver error too
  Parts q;
  RigBackend c(q.rig(), Box(0.1), 0.01);
  q.frames.fail = true;
  const Observation obs = c.Sense();
  EXPECT_FALSE(obs.valid);
  EXPECT_EQ(c.stop().kind, SafetyStopKind::kDriverError);
}

TEST(RigBackend, WatchdogStopsAStalledCaller) {
  Parts p;
  RigBackend b(p.rig(), Box(0.1), 0.01);  // k = 10 frames = 0.1 s
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  EXPECT_FALSE(p.arm.LastCommand().isZero());
  std::this_thread::sleep_for(std::chrono::milliseconds(400));  // the loop stalls
  EXPECT_TRUE(p.arm.stopped);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kWatchdog);
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);  // the next command is refused
  EXPECT_TRUE(p.arm.LastCommand().isZero());
}

TEST(RigBackend, SignalStopsTheArmFromTheWatchdogThread) {
  Parts p;
  ClearStopSignal();
  InstallStopSignals();
  {
    RigBackend b(p.rig(), Box(0.1), 0.01);
    b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
    std::raise(SIGTERM);
    for (int i = 0; i < 1000 && !b.SafetyStopped(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    EXPECT_TRUE(p.arm.stopped);
    EXPECT_EQ(b.stop().kind, SafetyStopKind::kSignal);
    EXPECT_NE(b.Fault().find("SIGTERM"), std::string::npos) << b.Fault();
  }
  RestoreStopSignals();
  ClearStopSignal();
}

}  // namespace
}  // namespace softservo::rig

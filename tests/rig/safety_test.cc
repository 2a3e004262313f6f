// The rig's safety layer and RigBackend on scripted parts (tests/rig/fake_rig.h): each
// stop rule (the force's norm in any direction, each face of the box), the command's
// limits and its box and floor over the time the arm holds it, the watchdog on a
// stalled caller, a stop from another thread (a signal's hook), a force sample that
// stops the arm from the sensor's thread, a position read that hangs, frame overruns,
// a driver exception caught at the backend's edge, the wrist singularity's start
// refusal, slow-down and stop, the box over the hold of an arm in wall time, a command
// that hangs on an arm behind its own driver thread (the stop reported as not reaching
// it); every stop leaves zero velocity, and each timed one is shown against its stated
// detection time.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <thread>

#include "rig/rig_backend.h"
#include "rig/safety.h"
#include "rig/timed_arm.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

using testing::BlankFrames;
using testing::ExactArm;
using testing::PushedForce;
using testing::ScriptedForce;
using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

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

ForceReading Force3(const Eigen::Vector3d& f) {
  ForceReading r = Force(0);
  r.force_n = f;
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
  // the lower side too: within the margin of -1, and at it
  for (const double q : {-0.95, -1.0}) {
    ArmJoints low = ok;
    low.q[2] = q;
    const SafetyStop l = s.Check(Eigen::Vector3d::Zero(), low, Force(1));
    EXPECT_EQ(l.kind, SafetyStopKind::kJointLimit) << q;
    EXPECT_NE(l.reason.find("joint 3"), std::string::npos) << l.reason;
  }
  ArmJoints inside = ok;
  inside.q[2] = -0.85;  // outside the margin of -1: no stop
  EXPECT_FALSE(s.Check(Eigen::Vector3d::Zero(), inside, Force(1)));
}

// the cutoff is on |F|: a lateral force, a pulling (negative) one, one spread over the
// axes each stop the arm; just below the cutoff in every direction does not
TEST(SafetyLayer, ForceCutoffOnTheNormInEveryDirection) {
  const SafetyLayer s(Box(0.1));  // cutoff 5 N
  const ArmJoints ok{Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(-1), Eigen::Vector3d::Constant(1)};
  const Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& f : {Eigen::Vector3d(6, 0, 0), Eigen::Vector3d(0, -6, 0), Eigen::Vector3d(0, 0, -6),
                                   Eigen::Vector3d(3, 3, 3)}) {
    const SafetyStop stop = s.Check(tip, ok, Force3(f));
    EXPECT_EQ(stop.kind, SafetyStopKind::kForceCutoff) << f.transpose();
    EXPECT_EQ(s.CheckForce(Force3(f)).kind, SafetyStopKind::kForceCutoff) << f.transpose();
  }
  for (const Eigen::Vector3d& f : {Eigen::Vector3d(4.9, 0, 0), Eigen::Vector3d(0, 0, -4.9), Eigen::Vector3d(2.8, 2.8, 2.8)})
    EXPECT_FALSE(s.Check(tip, ok, Force3(f))) << f.transpose();
  EXPECT_NE(s.Check(tip, ok, Force3({0, -6, 0})).reason.find("(0.000, -6.000, 0.000)"), std::string::npos);
}

// a tip past each face of the box, lower and upper, on each axis, stops the arm, now
// (Check) and as a command's destination (Command); 1 mm inside each face does not
TEST(SafetyLayer, EveryFaceOfTheBox) {
  SafetyLimits l = Box(0.1);
  l.box_min = {-0.1, -0.2, -0.3};
  l.box_max = {0.4, 0.5, 0.6};
  const ArmJoints ok{Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(-1), Eigen::Vector3d::Constant(1)};
  const Eigen::Vector3d centre = 0.5 * (l.box_min + l.box_max);
  for (int axis = 0; axis < 3; ++axis) {
    for (const bool lower : {true, false}) {
      const double face = lower ? l.box_min[axis] : l.box_max[axis], out = lower ? -0.001 : 0.001;
      Eigen::Vector3d past = centre, inside = centre;
      past[axis] = face + out;
      inside[axis] = face - out;
      const SafetyLayer s(l);
      EXPECT_EQ(s.Check(past, ok, Force(0)).kind, SafetyStopKind::kWorkspace) << "axis " << axis << " lower " << lower;
      EXPECT_FALSE(s.Check(inside, ok, Force(0))) << "axis " << axis << " lower " << lower;
      // a command from just inside toward the face, 2 mm in the frame
      SafetyLayer c(l);
      Eigen::Vector3d v = Eigen::Vector3d::Zero();
      v[axis] = lower ? -0.2 : 0.2;
      SafetyLimits fast = l;
      fast.tool.v_max = 1;
      fast.tool.a_max = 1e3;
      SafetyLayer f(fast);
      SafetyStop stop;
      const Eigen::Vector3d sent = f.Command(v, inside, 0.01, 0.01, &stop);
      EXPECT_EQ(stop.kind, SafetyStopKind::kWorkspace) << "axis " << axis << " lower " << lower;
      EXPECT_TRUE(sent.isZero());
    }
  }
}

// an arm that moves in wall time holds a command until the next one or the watchdog's
// stop: the box is predicted over that hold (50 mm/s for 0.34 s is 17 mm), the floor is
// kept over it; the kinematic arm's hold is one frame
TEST(SafetyLayer, BoxAndFloorOverTheHold) {
  SafetyLimits l = Box(0.1);
  l.tool.a_max = 1e3;
  const Eigen::Vector3d tip(0.09, 0, 0), v(0.05, 0, 0);
  SafetyStop stop;
  SafetyLayer one_frame(l);
  EXPECT_NEAR(one_frame.Command(v, tip, 0.01, 0.01, &stop).x(), 0.05, 1e-12);  // 0.5 mm: inside
  EXPECT_FALSE(stop);
  SafetyLayer held(l);
  EXPECT_TRUE(held.Command(v, tip, 0.01, 0.34, &stop).isZero());  // 17 mm: 7 mm past the face
  EXPECT_EQ(stop.kind, SafetyStopKind::kWorkspace);
  EXPECT_NE(stop.reason.find("within 340 ms"), std::string::npos) << stop.reason;
  // the floor: 10 mm above it, 50 mm/s down, held 0.34 s: the velocity that ends the hold on it
  SafetyLimits fl = Box(0.1);
  fl.tool.a_max = 1e3;
  fl.tool.min_tip_z = 0;
  SafetyLayer f(fl);
  SafetyStop none;
  const Eigen::Vector3d down = f.Command(Eigen::Vector3d(0, 0, -0.05), Eigen::Vector3d(0, 0, 0.01), 0.01, 0.34, &none);
  EXPECT_FALSE(none);
  EXPECT_NEAR(down.z() * 0.34, -0.01, 1e-15);
  SafetyLayer g(fl);  // one frame: the full 50 mm/s (0.5 mm in the frame)
  EXPECT_NEAR(g.Command(Eigen::Vector3d(0, 0, -0.05), Eigen::Vector3d(0, 0, 0.01), 0.01, 0.01, &none).z(), -0.05,
              1e-12);
}

// the wrist joint (here joint 2 of 3) near 0 or 180 deg: a start within the slow margin
// (15 deg) refused; in motion the speed limit falls linearly to a tenth at the stop
// margin (5 deg), where the arm stops, the joint and its angle named; an arm without a wrist
// joint never
TEST(SafetyLayer, WristSingularity) {
  const SafetyLayer s(Box(0.1));  // v_max 0.05 m/s
  auto wrist = [](double deg) {
    ArmJoints j{Eigen::Vector3d(0, deg * M_PI / 180, 0), Eigen::Vector3d::Constant(-4), Eigen::Vector3d::Constant(4)};
    j.wrist_joint = 1;
    return j;
  };
  const Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  const SafetyStop start = s.CheckStart(wrist(10));
  EXPECT_EQ(start.kind, SafetyStopKind::kWristSingularity);
  EXPECT_NE(start.reason.find("start pose refused: joint 2 at 10.00 deg, 10.00 deg from the wrist singularity"),
            std::string::npos)
      << start.reason;
  EXPECT_NE(start.reason.find("within the start margin 15.0 deg"), std::string::npos) << start.reason;
  EXPECT_FALSE(s.CheckStart(wrist(16)));
  EXPECT_EQ(s.CheckStart(wrist(-170)).kind, SafetyStopKind::kWristSingularity);  // 10 deg from 180
  EXPECT_FALSE(s.Check(tip, wrist(10), Force(0)));  // in motion: slowed, not stopped
  for (const double deg : {4.0, -4.0, 176.0, 0.0}) {
    const SafetyStop stop = s.Check(tip, wrist(deg), Force(0));
    EXPECT_EQ(stop.kind, SafetyStopKind::kWristSingularity) << deg;
    EXPECT_NE(stop.reason.find("joint 2 at"), std::string::npos) << stop.reason;
    EXPECT_NE(stop.reason.find("within the stop margin 5.0 deg"), std::string::npos) << stop.reason;
  }
  EXPECT_EQ(s.WristSpeedScale(wrist(30)), 1);
  EXPECT_NEAR(s.WristSpeedScale(wrist(10)), 0.55, 1e-12);  // 0.1 + 0.9 * 5 / 10
  EXPECT_NEAR(s.WristSpeedScale(wrist(-172.5)), 0.325, 1e-12);  // 7.5 deg from 180
  EXPECT_EQ(s.WristSpeedScale(wrist(5)), 0);
  ArmJoints none = wrist(0);
  none.wrist_joint = -1;
  EXPECT_FALSE(s.CheckStart(none));
  EXPECT_FALSE(s.Check(tip, none, Force(0)));
  EXPECT_EQ(s.WristSpeedScale(none), 1);
  // the scale caps the speed the command is limited to
  SafetyLimits fast = Box(0.1);
  fast.tool.a_max = 1e3;
  SafetyLayer c(fast);
  SafetyStop stop;
  EXPECT_NEAR(c.Command(Eigen::Vector3d(1, 0, 0), tip, 0.01, 0.01, &stop, s.WristSpeedScale(wrist(10))).norm(), 0.0275,
              1e-12);
  EXPECT_FALSE(stop);
}

TEST(SafetyLayer, CommandLimitsAndBox) {
  SafetyLayer s(Box(0.1));
  SafetyStop stop;
  // speed: saturated to v_max, direction kept
  const Eigen::Vector3d v = s.Command(Eigen::Vector3d(1, 0, 0), Eigen::Vector3d::Zero(), 0.01, 0.01, &stop);
  EXPECT_FALSE(stop);
  EXPECT_NEAR(v.x(), 0.05, 1e-12);
  // a frame that would leave the box: stopped, nothing sent
  const Eigen::Vector3d out = s.Command(Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0.0999, 0, 0), 0.01, 0.01, &stop);
  EXPECT_EQ(stop.kind, SafetyStopKind::kWorkspace);
  EXPECT_TRUE(out.isZero());
  // dry run: zero whatever is wanted
  SafetyLimits dry = Box(0.1);
  dry.dry_run = true;
  SafetyLayer d(dry);
  SafetyStop none;
  EXPECT_TRUE(d.Command(Eigen::Vector3d(0.01, 0, 0), Eigen::Vector3d::Zero(), 0.01, 0.01, &none).isZero());
  // the floor: the frame ends on it
  SafetyLimits fl = Box(0.1);
  fl.tool.min_tip_z = -0.0001;
  SafetyLayer f(fl);
  const Eigen::Vector3d down = f.Command(Eigen::Vector3d(0, 0, -0.05), Eigen::Vector3d::Zero(), 0.01, 0.01, &none);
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

// a signal's hook (tools/signals.h) calls StopNow from the watcher thread
TEST(RigBackend, StopNowFromAnotherThread) {
  Parts p;
  RigBackend b(p.rig(), Box(0.1), 0.01);
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  std::thread([&] { b.StopNow({SafetyStopKind::kSignal, "stopped by SIGHUP"}); }).join();
  EXPECT_TRUE(p.arm.stopped);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kSignal);
  EXPECT_EQ(b.Fault(), "stopped by SIGHUP");
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
}

// a force sample above the cutoff stops the arm from the sensor's thread, before the loop
// acts again: a lateral one, then (a fresh rig) a pulling one
TEST(RigBackend, ForceSampleStopsTheArmFromTheSensorThread) {
  for (const Eigen::Vector3d& f : {Eigen::Vector3d(0, 9, 0), Eigen::Vector3d(0, 0, -9)}) {
    ExactArm arm;
    BlankFrames frames;
    PushedForce force;
    CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
    RigBackend b({&arm, &frames, &force, &sensing}, Box(0.1), 0.01);
    b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
    force.Sample({0, 0, 1});
    EXPECT_FALSE(b.SafetyStopped());
    std::thread([&] { force.Sample(f); }).join();  // (no Act in between)
    EXPECT_TRUE(arm.stopped) << f.transpose();
    EXPECT_TRUE(arm.LastCommand().isZero());
    EXPECT_EQ(b.stop().kind, SafetyStopKind::kForceCutoff) << b.Fault();
    // and a sensor that reports itself silent past its timeout
  }
  ExactArm arm;
  BlankFrames frames;
  PushedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  RigBackend b({&arm, &frames, &force, &sensing}, Box(0.1), 0.01);
  b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  {
    std::lock_guard<std::mutex> lock(force.mutex);
    ForceReading old = force.reading;
    old.age_s = 1.0;  // > force_timeout_s = 0.25
    force.monitor(old);
  }
  EXPECT_TRUE(arm.stopped);
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kForceSensor) << b.Fault();
}

// the arm's position read hangs (a driver that stopped answering): the watchdog stops the
// arm within its period (k = 10 frames of 10 ms) and the loop's call returns as an error
// after it; the stop is shown against period + one frame
TEST(RigBackend, HungDriverReadStopsTheArmWithinTheWatchdogPeriod) {
  Parts p;
  auto b = std::make_unique<RigBackend>(p.rig(), Box(0.1), 0.01);
  b->Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
  const Clock::time_point last_command = Clock::now();
  p.arm.HangReads(true);
  const Clock::time_point t0 = Clock::now();
  b->Act(Eigen::Vector3d(0.01, 0, 0), 0.01);  // hangs in TipPosition, returns after the timeout
  const double returned_s = Since(t0);
  EXPECT_TRUE(p.arm.stopped);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  const double stopped_s = std::chrono::duration<double>(p.arm.stop_time - last_command).count();
  std::printf("hung read: arm stopped %.3f s after the last command (watchdog %.3f s + one frame %.3f s); the "
              "loop's call returned after %.3f s\n",
              stopped_s, b->watchdog_s(), 0.01, returned_s);
  EXPECT_LE(stopped_s, b->watchdog_s() + 0.01 + 0.05);  // (+ 50 ms: the scheduler of a loaded machine)
  EXPECT_TRUE(b->SafetyStopped());
  const SafetyStopKind kind = b->stop().kind;
  EXPECT_TRUE(kind == SafetyStopKind::kWatchdog || kind == SafetyStopKind::kDriverError) << b->Fault();
  // the next read is refused at once (the hung one may still hold the driver)
  const Clock::time_point t1 = Clock::now();
  b->Sense();
  EXPECT_LT(Since(t1), 0.05);
  b.reset();
  p.arm.HangReads(false);  // (the hung call ends; its worker with it)
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
}

// An arm that moves in wall time holds a command until the next or the watchdog's stop
// (10 frames of 10 ms + its poll = 102 ms): 20 mm/s from 1 mm inside the box's face
// would leave it within the hold (2 mm) though not within the frame (0.2 mm): stopped,
// nothing sent, the tip where it was. The same on an arm that does not move in wall
// time (the hold one frame) is sent.
TEST(RigBackend, BoxPredictedOverTheHoldOfAnArmInWallTime) {
  Parts p;
  p.arm.tip = Eigen::Vector3d(0.099, 0, 0);
  RigBackend b(p.rig(), Box(0.1), 0.01);
  EXPECT_NEAR(b.hold_s(), b.watchdog_s() + kWatchdogPoll, 1e-15);
  EXPECT_TRUE(b.Act(Eigen::Vector3d(0.02, 0, 0), 0.01).isZero());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kWorkspace) << b.Fault();
  EXPECT_NE(b.Fault().find("within 102 ms"), std::string::npos) << b.Fault();
  EXPECT_EQ(b.stats().commands_sent, 0);
  EXPECT_EQ(p.arm.tip, Eigen::Vector3d(0.099, 0, 0));
  Parts q;
  q.arm.real_time = false;
  q.arm.tip = Eigen::Vector3d(0.099, 0, 0);
  RigBackend k(q.rig(), Box(0.1), 0.01);
  EXPECT_EQ(k.hold_s(), 0.01);
  k.Act(Eigen::Vector3d(0.02, 0, 0), 0.01);
  EXPECT_FALSE(k.SafetyStopped()) << k.Fault();
  EXPECT_EQ(k.stats().commands_sent, 1);
}

// A command that hangs on an arm behind its own driver thread (a TimedArm owning it, as
// the ViSP robots come): the loop's call returns after the timeout, the run stops, and
// the stop's reason says the stop could not reach the driver (the hardware E-stop is the
// guard); nothing deadlocks: the backend and the arm are destroyed while the call hangs.
// What it checks needs the stop to come while the command hangs. A loaded machine may
// stall the test longer than the watchdog's period between its two commands (or a read on
// the driver thread past its timeout): the watchdog then stops the arm before the second
// command reaches the driver. The driver records which came first (hung_commands_at_stop:
// no command had hung when its Stop came); only that case is tried again, up to
// kAttempts times, each printed. A stop delivered beside the hung call (the bug this
// catches) has a hung command before it and fails at once.
TEST(RigBackend, HungCommandOnADriverThreadReportsTheStopUndeliverable) {
  constexpr int kAttempts = 5;
  SafetyLimits limits = Box(0.1);
  limits.watchdog_frames = 50;  // 0.5 s at 10 ms frames: the arm's timeout too
  for (int attempt = 1;; ++attempt) {
    Parts p;
    auto driver = std::make_unique<ExactArm>();
    ExactArm& exact = *driver;
    auto arm = std::make_unique<TimedArm>(std::move(driver), 5.0);
    RigParts parts = p.rig();
    parts.arm = arm.get();
    auto b = std::make_unique<RigBackend>(parts, limits, 0.01);  // (the arm's timeout: the watchdog's)
    EXPECT_EQ(arm->timeout_s(), b->watchdog_s());
    b->Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
    exact.HangCommands(true);
    const Clock::time_point t0 = Clock::now();
    EXPECT_NO_THROW(b->Act(Eigen::Vector3d(0.01, 0, 0), 0.01));
    std::printf("hung command: the loop's call returned after %.3f s (timeout %.3f s)\n", Since(t0), b->watchdog_s());
    if (exact.stopped && exact.hung_commands_at_stop.load() == 0 && attempt < kAttempts) {
      std::printf("attempt %d: the arm was stopped before the command hung (%s): the machine stalled; again\n",
                  attempt, b->Fault().c_str());
      exact.HangCommands(false);
      continue;
    }
    EXPECT_TRUE(b->SafetyStopped());
    const SafetyStopKind kind = b->stop().kind;
    EXPECT_TRUE(kind == SafetyStopKind::kWatchdog || kind == SafetyStopKind::kDriverError) << b->Fault();
    EXPECT_NE(b->Fault().find("the stop has not reached the driver: its driver thread is inside SetTipVelocity"),
              std::string::npos)
        << b->Fault();
    EXPECT_NE(b->Fault().find("only the hardware E-stop stops the arm now"), std::string::npos) << b->Fault();
    EXPECT_EQ(exact.hung_commands.load(), 1);
    EXPECT_FALSE(exact.stopped);  // (nothing called it beside the hung call)
    EXPECT_FALSE(arm->LastCommand().isZero());  // what the driver still holds
    b.reset();
    arm.reset();  // (returns at once: the thread is left to its call, the arm with it)
    exact.HangCommands(false);  // released: the thread serves the stop, ends, destroys the arm
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    break;
  }
}

// frames slower than frame_dt on an arm that moves in wall time: counted; overrun_frames
// of them in a row stop the arm (`overrun`) at the last one; a single slow frame does not
TEST(RigBackend, OverrunsInARowStopTheArm) {
  Parts p;
  SafetyLimits l = Box(0.1);
  l.overrun_frames = 3;
  RigBackend b(p.rig(), l, 0.01);
  auto frame = [&](double sleep_s) {
    std::this_thread::sleep_for(std::chrono::duration<double>(sleep_s));
    b.Act(Eigen::Vector3d(0.001, 0, 0), 0.01);
  };
  frame(0);
  frame(0.03);  // one slow frame, then on time
  frame(0.0);
  EXPECT_EQ(b.stats().overruns, 1);
  EXPECT_FALSE(b.SafetyStopped());
  for (int k = 0; k < 2; ++k) frame(0.03);
  EXPECT_FALSE(b.SafetyStopped());
  const Clock::time_point t0 = Clock::now();
  frame(0.03);  // the third in a row
  EXPECT_TRUE(b.SafetyStopped());
  EXPECT_EQ(b.stop().kind, SafetyStopKind::kOverrun) << b.Fault();
  EXPECT_NE(b.Fault().find("3 frames in a row"), std::string::npos) << b.Fault();
  EXPECT_TRUE(p.arm.stopped);
  EXPECT_TRUE(p.arm.LastCommand().isZero());
  EXPECT_GE(b.stats().overruns, 4);
  EXPECT_LE(std::chrono::duration<double>(p.arm.stop_time - t0).count(), 0.03 + 0.01 + 0.05);
  // the kinematic arm (not in wall time) never overruns
  Parts q;
  q.arm.real_time = false;
  RigBackend k(q.rig(), l, 0.01);
  for (int i = 0; i < 5; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    k.Act(Eigen::Vector3d(0.001, 0, 0), 0.01);
  }
  EXPECT_EQ(k.stats().overruns, 0);
  EXPECT_FALSE(k.SafetyStopped());
}

}  // namespace
}  // namespace softservo::rig

// Scripted rig parts for the rig's tests: an arm that moves exactly as commanded (or
// throws, or whose position read or command hangs), a frame source of blank frames, a force source
// with a settable reading, one whose samples come from the test's thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>

#include "core/devices/arm.h"
#include "core/devices/force_source.h"
#include "core/devices/frame_source.h"

namespace softservo::rig::testing {

class ExactArm final : public Arm {
 public:
  std::string Name() const override { return "exact"; }
  void SetTipVelocity(const Eigen::Vector3d& v) override {
    {  // a command that hangs until released
      std::unique_lock<std::mutex> lock(hang_mutex);
      if (hang_commands) ++hung_commands;
      hang_changed.wait(lock, [&] { return !hang_commands; });
    }
    std::lock_guard<std::mutex> lock(mutex);
    if (throw_on_command) throw ArmError("scripted driver failure");
    if (stopped) throw ArmError("stopped");
    velocity = v;
  }
  void Wait(double dt) override {
    std::lock_guard<std::mutex> lock(mutex);
    tip += velocity * dt;
    q += velocity * dt;  // one "joint" per axis: q follows the tip
  }
  bool RealTime() const override { return real_time; }  // (the watchdog then has no floor)
  Eigen::Vector3d TipPosition() override {
    {  // a read that hangs until released (the stop path must not wait for it)
      std::unique_lock<std::mutex> lock(hang_mutex);
      hang_changed.wait(lock, [&] { return !hang_reads; });
    }
    std::lock_guard<std::mutex> lock(mutex);
    return tip;
  }
  void HangReads(bool hang) {
    std::lock_guard<std::mutex> lock(hang_mutex);
    hang_reads = hang;
    hang_changed.notify_all();
  }
  void HangCommands(bool hang) {
    std::lock_guard<std::mutex> lock(hang_mutex);
    hang_commands = hang;
    hang_changed.notify_all();
  }
  Eigen::Vector3d StickDirection() override { return Eigen::Vector3d::UnitZ(); }
  ArmJoints Joints() override {
    std::lock_guard<std::mutex> lock(mutex);
    return {q, Eigen::Vector3d::Constant(-1), Eigen::Vector3d::Constant(1)};
  }
  void Stop() noexcept override {
    hung_commands_at_stop.store(hung_commands.load());
    std::lock_guard<std::mutex> lock(mutex);
    velocity.setZero();
    stopped = true;
    stop_time = std::chrono::steady_clock::now();
  }
  Eigen::Vector3d LastCommand() const override {
    std::lock_guard<std::mutex> lock(mutex);
    return velocity;
  }

  mutable std::mutex mutex;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero(), velocity = Eigen::Vector3d::Zero();
  Eigen::VectorXd q = Eigen::Vector3d::Zero();
  bool stopped = false, throw_on_command = false, real_time = true;
  std::chrono::steady_clock::time_point stop_time;  // of the last Stop
  std::mutex hang_mutex;
  std::condition_variable hang_changed;
  bool hang_reads = false, hang_commands = false;
  std::atomic<int> hung_commands{0};           // commands that entered a hang
  std::atomic<int> hung_commands_at_stop{-1};  // hung_commands when Stop last came (-1: never)
};

class ScriptedForce final : public ForceSource {
 public:
  std::string Name() const override { return "scripted"; }
  ForceReading Latest() override { return reading; }
  bool Bias(std::string*) override { return true; }
  ForceReading reading = [] {
    ForceReading r;
    r.valid = true;
    r.count = 1;
    return r;
  }();
};

// A force source whose samples the test hands over (Sample), as a sensor's reader thread
// would: each goes to the monitor at once, on the caller's thread.
class PushedForce final : public ForceSource {
 public:
  std::string Name() const override { return "pushed"; }
  ForceReading Latest() override {
    std::lock_guard<std::mutex> lock(mutex);
    return reading;
  }
  bool Bias(std::string*) override { return true; }
  void SetMonitor(Monitor m) override {
    std::lock_guard<std::mutex> lock(mutex);
    monitor = std::move(m);
  }
  void Sample(const Eigen::Vector3d& force_n) {
    std::lock_guard<std::mutex> lock(mutex);
    reading.valid = true;
    reading.force_n = force_n;
    ++reading.count;
    if (monitor) monitor(reading);
  }
  std::mutex mutex;
  ForceReading reading = [] {
    ForceReading r;
    r.valid = true;
    r.count = 1;
    return r;
  }();
  Monitor monitor;
};

// Frames of nothing (perception then reports an invalid observation): enough for the
// safety tests, which act whatever the observation.
class BlankFrames final : public FrameSource {
 public:
  std::string Name() const override { return "blank"; }
  CameraIntrinsics Intrinsics() const override { return {}; }
  bool Paced() const override { return false; }
  GrabStatus Grab(RgbdFrame& frame, double, std::string* why) override {
    if (fail) {
      *why = "scripted camera failure";
      return GrabStatus::kError;
    }
    frame.width = 64, frame.height = 48;
    frame.rgb.assign(3 * 64 * 48, 0);
    frame.depth_m.assign(64 * 48, std::numeric_limits<float>::quiet_NaN());
    frame.depth_mm.assign(64 * 48, 0);
    frame.index = index++;
    return GrabStatus::kOk;
  }
  int64_t index = 0;
  bool fail = false;
};

}  // namespace softservo::rig::testing

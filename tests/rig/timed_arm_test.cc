// The arm's driver thread (rig/timed_arm.h) over a probe driver that counts the calls
// inside it at once (an atomic in-call counter), logs the order it sees them in and can
// hold a call until the test releases it: no two calls overlap; a stop while a read is in
// flight is served next, before the queued calls, and drops the queued command; a hung
// command times out in its caller, the stop is reported as not reaching the driver, the
// thread is given up and nothing deadlocks; over a public arm the stop then goes to the
// arm's own Stop.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "rig/timed_arm.h"

namespace softservo::rig {
namespace {

using Clock = std::chrono::steady_clock;

// A call held until released.
class Gate {
 public:
  void Close() {
    std::lock_guard<std::mutex> lock(mutex_);
    open_ = false;
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mutex_);
    open_ = true;
    changed_.notify_all();
  }
  void Pass() {
    std::unique_lock<std::mutex> lock(mutex_);
    ++waiting_;
    changed_.notify_all();
    changed_.wait(lock, [&] { return open_; });
    --waiting_;
  }
  // until a call waits at the gate (bounded: a broken serialisation fails, not hangs)
  bool AwaitCaller() {
    std::unique_lock<std::mutex> lock(mutex_);
    return changed_.wait_for(lock, std::chrono::seconds(20), [&] { return waiting_ > 0; });
  }

 private:
  std::mutex mutex_;
  std::condition_variable changed_;
  bool open_ = true;
  int waiting_ = 0;
};

// A driver as the thread sees it: every call counted in flight (the largest count
// kept), logged in the order it entered; reads and commands each held at their gate.
class ProbeDriver final : public Arm {
 public:
  explicit ProbeDriver(std::atomic<bool>* destroyed = nullptr) : destroyed_(destroyed) {}
  ~ProbeDriver() override {
    if (destroyed_) destroyed_->store(true);
  }
  std::string Name() const override { return "probe"; }
  void SetTipVelocity(const Eigen::Vector3d& v) override {
    InCall c(*this, "SetTipVelocity " + std::to_string(v.x()));
    command_gate.Pass();
    if (stopped.load()) throw ArmError("probe: stopped");
    std::lock_guard<std::mutex> lock(mutex_);
    velocity_ = v;
  }
  void Wait(double) override { InCall c(*this, "Wait"); }
  bool RealTime() const override { return false; }
  Eigen::Vector3d TipPosition() override {
    InCall c(*this, "TipPosition");
    read_gate.Pass();
    return Eigen::Vector3d::Zero();
  }
  Eigen::Vector3d StickDirection() override {
    InCall c(*this, "StickDirection");
    return Eigen::Vector3d::UnitZ();
  }
  ArmJoints Joints() override {
    InCall c(*this, "Joints");
    return {};
  }
  void Stop() noexcept override {
    InCall c(*this, "Stop");
    stopped.store(true);
    ++stop_calls;
    std::lock_guard<std::mutex> lock(mutex_);
    velocity_.setZero();
  }
  Eigen::Vector3d LastCommand() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return velocity_;
  }

  std::vector<std::string> Log() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return log_;
  }

  std::atomic<int> in_call{0}, max_in_call{0}, stop_calls{0};
  std::atomic<bool> stopped{false};
  Gate read_gate, command_gate;

 private:
  struct InCall {
    InCall(ProbeDriver& d, std::string what) : d(d) {
      const int n = ++d.in_call;
      int m = d.max_in_call.load();
      while (n > m && !d.max_in_call.compare_exchange_weak(m, n)) {
      }
      std::lock_guard<std::mutex> lock(d.mutex_);
      d.log_.push_back(std::move(what));
    }
    ~InCall() {
      std::this_thread::yield();  // (widens the window another call would overlap in)
      --d.in_call;
    }
    ProbeDriver& d;
  };

  mutable std::mutex mutex_;
  std::vector<std::string> log_;
  Eigen::Vector3d velocity_ = Eigen::Vector3d::Zero();
  std::atomic<bool>* destroyed_;
};

// until the thread holds n requests queued (bounded)
bool AwaitQueued(const TimedArm& arm, int n) {
  const Clock::time_point end = Clock::now() + std::chrono::seconds(20);
  while (arm.queued() < n)
    if (Clock::now() > end) return false;
    else std::this_thread::yield();
  return true;
}

// Calls from four threads at once, commands and reads mixed: the driver never has two
// calls inside it, and each thread's commands reach it in that thread's order.
TEST(TimedArm, NoTwoDriverCallsOverlap) {
  ProbeDriver driver;
  TimedArm arm(driver, 30);
  constexpr int kThreads = 4, kCalls = 150;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&arm, t] {
      for (int k = 0; k < kCalls; ++k) {
        arm.SetTipVelocity(Eigen::Vector3d(1000 * t + k, 0, 0));
        arm.TipPosition();
        if (k % 3 == 0) arm.Joints();
        if (k % 5 == 0) arm.Wait(0.001);
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(driver.max_in_call.load(), 1) << "two driver calls overlapped";
  std::vector<int> last(kThreads, -1);
  int commands = 0;
  for (const std::string& call : driver.Log()) {
    if (call.rfind("SetTipVelocity ", 0) != 0) continue;
    const int v = static_cast<int>(std::stod(call.substr(15)));
    ASSERT_GT(v % 1000, last[v / 1000]) << "thread " << v / 1000 << "'s commands out of order";
    last[v / 1000] = v % 1000;
    ++commands;
  }
  EXPECT_EQ(commands, kThreads * kCalls);
  EXPECT_EQ(driver.Log().size(), size_t(kThreads * (2 * kCalls + 50 + 30)));
}

// A read in flight (held), then a command and a read queued, then Stop from another
// thread: the driver sees the read end, the stop, the queued read; the queued command is
// dropped (its caller gets "stopped") and never reaches the driver.
TEST(TimedArm, StopWhileAReadIsInFlightIsServedBeforeTheQueue) {
  ProbeDriver driver;
  TimedArm arm(driver, 30);
  driver.read_gate.Close();
  std::thread reader([&] { arm.TipPosition(); });
  ASSERT_TRUE(driver.read_gate.AwaitCaller());
  std::string command_error;
  std::thread commander([&] {
    try {
      arm.SetTipVelocity(Eigen::Vector3d(7, 0, 0));
    } catch (const ArmError& e) {
      command_error = e.what();
    }
  });
  ASSERT_TRUE(AwaitQueued(arm, 1));
  Eigen::Vector3d stick = Eigen::Vector3d::Zero();
  std::thread second_reader([&] { stick = arm.StickDirection(); });
  ASSERT_TRUE(AwaitQueued(arm, 2));
  std::thread stopper([&] { arm.Stop(); });
  // (the stop is requested once the stopper runs; the read still holds the driver)
  while (driver.stop_calls.load() == 0 && arm.queued() == 2 && !arm.StopProblem().size())
    std::this_thread::yield();
  EXPECT_EQ(driver.stop_calls.load(), 0) << "the stop reached the driver while the read was inside it";
  driver.read_gate.Open();
  for (std::thread* t : {&reader, &commander, &second_reader, &stopper}) t->join();
  const std::vector<std::string> expected = {"TipPosition", "Stop", "StickDirection"};
  EXPECT_EQ(driver.Log(), expected);
  EXPECT_NE(command_error.find("stopped"), std::string::npos) << command_error;
  EXPECT_EQ(stick, Eigen::Vector3d::UnitZ());
  EXPECT_TRUE(arm.StopReached());
  EXPECT_TRUE(arm.LastCommand().isZero());
  EXPECT_EQ(driver.max_in_call.load(), 1);
  // later commands are refused without reaching the driver; reads are served
  EXPECT_THROW(arm.SetTipVelocity(Eigen::Vector3d(8, 0, 0)), ArmError);
  EXPECT_NO_THROW(arm.TipPosition());
  EXPECT_EQ(driver.Log().size(), 4u);
}

// A command that never returns (a driver that stopped answering), on a driver the thread
// owns: the caller gets an error after the timeout; Stop() returns, the stop reported as
// not reaching the driver, naming the hung call; later calls are refused at once; the
// arm is destroyed without waiting for the hung call; released, the thread ends.
TEST(TimedArm, HungCommandTimesOutAndTheStopIsReportedUndeliverable) {
  std::atomic<bool> destroyed{false};
  auto owned = std::make_unique<ProbeDriver>(&destroyed);
  ProbeDriver& driver = *owned;
  auto arm = std::make_unique<TimedArm>(std::move(owned), 0.2);
  driver.command_gate.Close();
  std::string error;
  try {
    arm->SetTipVelocity(Eigen::Vector3d(1, 0, 0));
  } catch (const ArmError& e) {
    error = e.what();
  }
  EXPECT_NE(error.find("probe: the driver's SetTipVelocity did not return within 0.200 s"), std::string::npos)
      << error;
  EXPECT_NE(error.find("hardware E-stop"), std::string::npos) << error;
  const Clock::time_point t0 = Clock::now();
  arm->Stop();
  const double stop_s = std::chrono::duration<double>(Clock::now() - t0).count();
  std::printf("hung command: Stop() returned after %.3f s (timeout 0.2 s)\n", stop_s);
  EXPECT_LT(stop_s, 5.0);  // (it returns; bounded by the timeout, generous for a loaded machine)
  EXPECT_FALSE(arm->StopReached());
  EXPECT_EQ(driver.stop_calls.load(), 0) << "a stop reached the driver beside the hung call";
  const std::string problem = arm->StopProblem();
  EXPECT_NE(problem.find("the stop has not reached the driver: its driver thread is inside SetTipVelocity"),
            std::string::npos)
      << problem;
  std::string refused;
  try {
    arm->TipPosition();
  } catch (const ArmError& e) {
    refused = e.what();
  }
  EXPECT_NE(refused.find("TipPosition refused"), std::string::npos) << refused;
  EXPECT_EQ(driver.max_in_call.load(), 1);
  arm.reset();  // (returns: the hung thread is left to its call)
  EXPECT_FALSE(destroyed.load());
  driver.command_gate.Open();  // the call returns; the thread ends and destroys the driver
  const Clock::time_point end = Clock::now() + std::chrono::seconds(20);
  while (!destroyed.load() && Clock::now() < end) std::this_thread::yield();
  EXPECT_TRUE(destroyed.load());
}

// Over a public arm (its Stop thread-safe): a read that hangs times out, and the stop the
// thread cannot serve goes to the arm's own Stop.
TEST(TimedArm, OverAPublicArmTheStopGoesToTheArmWhenTheThreadHangs) {
  ProbeDriver driver;
  {
    TimedArm arm(driver, 0.2);
    driver.read_gate.Close();
    EXPECT_THROW(arm.TipPosition(), ArmError);
    arm.Stop();
    EXPECT_EQ(driver.stop_calls.load(), 1);
    EXPECT_TRUE(arm.StopReached());
    EXPECT_TRUE(arm.StopProblem().empty()) << arm.StopProblem();
  }
  driver.read_gate.Open();  // the hung read returns; the thread serves the pending stop, then ends
  const Clock::time_point end = Clock::now() + std::chrono::seconds(20);
  while ((driver.stop_calls.load() < 2 || driver.in_call.load() != 0) && Clock::now() < end)
    std::this_thread::yield();
  EXPECT_EQ(driver.stop_calls.load(), 2);  // (the arm's own Stop beside the hung read: a public arm allows it)
}

}  // namespace
}  // namespace softservo::rig

#include "tools/test_seams.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <mutex>
#include <cstdlib>
#include <string>
#include <thread>

namespace softservo::test_seams {

void CrashRunIfRequested(const std::filesystem::path& run_out) {
  if (const char* crash = std::getenv("SOFTSERVO_TEST_CRASH_RUN");
      crash && *crash && run_out.lexically_normal().filename() == crash)
    std::abort();
}

namespace {

struct RigFault {
  std::string kind;
  int frame = -1;
};

RigFault RigFaultRequested() {
  RigFault f;
  const char* spec = std::getenv("SOFTSERVO_TEST_RIG_FAULT");
  if (!spec || !*spec) return f;
  const std::string s(spec);
  const size_t at = s.find('@');
  if (at == std::string::npos) return f;
  f.kind = s.substr(0, at);
  f.frame = std::atoi(s.c_str() + at + 1);
  return f;
}

std::atomic<bool> g_hang{false};  // hang@N: set after frame N

// An arm whose driver fails from the Nth command on (driver), or whose position read
// never returns once g_hang is set (hang); its stop path stays the arm's own.
class FailingArm final : public Arm {
 public:
  FailingArm(std::unique_ptr<Arm> arm, int from) : arm_(std::move(arm)), from_(from) {}
  std::string Name() const override { return arm_->Name(); }
  void SetTipVelocity(const Eigen::Vector3d& v) override {
    Command();
    arm_->SetTipVelocity(v);
  }
  void SetTipTwist(const Eigen::Vector3d& v, const Eigen::Vector3d& w) override {
    Command();
    arm_->SetTipTwist(v, w);
  }
  void Wait(double dt) override { arm_->Wait(dt); }
  bool RealTime() const override { return arm_->RealTime(); }
  Eigen::Vector3d TipPosition() override {
    HangIfAsked();
    return arm_->TipPosition();
  }
  Eigen::Isometry3d TipPose() override {
    HangIfAsked();
    return arm_->TipPose();
  }
  Eigen::Vector3d StickDirection() override { return arm_->StickDirection(); }
  ArmJoints Joints() override { return arm_->Joints(); }
  void Stop() noexcept override { arm_->Stop(); }
  Eigen::Vector3d LastCommand() const override { return arm_->LastCommand(); }

 private:
  void Command() {
    if (from_ >= 0 && ++commands_ > from_) throw ArmError("test seam: the arm's driver lost its link");
  }
  static void HangIfAsked() {
    if (!g_hang.load()) return;
    // as a driver whose read never answers
    std::mutex m;
    std::condition_variable never;
    std::unique_lock<std::mutex> lock(m);
    never.wait(lock, [] { return false; });
  }

  std::unique_ptr<Arm> arm_;
  int from_, commands_ = 0;
};

}  // namespace

std::string RigTestFaultSpec() {
  const char* spec = std::getenv("SOFTSERVO_TEST_RIG_FAULT");
  return spec ? spec : "";
}

std::unique_ptr<Arm> WrapSimulatedArmForTestFault(std::unique_ptr<Arm> arm) {
  const RigFault f = RigFaultRequested();
  if (f.kind != "driver" && f.kind != "hang") return arm;
  return std::make_unique<FailingArm>(std::move(arm), f.kind == "driver" ? f.frame : -1);
}

void RigFrameTestFault(int frames_done, double frame_dt) {  // (a frame: a step)
  const RigFault f = RigFaultRequested();
  if (f.kind == "slow" && frames_done >= f.frame)
    std::this_thread::sleep_for(std::chrono::duration<double>(2 * frame_dt));
  if (f.frame != frames_done) return;
  if (f.kind == "stall") std::this_thread::sleep_for(std::chrono::seconds(4));
  if (f.kind == "hang") g_hang.store(true);
  // (to the process, as from outside: the watcher thread takes it)
  if (f.kind == "sigint") kill(getpid(), SIGINT);
  if (f.kind == "sigterm") kill(getpid(), SIGTERM);
  if (f.kind == "sighup") kill(getpid(), SIGHUP);
  if (f.kind == "sigtstp") kill(getpid(), SIGTSTP);
}

}  // namespace softservo::test_seams

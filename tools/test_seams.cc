#include "tools/test_seams.h"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <mutex>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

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

namespace {

// $SOFTSERVO_TEST_JOG's moves, read once per jog.
struct JogMove {
  Eigen::Vector3d move = Eigen::Vector3d::Zero();   // [m] base frame
  Eigen::Vector3d turn = Eigen::Vector3d::Zero();   // [rad] rotation vector, base frame
  Eigen::Vector3d about = Eigen::Vector3d::Zero();  // [m] in the start pose's frame
};

std::vector<JogMove> ReadJogMoves(const std::string& path) {
  std::ifstream in(path);
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const std::exception& e) {
    throw ArmError("$SOFTSERVO_TEST_JOG=" + path + ": " + e.what());
  }
  if (!doc.is_object() || !doc.contains("moves") || !doc["moves"].is_array())
    throw ArmError("$SOFTSERVO_TEST_JOG=" + path + ": expected {\"moves\": [...]}");
  std::vector<JogMove> moves;
  for (const nlohmann::json& m : doc["moves"]) {
    auto vec = [&](const char* key, double scale) {
      Eigen::Vector3d v = Eigen::Vector3d::Zero();
      if (!m.contains(key)) return v;
      if (!m[key].is_array() || m[key].size() != 3)
        throw ArmError("$SOFTSERVO_TEST_JOG=" + path + ": " + key + ": expected [x, y, z], got " + m[key].dump());
      for (int c = 0; c < 3; ++c) v[c] = scale * m[key][c].get<double>();
      return v;
    };
    moves.push_back({vec("move_mm", 1e-3), vec("turn_deg", M_PI / 180), vec("about_mm", 1e-3)});
  }
  return moves;
}

// A simulated arm the tests jog: to the command it reads poses only (as ArmMount::read_only
// makes an arm), while Jog drives the arm inside with its own velocity commands.
class JoggedArm final : public Arm {
 public:
  explicit JoggedArm(std::unique_ptr<Arm> arm) : arm_(std::move(arm)), start_(arm_->TipPose()) {}
  std::string Name() const override { return arm_->Name(); }
  void SetTipVelocity(const Eigen::Vector3d&) override { Refuse(); }
  void SetTipTwist(const Eigen::Vector3d&, const Eigen::Vector3d&) override { Refuse(); }
  void Wait(double) override {}
  bool RealTime() const override { return arm_->RealTime(); }
  Eigen::Vector3d TipPosition() override { return arm_->TipPosition(); }
  Eigen::Isometry3d TipPose() override { return arm_->TipPose(); }
  Eigen::Vector3d StickDirection() override { return arm_->StickDirection(); }
  ArmJoints Joints() override { return arm_->Joints(); }
  void Stop() noexcept override { arm_->Stop(); }
  Eigen::Vector3d LastCommand() const override { return arm_->LastCommand(); }

  // To X0 turned about `about` and moved: proportional steps of the pose's error (speed
  // and turn rate capped), until within the tolerance, then zero velocity.
  void Jog(const JogMove& m) {
    Eigen::Isometry3d target = start_;
    const double angle = m.turn.norm();
    const Eigen::Matrix3d R = angle > 0 ? Eigen::AngleAxisd(angle, m.turn / angle).toRotationMatrix()
                                        : Eigen::Matrix3d::Identity();
    const Eigen::Vector3d pivot = start_ * m.about;
    target.linear() = R * start_.linear();
    target.translation() = pivot + m.move - target.linear() * m.about;
    const bool wall = arm_->RealTime();
    const double dt = wall ? 0.02 : 0.01, gain = wall ? 4.0 : 20.0;
    const double tolerance = wall ? 2e-5 : 1e-10;  // [m, rad]
    const double steps = wall ? 60 / dt : 1e5;
    for (int k = 0; k < steps; ++k) {
      const Eigen::Isometry3d X = arm_->TipPose();
      const Eigen::Vector3d e_p = target.translation() - X.translation();
      const Eigen::AngleAxisd e_r(target.linear() * X.linear().transpose());
      if (e_p.norm() < tolerance && e_r.angle() < tolerance) {
        arm_->SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
        return;
      }
      Eigen::Vector3d v = gain * e_p, w = gain * e_r.angle() * e_r.axis();
      if (v.norm() > 0.1) v *= 0.1 / v.norm();  // [m/s]
      if (w.norm() > 0.5) w *= 0.5 / w.norm();  // [rad/s]
      arm_->SetTipTwist(v, w);
      arm_->Wait(dt);
    }
    arm_->SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
    throw ArmError("$SOFTSERVO_TEST_JOG: the jog's pose was not reached");
  }

 private:
  [[noreturn]] void Refuse() const {
    throw ArmError(arm_->Name() + ": made to read poses only (ArmMount::read_only): not moved");
  }
  std::unique_ptr<Arm> arm_;
  Eigen::Isometry3d start_;
};

}  // namespace

std::string TestJogSpec() {
  const char* spec = std::getenv("SOFTSERVO_TEST_JOG");
  return spec ? spec : "";
}

std::unique_ptr<Arm> WrapSimulatedArmForTestJog(std::unique_ptr<Arm> arm) {
  return std::make_unique<JoggedArm>(std::move(arm));
}

void JogBeforePose(Arm& arm, int pose_index) {
  auto* jogged = dynamic_cast<JoggedArm*>(&arm);
  if (!jogged || TestJogSpec().empty()) return;
  const std::vector<JogMove> moves = ReadJogMoves(TestJogSpec());
  if (pose_index >= 0 && pose_index < static_cast<int>(moves.size())) jogged->Jog(moves[pose_index]);
}

}  // namespace softservo::test_seams

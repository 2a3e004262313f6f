#include "sim/virtual_lab.h"

#include <stdexcept>

namespace softservo::sim {
namespace {

// The lab's camera: the truth rendered at the world's tool with the arm's stick.
class VirtualFrames final : public FrameSource {
 public:
  VirtualFrames(const SimWorld& world, SimCamera& camera, Arm& arm) : world_(world), camera_(camera), arm_(arm) {}
  std::string Name() const override { return "virtual"; }
  CameraIntrinsics Intrinsics() const override { return camera_.camera().intrinsics(); }
  bool Paced() const override { return false; }
  GrabStatus Grab(RgbdFrame& frame, double /*timeout_s*/, std::string* /*why*/) override {
    const MsmState& s = world_.truth_state();
    frame = camera_.Capture(s.x, world_.ToolTip(), s.t, arm_.StickDirection());
    return GrabStatus::kOk;
  }

 private:
  const SimWorld& world_;
  SimCamera& camera_;
  Arm& arm_;
};

// The lab's force sensor: the truth's tool force (tared at rest).
class VirtualForce final : public ForceSource {
 public:
  explicit VirtualForce(const SimWorld& world) : world_(world) {}
  std::string Name() const override { return "virtual"; }
  ForceReading Latest() override {
    ForceReading r;
    r.valid = true;
    r.force_n = world_.ToolForce();
    r.count = ++count_;
    return r;
  }
  bool Bias(std::string*) override { return true; }  // the world's sensor is tared at rest

 private:
  const SimWorld& world_;
  int64_t count_ = 0;
};

}  // namespace

VirtualLab::VirtualLab(const Scenario& s, SettledTruth truth, int threads) : truth_(std::move(truth)) {
  world_ = std::make_unique<SimWorld>(*truth_.model, truth_.state, truth_.feature, OracleMap{}, s.robot, s.force_sensor,
                                      s.seed);
  if (s.truth_integrator == TruthIntegrator::kImplicit)
    world_->SetImplicitTruth({.substeps = s.truth_implicit_substeps, .tolerance = s.truth_implicit_tolerance});
  std::unique_ptr<SimCamera> camera = MakeSimCamera(s, truth_, truth_.mesh);
  camera_ = camera.get();
  world_->SetCamera(std::move(camera));
  world_->SetThreads(threads);
}

std::unique_ptr<FrameSource> VirtualLab::MakeFrames(Arm& arm) {
  return std::make_unique<VirtualFrames>(*world_, *camera_, arm);
}

std::unique_ptr<ForceSource> VirtualLab::MakeForce() const { return std::make_unique<VirtualForce>(*world_); }

}  // namespace softservo::sim

#include "sim/virtual_lab.h"

#include <limits>
#include <random>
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

// The lab's camera for still views: rendered at the arm's tip pose, an overlay drawn
// before the sensor model (steps 1-4 of sim/virtual_camera.h with the scenario's noise).
class ViewFrames final : public FrameSource {
 public:
  ViewFrames(const SimWorld& world, SimCamera& camera, Arm& arm, VirtualLab::IdealOverlay overlay, uint64_t seed)
      : world_(world), camera_(camera), arm_(arm), overlay_(std::move(overlay)), sensor_(camera.camera().noise()),
        rng_(seed) {}
  std::string Name() const override { return "virtual"; }
  CameraIntrinsics Intrinsics() const override { return camera_.camera().intrinsics(); }
  bool Paced() const override { return false; }
  GrabStatus Grab(RgbdFrame& frame, double /*timeout_s*/, std::string* /*why*/) override {
    const Eigen::Isometry3d X_be = arm_.TipPose();
    // (before any time: no scripted fault window is active)
    camera_.Capture(world_.truth_state().x, X_be.translation(), -std::numeric_limits<double>::infinity(),
                    arm_.StickDirection());
    ideal_ = camera_.camera().ideal_frame();
    if (overlay_) overlay_(ideal_, X_be);
    sensor_.Apply(ideal_, camera_.camera().view_cosine(), rng_(), frame);
    frame.index = grabs_++;
    frame.stamp_s = 0;
    return GrabStatus::kOk;
  }

 private:
  const SimWorld& world_;
  SimCamera& camera_;
  Arm& arm_;
  VirtualLab::IdealOverlay overlay_;
  SensorModel sensor_;  // (drops and latency are the camera's delivery, not applied here)
  std::mt19937_64 rng_;
  RgbdFrame ideal_;
  int64_t grabs_ = 0;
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

std::unique_ptr<FrameSource> VirtualLab::MakeViewFrames(Arm& arm, IdealOverlay overlay, uint64_t seed) {
  return std::make_unique<ViewFrames>(*world_, *camera_, arm, std::move(overlay), seed);
}

}  // namespace softservo::sim

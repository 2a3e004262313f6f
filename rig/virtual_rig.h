// `--camera virtual`: the rig's frame and force sources on the simulated world (sim/), so
// that the whole rig code path closes a loop here. The world's tool follows the arm's
// MEASURED tip (SimWorld::MoveTool with the displacement the arm really made), the
// virtual camera renders the truth there with the arm's stick (SimCamera::Capture, the
// scenario's sensor model, latency, drops and scripted faults), and the virtual force
// sensor reads the truth's tool force. Perception, correction, model and controller are
// the loop's, as in `softservo run`.
#pragma once

#include <memory>

#include "rig/arm.h"
#include "rig/force_source.h"
#include "rig/frame_source.h"
#include "rig/rig_backend.h"
#include "sim/camera_world.h"
#include "sim/world.h"

namespace softservo::rig {

class VirtualFrames final : public FrameSource {
 public:
  VirtualFrames(sim::SimWorld& world, sim::SimCamera& camera, Arm& arm) : world_(world), camera_(camera), arm_(arm) {}
  std::string Name() const override { return "virtual"; }
  CameraIntrinsics Intrinsics() const override { return camera_.camera().intrinsics(); }
  bool Paced() const override { return false; }
  GrabStatus Grab(RgbdFrame& frame, double timeout_s, std::string* why) override;

 private:
  sim::SimWorld& world_;
  sim::SimCamera& camera_;
  Arm& arm_;
};

class VirtualForce final : public ForceSource {
 public:
  explicit VirtualForce(const sim::SimWorld& world) : world_(world) {}
  std::string Name() const override { return "virtual"; }
  ForceReading Latest() override;
  bool Bias(std::string*) override { return true; }  // the world's sensor is tared at rest

 private:
  const sim::SimWorld& world_;
  int64_t count_ = 0;
};

// The hooks of a RigBackend on the world: the truth advances with the arm's measured
// displacement, and records carry the truth's feature.
RigHooks VirtualRigHooks(sim::SimWorld& world, sim::SimCamera& camera);

// The world's camera, or std::runtime_error if it has none (oracle sensing).
sim::SimCamera& WorldSimCamera(sim::SimWorld& world);

}  // namespace softservo::rig

// The virtual lab: the simulated object, with its camera and force sensor, behind the
// device interfaces a rig uses (core/devices/), for `softservo rig --camera virtual`.
// The lab owns the settled truth (sim/experiment.h's SettledTruth) and the world that
// advances it; the rig's task setup never sees either: it gets frames, forces and a
// hook to call after each of the arm's moves.
//
// The world's tool follows the arm's MEASURED tip (SimWorld::MoveTool with the
// displacement the arm really made); the virtual camera renders the truth there with the
// arm's stick (SimCamera::Capture: the scenario's sensor model, latency, drops and
// scripted faults); the force sensor reads the truth's tool force.
#pragma once

#include <functional>
#include <memory>

#include "core/devices/arm.h"
#include "core/devices/force_source.h"
#include "core/devices/frame_source.h"
#include "sim/camera_world.h"
#include "sim/experiment.h"
#include "sim/world.h"

namespace softservo::sim {

class VirtualLab {
 public:
  // The lab of scenario s on its settled truth: the world (the robot's and the force
  // sensor's settings, the truth's integrator) and the camera at the scenario's true
  // pose. `threads`: the truth's advance.
  VirtualLab(const Scenario& s, SettledTruth truth, int threads);
  VirtualLab(const VirtualLab&) = delete;
  VirtualLab& operator=(const VirtualLab&) = delete;

  // Where the simulated arm's tip starts: the truth's manipulated node, settled [m].
  Eigen::Vector3d ToolTip() const { return world_->ToolTip(); }
  // The stick's direction the scene is drawn with (tip -> robot), table frame.
  Eigen::Vector3d StickDirection() const { return camera_->stick_direction(); }
  CameraIntrinsics Intrinsics() const { return camera_->camera().intrinsics(); }
  // The camera pose a perception of this lab uses without a calibration file: the true
  // pose times the scenario's calibration error (control frame).
  Eigen::Isometry3d CameraPoseUsed() const { return camera_->sensing().X_bc_est(); }

  // The lab's camera, rendering at the arm's stick, and its force sensor.
  std::unique_ptr<FrameSource> MakeFrames(Arm& arm);
  std::unique_ptr<ForceSource> MakeForce() const;
  // The lab's camera for a calibration's still views (`calibrate --capture`): the truth
  // as the lab holds it (nothing is moved: the tool need not touch the object), the stick
  // at the arm's measured tip pose X_be (Arm::TipPose), `overlay` drawn into the
  // noise-free image before the scenario's image noise (the tag the tool carries), each
  // grab's noise seeded by one draw of a generator seeded with `seed`; the scenario's
  // scripted faults, drops and latency off (still views, not a stream).
  using IdealOverlay = std::function<void(RgbdFrame& ideal, const Eigen::Isometry3d& X_be)>;
  std::unique_ptr<FrameSource> MakeViewFrames(Arm& arm, IdealOverlay overlay, uint64_t seed);
  // The camera's true pose in the table frame (the world's).
  const Eigen::Isometry3d& CameraPoseTrue() const { return camera_->camera().pose(); }
  // After the arm moved by delta [m] over dt [s]: the truth follows.
  void Moved(const Eigen::Vector3d& delta, double dt) { world_->MoveTool(delta, dt); }
  // Where the marker really is, as a perfect perception would see it (control frame).
  Eigen::Vector3d TruthFeature() const { return camera_->TruthFeature(world_->truth_state().x); }

  const SettledTruth& truth() const { return truth_; }
  const SimWorld& world() const { return *world_; }

 private:
  SettledTruth truth_;
  std::unique_ptr<SimWorld> world_;
  SimCamera* camera_ = nullptr;  // owned by world_
};

}  // namespace softservo::sim

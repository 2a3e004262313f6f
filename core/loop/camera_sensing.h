// Camera sensing, shared by the simulated world and the rig (IV-B): one RGB-D frame ->
// the loop's Observation, and the loop's correction hook that matches the coarse model
// to the object's cloud.
//
// Frames. b: the robot base (= the world/table frame of the scenario); c: the camera.
// Perception works in c. The pose of the camera the software believes in, X_bc_est
// (eye-to-hand calibration, possibly wrong), maps everything it measures into the
// control frame: p_control = X_bc_est * p_c. The robot executes velocities in b, so
// with a calibration error E (X_bc_est = X_bc E) the loop sees the feature respond to a
// command through the rotation of X_bc_est X_bc^-1 — the effect of a bad calibration on
// a real rig. The coarse model starts where its geometry puts it (frame b, fixed nodes
// included) and the correction pulls its free surface onto the cloud as measured, so a
// calibration error also shows as model-to-cloud drift — as on a rig whose model was
// built in the base frame.
//
// A stale frame (same index as the previous one: dropped or repeated), an invalid
// perception (no plane, no object, no depth) or a size mismatch gives valid = false with
// the reason: the loop then holds the robot still. A frame whose only failure is the
// marker (hidden, lost, jumped: perception.h stage 6's rules) is valid with
// feature_seen = false, the marker's reason in invalid_reason and the object's cloud:
// the loop carries the feature on the coarse model (LoopConfig::FeatureModel).
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/correction/correction.h"
#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/perception/perception.h"
#include "core/perception/rgbd.h"

namespace softservo {

class CameraSensing {
 public:
  // X_bc_est: the camera's pose in the control frame as calibrated. config's crop box
  // (crop_min_m, crop_max_m) is taken in the control frame (its pose fields are set
  // from X_bc_est); stick_radius [m]: the stick's, for its removal.
  CameraSensing(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_bc_est, PerceptionConfig config,
                double stick_radius = 0.004);

  // `tool_tip_b`, `stick_direction_b`: the stick from the robot's kinematics (control
  // frame), used to remove it from the cloud. `clock` (may be empty) times the stages.
  Observation Observe(const RgbdFrame& frame, const Eigen::Vector3d& tool_tip_b, const Eigen::Vector3d& stick_direction_b,
                      const PerceptionClock& clock = {});

  const PerceptionResult& last() const { return last_; }
  const Eigen::Isometry3d& X_bc_est() const { return X_bc_est_; }

 private:
  Perception perception_;
  Eigen::Isometry3d X_bc_est_;
  double stick_radius_;
  int64_t last_index_ = -1;
  PerceptionResult last_;
};

// The hook for CoarseSetup::correspond: visible surface of the model at x (from the
// calibrated camera pose), rigid ICP onto obs.cloud, two-way correspondences -> the
// observation's observed_nodes and targets. The hook keeps its own copy of the mesh; its
// nearest-neighbour queries run on the loop's threads (CorrectionParams::threads; the
// same bits whatever the count).
std::function<bool(const Eigen::Matrix3Xd&, Observation&, int, std::string*)> MakeCameraCorrection(
    TetMesh mesh, const Eigen::Isometry3d& X_bc_est, const CameraIntrinsics& intrinsics,
    const CorrectionParams& params);

}  // namespace softservo

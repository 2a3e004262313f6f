#include "core/loop/camera_sensing.h"

#include <utility>

namespace softservo {

namespace {
// the crop box is in the control frame: the camera's pose in it is X_bc_est
PerceptionConfig CropInControlFrame(PerceptionConfig config, const Eigen::Isometry3d& X_bc_est) {
  config.crop_R_box_cam = X_bc_est.linear();
  config.crop_t_box_cam = X_bc_est.translation();
  return config;
}
}  // namespace

CameraSensing::CameraSensing(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_bc_est,
                             PerceptionConfig config, double stick_radius)
    : perception_(intrinsics, CropInControlFrame(std::move(config), X_bc_est)),
      X_bc_est_(X_bc_est),
      stick_radius_(stick_radius) {}

Observation CameraSensing::Observe(const RgbdFrame& frame, const Eigen::Vector3d& tool_tip_b,
                                   const Eigen::Vector3d& stick_direction_b, const PerceptionClock& clock) {
  Observation obs;
  obs.stamp_s = frame.stamp_s;
  // a frame seen before carries no new information: never act on it
  if (frame.index >= 0 && frame.index == last_index_) {
    obs.invalid_reason = "stale frame (index " + std::to_string(frame.index) + " repeated)";
    return obs;
  }
  last_index_ = frame.index;
  // the stick in the camera frame, through the calibrated pose
  StickHint stick;
  if (tool_tip_b.allFinite() && stick_direction_b.norm() > 0) {
    const Eigen::Isometry3d X_cb = X_bc_est_.inverse();
    stick.valid = true;
    stick.tip_cam = X_cb * tool_tip_b;
    stick.direction_cam = (X_cb.linear() * stick_direction_b).normalized();
    stick.radius = stick_radius_;
  }
  last_ = perception_.Process(frame, stick, clock);
  // the table and the object seen, the marker not (hidden, lost, jumped): the cloud is
  // still good for the correction; the loop carries the feature on the model
  const bool only_marker_missing = !last_.valid && last_.object_found && !last_.marker_found;
  if (!last_.valid && !only_marker_missing) {
    obs.invalid_reason = last_.reason.empty() ? "perception failed" : last_.reason;
    return obs;
  }
  obs.valid = true;
  obs.feature_seen = last_.marker_found;
  obs.marker_area_px = last_.marker_area_px;
  obs.marker_expected_area_px = last_.marker_expected_area_px;
  if (obs.feature_seen) obs.feature = X_bc_est_ * last_.marker_cam;
  else obs.invalid_reason = last_.marker_reason.empty() ? "marker not found" : last_.marker_reason;
  obs.cloud = X_bc_est_ * last_.object_cam;  // (3 x n), applied column-wise
  return obs;
}

std::function<bool(const Eigen::Matrix3Xd&, Observation&, int, std::string*)> MakeCameraCorrection(
    TetMesh mesh, const Eigen::Isometry3d& X_bc_est, const CameraIntrinsics& intrinsics,
    const CorrectionParams& params) {
  auto workspace = std::make_shared<CorrectionWorkspace>();
  auto shared_mesh = std::make_shared<const TetMesh>(std::move(mesh));
  return [shared_mesh, X_bc_est, intrinsics, params, workspace](const Eigen::Matrix3Xd& x, Observation& obs,
                                                               int threads, std::string* why) {
    CorrectionParams p = params;
    p.threads = threads;
    CorrectionTargets t = ComputeCorrectionTargets(*shared_mesh, x, obs.cloud, X_bc_est, intrinsics, p, *workspace);
    if (!t.ok) {
      if (why) *why = t.reason;
      return false;
    }
    obs.observed_nodes = std::move(t.nodes);
    obs.targets = std::move(t.targets);
    return true;
  };
}

}  // namespace softservo

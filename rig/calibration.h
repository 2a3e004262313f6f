// Eye-to-hand calibration (docs/commands.md#calibrate): a camera fixed in the robot's base frame b
// sees an AprilTag (tag36h11) carried by the tool; from N views (the tool's pose X_be
// from the robot's kinematics, the tag's pose X_ct from the image) it finds the camera's
// pose X_bc in the base frame.
//
// Frames: b robot base (the scenario's world/table frame), e end effector (tool), c
// camera (OpenCV: x right, y down, z forward), t tag (ViSP's: origin at its centre, x right
// and y up on the printed face, z out of it). Each view gives X_bc X_ct,i = X_be,i X_et with
// X_et constant: X_eb,i X_bc X_ct,i = X_et. ViSP's eye-in-hand solver (AX = XB) takes
// rMe_i and cMo_i and returns eMc; for eye-to-hand it is given eMr_i = X_be,i^-1 in
// place of rMe_i and returns rMc = X_bc.
//
// Residuals: X_et,i = X_be,i^-1 X_bc X_ct,i should be one pose; their spread about the
// mean (RMS translation [mm], RMS rotation [deg]) is the calibration's residual, the
// number a real rig has (it has no truth to compare with).
//
// ViSP only in calibration.cc; this header needs Eigen and std only.
#pragma once

#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "core/perception/rgbd.h"

namespace softservo::rig {

struct TagSpec {
  int id = 0;                // tag36h11 id
  double size_m = 0.12;      // [m] side of the black square (ViSP's tag size)
};

struct TagDetection {
  bool found = false;
  std::string reason;        // why not (when !found)
  Eigen::Isometry3d X_ct = Eigen::Isometry3d::Identity();  // the tag's pose in the camera frame
  int tags_seen = 0;         // tags of any id in the image
};

// Detects tag `spec.id` in the colour image of `frame` (vpDetectorAprilTag, tag36h11,
// pose by homography + virtual visual servoing, no lens distortion) and returns its pose.
TagDetection DetectTag(const RgbdFrame& frame, const CameraIntrinsics& intrinsics, const TagSpec& spec);

struct EyeToHandResult {
  bool ok = false;
  std::string reason;        // why not (when !ok)
  Eigen::Isometry3d X_bc = Eigen::Isometry3d::Identity();  // the camera in the base frame
  Eigen::Isometry3d X_et = Eigen::Isometry3d::Identity();  // the tag on the tool (mean over the views)
  int views = 0;
  double residual_translation_mm = 0;  // RMS over the views of |t(X_et,i) - t(X_et)|
  double residual_rotation_deg = 0;    // RMS over the views of the angle of X_et^-1 X_et,i
  double max_residual_translation_mm = 0, max_residual_rotation_deg = 0;
};

// Solves X_bc from views i: the tool pose X_be[i], the tag pose X_ct[i] (same sizes, at
// least 3 views with rotations about two non-parallel axes). ViSP's report on stdout is
// silenced.
EyeToHandResult SolveEyeToHand(const std::vector<Eigen::Isometry3d>& X_be, const std::vector<Eigen::Isometry3d>& X_ct);

// The residuals of a candidate X_bc on views (fills X_et and the residual fields).
void EyeToHandResiduals(const std::vector<Eigen::Isometry3d>& X_be, const std::vector<Eigen::Isometry3d>& X_ct,
                        EyeToHandResult& result);

// Translation [mm] and rotation angle [deg] of the pose A^-1 B.
Eigen::Vector2d PoseDifference(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B);

}  // namespace softservo::rig

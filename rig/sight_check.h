// The rig's first sight (rig/rig_backend.h's RigHooks::first_sight): what the camera
// sees in the first valid frame, through the calibrated camera pose, against what the
// task assumes — before the arm has been sent a command:
//   * the marker within kFeatureToleranceM of the coarse model's feature point at rest
//     (the model stands where the object is, its feature where the marker is);
//   * the table plane perception fitted within kTableTiltToleranceDeg of the table
//     frame's z axis and kTableOffsetToleranceM of its z = 0 (X_b_table and the camera's
//     calibration agree with the table the camera sees; the model's fixed region rests
//     on that plane).
// Beyond either the rig refuses to move (safety stop `sight_check`, exit 4), the message
// naming the distance, the tolerance and what to check.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>

namespace softservo::rig {

inline constexpr double kFeatureToleranceM = 0.010;    // [m] marker to the model's feature
inline constexpr double kTableTiltToleranceDeg = 3.0;  // [deg] the seen table's normal to the table frame's z
inline constexpr double kTableOffsetToleranceM = 0.005;  // [m] the seen table to the table frame's z = 0

struct FirstSight {
  Eigen::Vector3d marker_b = Eigen::Vector3d::Zero();         // [m] the observed feature, control (table) frame
  Eigen::Vector3d model_feature_b = Eigen::Vector3d::Zero();  // [m] the coarse model's feature at rest
  Eigen::Vector4d plane_cam = Eigen::Vector4d::Zero();        // perception's table plane (n, d), camera frame
  Eigen::Isometry3d X_bc = Eigen::Isometry3d::Identity();     // the calibrated camera pose in the table frame
};

struct FirstSightFigures {
  double feature_offset_m = 0;  // [m] |marker - model feature|
  double table_tilt_deg = 0;    // [deg] the seen plane's normal to +z
  double table_offset_m = 0;    // [m] the seen plane's signed distance from the table frame's origin (> 0: above it)
};
FirstSightFigures MeasureFirstSight(const FirstSight& sight);

// "" when both agree within the tolerances, else every disagreement, "; "-separated.
std::string CheckFirstSight(const FirstSight& sight);

}  // namespace softservo::rig

// The two rig calibrations that need the arm and not the camera, as pure functions
// (Eigen only): the table's frame from three points the stick's tip touched, and the
// stick's tip on the flange from a pivot (the tip held on one point under several
// orientations). `softservo calibrate --table-points` / `--pivot` (tools/calibrate_points.cc)
// wire them to files; docs/commands.md#calibrate says how a lab takes the points.
//
// Frames as in calibration.h: b the robot base, e the flange (ViSP's end-effector frame:
// on a Viper 850 with Inria's tool changer it already sits 101.6 mm past the bare flange,
// vpViper850's fMe), tip the stick's tip.
#pragma once

#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace softservo::rig {

// --- X_b_table from three touched points --------------------------------------------
//
// The table frame: origin at the first point (shifted by `first_point_in_table` when the
// first point is not the scenario's origin), x from the first point toward the second (in
// the table plane), z the plane's normal on the side of the base's +z (a Viper 850 stands
// with z up: "up" is away from the floor it stands on), y = z × x. The points are the
// tip's positions in b [m], the table surface itself (a ball tip: its centre minus its
// radius along the normal is the caller's business).
//
// Refused (ok = false, reason says which and by how much):
//   - a side shorter than kTableMinSideM (the tip's ~0.1 mm noise would tilt the normal);
//   - the triangle's smallest angle below kTableMinAngleDeg (near-collinear points: the
//     normal is ill-defined);
//   - the normal within kTableMaxTiltDeg of the base's horizontal plane (no "up" side).
constexpr double kTableMinSideM = 0.02;      // [m] 20 mm
constexpr double kTableMinAngleDeg = 15.0;   // [deg] of the triangle's smallest angle
constexpr double kTableMaxTiltDeg = 60.0;    // [deg] of the normal from the base's z

struct TableFrameResult {
  bool ok = false;
  std::string reason;                                            // why not (when !ok)
  Eigen::Isometry3d X_b_table = Eigen::Isometry3d::Identity();   // the table frame in b
  double smallest_angle_deg = 0;   // of the triangle
  double shortest_side_mm = 0;
  double tilt_deg = 0;             // of the normal from the base's z
};

TableFrameResult TableFrameFromPoints(const Eigen::Vector3d& p1_b, const Eigen::Vector3d& p2_b,
                                      const Eigen::Vector3d& p3_b,
                                      const Eigen::Vector2d& first_point_in_table = Eigen::Vector2d::Zero());

// --- X_e_tip from a pivot ------------------------------------------------------------
//
// Flange poses X_be,i = (R_i, t_i) with the tip on one fixed point p_b: R_i p_e + t_i = p_b
// for all i, i.e. [R_i  -I] [p_e; p_b] = -t_i, stacked (3N x 6) and solved in the least
// squares sense by Eigen's JacobiSVD (the singular values give the conditioning).
//
// Refused:
//   - fewer than kPivotMinPoses poses;
//   - sigma_min / sigma_max of the stacked matrix below kPivotMinSingularRatio: the
//     rotations do not span two axes (all one rotation, or all about one axis, leave p_e
//     along it unobservable). For the five poses {none, ±theta about x, ±theta about y}
//     the ratio is 2 sin(theta/2) / sqrt(8 + 2 cos theta) (A^T A's eigenvalues are
//     N ± the singular values of sum R_i): 0.05 is a ±9 deg spread
//     (tool_calibration_test's Pivot.ConditioningOfASpread checks it);
//   - the RMS residual |R_i p_e + t_i - p_b| above `max_rms_m` (the tip slipped, or the
//     arm's poses are off).
constexpr int kPivotMinPoses = 4;
constexpr double kPivotMinSingularRatio = 0.05;
constexpr double kPivotMaxRmsM = 1e-3;  // [m] default bound of the RMS residual

struct PivotResult {
  bool ok = false;
  std::string reason;                                        // why not (when !ok)
  Eigen::Vector3d p_e = Eigen::Vector3d::Zero();             // [m] the tip in the flange frame
  Eigen::Vector3d p_b = Eigen::Vector3d::Zero();             // [m] the pivot point in b
  Eigen::Isometry3d X_e_tip = Eigen::Isometry3d::Identity(); // translation p_e, no rotation
  int poses = 0;
  double rms_residual_mm = 0, max_residual_mm = 0;
  double singular_ratio = 0;   // sigma_min / sigma_max of [R_i -I]
  double rotation_spread_deg = 0;  // largest angle between any pose's rotation and the first's
};

PivotResult SolvePivot(const std::vector<Eigen::Isometry3d>& X_be, double max_rms_m = kPivotMaxRmsM);

}  // namespace softservo::rig

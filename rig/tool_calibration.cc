#include "rig/tool_calibration.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>

namespace softservo::rig {
namespace {

constexpr double kDeg = 180.0 / M_PI;

std::string Format(const char* fmt, double a, double b = 0, double c = 0) {
  char line[256];
  std::snprintf(line, sizeof line, fmt, a, b, c);
  return line;
}

// The angle [deg] at vertex a of the triangle (a, b, c).
double AngleAt(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d u = b - a, v = c - a;
  return std::atan2(u.cross(v).norm(), u.dot(v)) * kDeg;
}

}  // namespace

TableFrameResult TableFrameFromPoints(const Eigen::Vector3d& p1, const Eigen::Vector3d& p2, const Eigen::Vector3d& p3,
                                      const Eigen::Vector2d& first_point_in_table) {
  TableFrameResult r;
  if (!p1.allFinite() || !p2.allFinite() || !p3.allFinite()) {
    r.reason = "the three points must be finite";
    return r;
  }
  r.shortest_side_mm = 1e3 * std::min({(p2 - p1).norm(), (p3 - p2).norm(), (p1 - p3).norm()});
  r.smallest_angle_deg = std::min({AngleAt(p1, p2, p3), AngleAt(p2, p3, p1), AngleAt(p3, p1, p2)});
  if (r.shortest_side_mm < 1e3 * kTableMinSideM) {
    r.reason = Format("two of the points are %.1f mm apart: expected at least %.0f mm between any two", r.shortest_side_mm,
                      1e3 * kTableMinSideM);
    return r;
  }
  if (r.smallest_angle_deg < kTableMinAngleDeg) {
    r.reason = Format("the points are nearly collinear: the triangle's smallest angle is %.2f deg, expected at least "
                      "%.0f deg (touch three points spread over the table, not along a line)",
                      r.smallest_angle_deg, kTableMinAngleDeg);
    return r;
  }
  // z: the plane's normal on the base's +z side
  Eigen::Vector3d z = (p2 - p1).cross(p3 - p1).normalized();
  if (z.z() < 0) z = -z;
  r.tilt_deg = std::acos(std::clamp(z.z(), -1.0, 1.0)) * kDeg;
  if (r.tilt_deg > kTableMaxTiltDeg) {
    r.reason = Format("the points' plane is tilted %.1f deg from the robot base's horizontal: expected at most %.0f deg "
                      "(the table's normal chooses its up side by the base's +z)",
                      r.tilt_deg, kTableMaxTiltDeg);
    return r;
  }
  const Eigen::Vector3d x = (p2 - p1).normalized();  // in the plane: p2 - p1 is orthogonal to z
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R << x, y, z;
  r.X_b_table.linear() = R;
  // the first point sits at (first_point_in_table, 0) in the table frame
  r.X_b_table.translation() = p1 - R * Eigen::Vector3d(first_point_in_table.x(), first_point_in_table.y(), 0);
  r.ok = true;
  return r;
}

PivotResult SolvePivot(const std::vector<Eigen::Isometry3d>& X_be, double max_rms_m) {
  PivotResult r;
  const int n = static_cast<int>(X_be.size());
  r.poses = n;
  if (n < kPivotMinPoses) {
    r.reason = "needs at least " + std::to_string(kPivotMinPoses) + " flange poses with the tip on one point, got " +
               std::to_string(n);
    return r;
  }
  // [R_i  -I] [p_e; p_b] = -t_i, stacked
  Eigen::MatrixXd A(3 * n, 6);
  Eigen::VectorXd rhs(3 * n);
  for (int i = 0; i < n; ++i) {
    if (!X_be[i].matrix().allFinite()) {
      r.reason = "flange pose " + std::to_string(i) + " is not finite";
      return r;
    }
    A.block<3, 3>(3 * i, 0) = X_be[i].linear();
    A.block<3, 3>(3 * i, 3) = -Eigen::Matrix3d::Identity();
    rhs.segment<3>(3 * i) = -X_be[i].translation();
    r.rotation_spread_deg = std::max(
        r.rotation_spread_deg, Eigen::AngleAxisd(X_be[0].linear().transpose() * X_be[i].linear()).angle() * kDeg);
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd& sigma = svd.singularValues();  // descending
  r.singular_ratio = sigma(5) / sigma(0);
  if (!(r.singular_ratio >= kPivotMinSingularRatio)) {
    r.reason = Format("the flange rotations do not span two axes: sigma_min / sigma_max = %.3g, expected at least %.2g "
                      "(rotations spread %.1f deg at most; tilt the stick about two different axes, ±10 deg or more)",
                      r.singular_ratio, kPivotMinSingularRatio, r.rotation_spread_deg);
    return r;
  }
  const Eigen::VectorXd x = svd.solve(rhs);
  r.p_e = x.head<3>();
  r.p_b = x.tail<3>();
  double sum2 = 0;
  for (int i = 0; i < n; ++i) {
    const double d = (X_be[i] * r.p_e - r.p_b).norm();
    sum2 += d * d;
    r.max_residual_mm = std::max(r.max_residual_mm, 1e3 * d);
  }
  r.rms_residual_mm = 1e3 * std::sqrt(sum2 / n);
  r.X_e_tip = Eigen::Isometry3d::Identity();
  r.X_e_tip.translation() = r.p_e;
  if (!(r.rms_residual_mm <= 1e3 * max_rms_m)) {
    r.reason = Format("the tip did not stay on one point: RMS residual %.3f mm (largest %.3f mm), expected at most "
                      "%.3f mm (the tip slipped, or the poses are not the arm's)",
                      r.rms_residual_mm, r.max_residual_mm, 1e3 * max_rms_m);
    return r;
  }
  r.ok = true;
  return r;
}

}  // namespace softservo::rig

#include "rig/sight_check.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace softservo::rig {

FirstSightFigures MeasureFirstSight(const FirstSight& s) {
  FirstSightFigures f;
  f.feature_offset_m = (s.marker_b - s.model_feature_b).norm();
  // n_c . p_c + d_c = 0 with p_c = R^T (p_b - t): n_b = R n_c, d_b = d_c - n_b . t; the
  // plane is z = -d_b where n_b = +z (perception orients n toward the camera, above the
  // table): -d_b / |n_b| is the plane's signed distance from the origin
  const Eigen::Vector3d n_b = s.X_bc.linear() * s.plane_cam.head<3>();
  const double d_b = s.plane_cam(3) - n_b.dot(s.X_bc.translation());
  f.table_tilt_deg = std::acos(std::clamp(n_b.z() / n_b.norm(), -1.0, 1.0)) * 180.0 / M_PI;
  f.table_offset_m = -d_b / n_b.norm();
  return f;
}

std::string CheckFirstSight(const FirstSight& s) {
  const FirstSightFigures f = MeasureFirstSight(s);
  std::string out;
  char buf[480];
  if (!(f.feature_offset_m <= kFeatureToleranceM)) {
    std::snprintf(buf, sizeof buf,
                  "the marker seen at (%.1f, %.1f, %.1f) mm is %.1f mm from the coarse model's feature point (%.1f, "
                  "%.1f, %.1f) mm (at most %.0f mm): the object is not where the model says; check /task/feature_xy_mm, "
                  "the coarse mesh (/coarse/mesh_file) and the calibration's X_bc",
                  1e3 * s.marker_b.x(), 1e3 * s.marker_b.y(), 1e3 * s.marker_b.z(), 1e3 * f.feature_offset_m,
                  1e3 * s.model_feature_b.x(), 1e3 * s.model_feature_b.y(), 1e3 * s.model_feature_b.z(),
                  1e3 * kFeatureToleranceM);
    out += buf;
  }
  if (!(f.table_tilt_deg <= kTableTiltToleranceDeg) || !(std::abs(f.table_offset_m) <= kTableOffsetToleranceM)) {
    std::snprintf(buf, sizeof buf,
                  "the table the camera sees is tilted %.2f deg from the table frame's z and lies %.1f mm from its origin (at "
                  "most %.0f deg and %.0f mm): the calibration's X_bc and X_b_table disagree with the table",
                  f.table_tilt_deg, 1e3 * f.table_offset_m, kTableTiltToleranceDeg, 1e3 * kTableOffsetToleranceM);
    out += (out.empty() ? "" : "; ") + std::string(buf);
  }
  return out;
}

}  // namespace softservo::rig

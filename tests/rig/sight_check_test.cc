// The rig's first sight (rig/sight_check.h): through a camera pose looking down at the
// table obliquely, a marker on the model's feature and the table's own plane pass; the
// marker 12 mm off, the plane tilted 4 deg or 6 mm high fail, each named with its figure
// and tolerance; just inside the tolerances passes.
#include "rig/sight_check.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace softservo::rig {
namespace {

using ::testing::HasSubstr;

// a camera 0.5 m from the origin looking down at 60 deg below the horizontal, x_c along the table's x
Eigen::Isometry3d Camera() {
  Eigen::Isometry3d X_bc = Eigen::Isometry3d::Identity();
  X_bc.linear() = Eigen::AngleAxisd(5 * M_PI / 6, Eigen::Vector3d::UnitX()).toRotationMatrix();
  X_bc.translation() = X_bc.linear() * Eigen::Vector3d(0, 0, -0.5);  // the optical axis through the origin
  return X_bc;
}

// the plane z = height (tilted about x by tilt_deg) in the camera frame, n toward the camera
Eigen::Vector4d PlaneCam(const Eigen::Isometry3d& X_bc, double height, double tilt_deg = 0) {
  const Eigen::Vector3d n_b = Eigen::AngleAxisd(tilt_deg * M_PI / 180, Eigen::Vector3d::UnitX()) * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d n_c = X_bc.linear().transpose() * n_b;
  const Eigen::Vector3d p_c = X_bc.inverse() * Eigen::Vector3d(0, 0, height);
  Eigen::Vector4d plane;
  plane << n_c, -n_c.dot(p_c);
  return plane;
}

FirstSight Good() {
  FirstSight s;
  s.X_bc = Camera();
  s.model_feature_b = Eigen::Vector3d(0.01, -0.02, 0.05);
  s.marker_b = s.model_feature_b + Eigen::Vector3d(0.001, 0, -0.002);
  s.plane_cam = PlaneCam(s.X_bc, 0.0);
  return s;
}

TEST(FirstSight, TheCameraLooksDownAtTheTable) {
  const FirstSight s = Good();
  ASSERT_GT(s.X_bc.translation().z(), 0.3);
  ASSERT_GT(s.plane_cam(3), 0) << "perception's convention: the camera on the normal's side";
  const FirstSightFigures f = MeasureFirstSight(s);
  EXPECT_NEAR(f.feature_offset_m, std::sqrt(5e-6), 1e-12);
  EXPECT_NEAR(f.table_tilt_deg, 0, 1e-6);
  EXPECT_NEAR(f.table_offset_m, 0, 1e-12);
  EXPECT_EQ(CheckFirstSight(s), "");
}

TEST(FirstSight, TheFiguresAreWhatWasMadeWrong) {
  FirstSight s = Good();
  s.plane_cam = PlaneCam(s.X_bc, 0.006, 4.0);
  const FirstSightFigures f = MeasureFirstSight(s);
  EXPECT_NEAR(f.table_tilt_deg, 4.0, 1e-9);
  EXPECT_NEAR(f.table_offset_m, 0.006 * std::cos(4.0 * M_PI / 180), 1e-12) << "the origin's distance to the plane";
}

TEST(FirstSight, BeyondEachToleranceIsNamed) {
  FirstSight s = Good();
  s.marker_b = s.model_feature_b + Eigen::Vector3d(0.012, 0, 0);
  EXPECT_THAT(CheckFirstSight(s), HasSubstr("is 12.0 mm from the coarse model's feature point (10.0, -20.0, 50.0) mm "
                                            "(at most 10 mm)"));
  s = Good();
  s.plane_cam = PlaneCam(s.X_bc, 0.0, 4.0);
  const std::string tilted = CheckFirstSight(s);
  EXPECT_THAT(tilted, HasSubstr("the table the camera sees is tilted 4.00 deg from the table frame's z and lies "));
  EXPECT_THAT(tilted, HasSubstr("0.0 mm from its origin (at most 3 deg and 5 mm)"));  // (-0.0: round-off below 0)
  EXPECT_EQ(tilted.find("coarse model"), std::string::npos) << "the marker is where the model says";
  s = Good();
  s.plane_cam = PlaneCam(s.X_bc, 0.006);
  EXPECT_THAT(CheckFirstSight(s), HasSubstr("lies 6.0 mm from its origin"));
  s.plane_cam = PlaneCam(s.X_bc, -0.006);
  EXPECT_THAT(CheckFirstSight(s), HasSubstr("lies -6.0 mm from its origin"));
  // both at once
  s.marker_b = s.model_feature_b + Eigen::Vector3d(0, 0.02, 0);
  const std::string both = CheckFirstSight(s);
  EXPECT_THAT(both, HasSubstr("20.0 mm from the coarse model's feature"));
  EXPECT_THAT(both, HasSubstr("; the table the camera sees"));
}

TEST(FirstSight, JustInsideTheTolerancesPasses) {
  FirstSight s = Good();
  s.marker_b = s.model_feature_b + Eigen::Vector3d(0, 0, 0.0099);
  s.plane_cam = PlaneCam(s.X_bc, 0.0049, 2.9);
  EXPECT_EQ(CheckFirstSight(s), "");
}

}  // namespace
}  // namespace softservo::rig

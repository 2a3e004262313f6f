// Eye-to-hand calibration pieces (docs/commands.md#calibrate): the tag drawn into an image is
// detected at the pose it was drawn at; the solver is exact on exact poses and reports
// its residual on perturbed ones.
#include "rig/calibration.h"

#include <gtest/gtest.h>

#include <random>

#include "tools/tag_image.h"

namespace softservo {
namespace {

RgbdFrame GreyImage(const CameraIntrinsics& in) {
  RgbdFrame f;
  f.width = in.width;
  f.height = in.height;
  f.rgb.assign(3 * static_cast<size_t>(in.width) * in.height, 110);
  return f;
}

Eigen::Isometry3d Pose(const Eigen::Vector3d& axis_angle_deg, const Eigen::Vector3d& t) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  if (axis_angle_deg.norm() > 0)
    X.linear() = Eigen::AngleAxisd(axis_angle_deg.norm() * M_PI / 180, axis_angle_deg.normalized()).toRotationMatrix();
  X.translation() = t;
  return X;
}

TEST(TagImage, DrawnTagIsDetectedAtItsPose) {
  const CameraIntrinsics in;
  const rig::TagSpec spec{3, 0.08};
  // facing the camera (tag z toward it), then tilted (a frontal tag is the planar pose's
  // ambiguous case: 0.9 deg off here; the calibration's views are tilted 15-35 deg)
  const Eigen::Isometry3d facing = Pose({180, 0, 0}, {0, 0, 0});
  for (const Eigen::Isometry3d& tilt : {Pose({15, 10, 0}, {0, 0, 0.35}), Pose({20, -10, 5}, {0.03, -0.02, 0.4}),
                                        Pose({-15, 25, 40}, {-0.04, 0.03, 0.3})}) {
    const Eigen::Isometry3d X_ct = tilt * facing;
    RgbdFrame f = GreyImage(in);
    ASSERT_TRUE(DrawAprilTag(f, in, X_ct, spec.size_m, spec.id));
    const rig::TagDetection d = rig::DetectTag(f, in, spec);
    ASSERT_TRUE(d.found) << d.reason;
    const Eigen::Vector2d err = rig::PoseDifference(X_ct, d.X_ct);
    std::printf("tag at %.0f mm: detected within %.3f mm, %.3f deg\n", 1e3 * X_ct.translation().norm(), err(0), err(1));
    EXPECT_LT(err(0), 1.0);
    EXPECT_LT(err(1), 0.5);
  }
}

TEST(TagImage, OtherIdNotReported) {
  const CameraIntrinsics in;
  RgbdFrame f = GreyImage(in);
  ASSERT_TRUE(DrawAprilTag(f, in, Pose({180, 0, 0}, {0, 0, 0.35}), 0.08, 5));
  const rig::TagDetection d = rig::DetectTag(f, in, {4, 0.08});
  EXPECT_FALSE(d.found);
  EXPECT_EQ(d.tags_seen, 1);
  EXPECT_NE(d.reason.find("id 4 not found"), std::string::npos) << d.reason;
  EXPECT_FALSE(DrawAprilTag(f, in, Pose({180, 0, 0}, {0.3, 0, 0.35}), 0.08, 5)) << "a tag out of view is not drawn";
}

// Views of a tag on a tool seen by a fixed camera, from exact poses.
void ExactViews(const Eigen::Isometry3d& X_bc, const Eigen::Isometry3d& X_et, int n,
                std::vector<Eigen::Isometry3d>& X_be, std::vector<Eigen::Isometry3d>& X_ct) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < n; ++i) {
    const Eigen::Isometry3d X = Pose({30 * u(rng), 30 * u(rng), 30 * u(rng)}, {0.1 * u(rng), 0.1 * u(rng), 0.3 + 0.1 * u(rng)});
    X_be.push_back(X);
    X_ct.push_back(X_bc.inverse() * X * X_et);
  }
}

TEST(EyeToHand, ExactOnExactPoses) {
  const Eigen::Isometry3d X_bc = Pose({110, 10, -20}, {0.05, -0.25, 0.45});
  const Eigen::Isometry3d X_et = Pose({90, 0, 0}, {0.01, 0.02, 0.05});
  std::vector<Eigen::Isometry3d> X_be, X_ct;
  ExactViews(X_bc, X_et, 8, X_be, X_ct);
  const rig::EyeToHandResult r = rig::SolveEyeToHand(X_be, X_ct);
  ASSERT_TRUE(r.ok) << r.reason;
  const Eigen::Vector2d err = rig::PoseDifference(X_bc, r.X_bc);
  EXPECT_LT(err(0), 1e-6);
  EXPECT_LT(err(1), 1e-6);
  EXPECT_LT(rig::PoseDifference(X_et, r.X_et)(0), 1e-6);
  EXPECT_LT(r.residual_translation_mm, 1e-6);
  EXPECT_LT(r.residual_rotation_deg, 1e-6);
}

TEST(EyeToHand, ResidualReportedWithPoseNoise) {
  const Eigen::Isometry3d X_bc = Pose({110, 10, -20}, {0.05, -0.25, 0.45});
  const Eigen::Isometry3d X_et = Pose({90, 0, 0}, {0.01, 0.02, 0.05});
  std::vector<Eigen::Isometry3d> X_be, X_ct;
  ExactViews(X_bc, X_et, 12, X_be, X_ct);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n(0, 1);
  for (auto& X : X_be) X.translation() += 1e-3 * Eigen::Vector3d(n(rng), n(rng), n(rng));  // 1 mm per axis
  const rig::EyeToHandResult r = rig::SolveEyeToHand(X_be, X_ct);
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_GT(r.residual_translation_mm, 0.3);
  EXPECT_LT(r.residual_translation_mm, 5.0);
  EXPECT_GE(r.max_residual_translation_mm, r.residual_translation_mm);
  EXPECT_LT(rig::PoseDifference(X_bc, r.X_bc)(0), 10.0);
}

TEST(EyeToHand, TooFewViewsRefused) {
  std::vector<Eigen::Isometry3d> X_be(2, Eigen::Isometry3d::Identity()), X_ct(2, Eigen::Isometry3d::Identity());
  const rig::EyeToHandResult r = rig::SolveEyeToHand(X_be, X_ct);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.reason.find("at least 3 views"), std::string::npos) << r.reason;
}

}  // namespace
}  // namespace softservo

// The table frame from three touched points and the pivot calibration of the stick's tip
// (rig/tool_calibration.h): closed-form cases recovered exactly, noise reported as the
// residual, degenerate inputs refused with their reason.
#include "rig/tool_calibration.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace softservo::rig {
namespace {

using ::testing::HasSubstr;

Eigen::Matrix3d Rot(const Eigen::Vector3d& axis, double deg) {
  return Eigen::AngleAxisd(deg * M_PI / 180, axis.normalized()).toRotationMatrix();
}

// A table tilted 3 deg about an oblique axis, turned 30 deg about z, 0.4 m before the base.
Eigen::Isometry3d TableInBase() {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Rot({1, 2, 0}, 3) * Rot({0, 0, 1}, 30);
  X.translation() = Eigen::Vector3d(0.4, -0.1, -0.02);
  return X;
}

double MaxDiff(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B) {
  return (A.matrix() - B.matrix()).cwiseAbs().maxCoeff();
}

TEST(TableFrame, ThreePointsGiveTheFrame) {
  const Eigen::Isometry3d X = TableInBase();
  // origin, a point on the table's x axis, a third point off it (table frame, z = 0)
  const TableFrameResult r = TableFrameFromPoints(X * Eigen::Vector3d(0, 0, 0), X * Eigen::Vector3d(0.3, 0, 0),
                                                  X * Eigen::Vector3d(0.1, 0.2, 0));
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_LT(MaxDiff(r.X_b_table, X), 1e-12);
  EXPECT_NEAR(r.tilt_deg, 3.0, 1e-9);
}

TEST(TableFrame, FirstPointAwayFromTheOrigin) {
  const Eigen::Isometry3d X = TableInBase();
  const Eigen::Vector2d first(-0.05, 0.12);
  const TableFrameResult r = TableFrameFromPoints(X * Eigen::Vector3d(-0.05, 0.12, 0), X * Eigen::Vector3d(0.2, 0.12, 0),
                                                  X * Eigen::Vector3d(0.0, -0.1, 0), first);
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_LT(MaxDiff(r.X_b_table, X), 1e-12);
}

TEST(TableFrame, ZIsUpWhateverTheOrderOfThePoints) {
  const Eigen::Isometry3d X = TableInBase();
  // the third point on either side of the x axis: the cross product flips, the frame does not
  const TableFrameResult a = TableFrameFromPoints(X * Eigen::Vector3d(0, 0, 0), X * Eigen::Vector3d(0.3, 0, 0),
                                                  X * Eigen::Vector3d(0.1, 0.2, 0));
  const TableFrameResult b = TableFrameFromPoints(X * Eigen::Vector3d(0, 0, 0), X * Eigen::Vector3d(0.3, 0, 0),
                                                  X * Eigen::Vector3d(0.1, -0.2, 0));
  ASSERT_TRUE(a.ok && b.ok) << a.reason << b.reason;
  EXPECT_LT(MaxDiff(a.X_b_table, b.X_b_table), 1e-12);
  EXPECT_GT(a.X_b_table.linear()(2, 2), 0.99);
}

TEST(TableFrame, CollinearAndNearCollinearRefused) {
  const Eigen::Isometry3d X = TableInBase();
  const Eigen::Vector3d p1 = X * Eigen::Vector3d(0, 0, 0), p2 = X * Eigen::Vector3d(0.3, 0, 0);
  const TableFrameResult line = TableFrameFromPoints(p1, p2, X * Eigen::Vector3d(0.15, 0, 0));
  EXPECT_FALSE(line.ok);
  EXPECT_THAT(line.reason, HasSubstr("nearly collinear"));
  // the third point seen 10 deg off the line from the first: the triangle's smallest angle 10 deg
  const double t = std::tan(10 * M_PI / 180);  // an isosceles triangle: 10, 10, 160 deg
  const TableFrameResult near = TableFrameFromPoints(p1, p2, X * Eigen::Vector3d(0.15, 0.15 * t, 0));
  EXPECT_FALSE(near.ok);
  EXPECT_THAT(near.reason, HasSubstr("smallest angle is"));
  EXPECT_NEAR(near.smallest_angle_deg, 10.0, 1e-9);
  // 20 deg: accepted
  const double t20 = std::tan(20 * M_PI / 180);
  EXPECT_TRUE(TableFrameFromPoints(p1, p2, X * Eigen::Vector3d(0.15, 0.15 * t20, 0)).ok);
}

TEST(TableFrame, PointsTooCloseOrAWallRefused) {
  const TableFrameResult close = TableFrameFromPoints({0, 0, 0}, {0.01, 0, 0}, {0, 0.2, 0});
  EXPECT_FALSE(close.ok);
  EXPECT_THAT(close.reason, HasSubstr("10.0 mm apart"));
  const TableFrameResult wall = TableFrameFromPoints({0, 0, 0}, {0.3, 0, 0}, {0, 0.05, 0.3});
  EXPECT_FALSE(wall.ok);
  EXPECT_THAT(wall.reason, HasSubstr("tilted"));
}

// Flange poses with the tip p_e on the point p_b: R_i p_e + t_i = p_b.
std::vector<Eigen::Isometry3d> PivotPoses(const Eigen::Vector3d& p_e, const Eigen::Vector3d& p_b,
                                          const std::vector<Eigen::Matrix3d>& rotations) {
  std::vector<Eigen::Isometry3d> poses;
  for (const Eigen::Matrix3d& R : rotations) {
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    X.linear() = R;
    X.translation() = p_b - R * p_e;
    poses.push_back(X);
  }
  return poses;
}

// The stick pointing down (the flange's z toward the table), tilted by up to 25 deg about
// several axes.
std::vector<Eigen::Matrix3d> Tilts(int n, double deg) {
  const Eigen::Matrix3d down = Rot({1, 0, 0}, 180);
  std::vector<Eigen::Matrix3d> r;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    r.push_back(Rot({std::cos(a), std::sin(a), 0}, deg * (0.5 + 0.5 * ((i % 3) / 2.0))) * Rot({0, 0, 1}, 20.0 * i) * down);
  }
  return r;
}

TEST(Pivot, RecoversTheToolChangerOffsetExactly) {
  // ViSP's Viper 850 end-effector frame is 101.6 mm past the bare flange (vpViper850): a
  // bare pivot on the flange finds exactly that offset along z
  const Eigen::Vector3d p_e(0, 0, 0.1016), p_b(0.55, -0.12, 0.03);
  const PivotResult r = SolvePivot(PivotPoses(p_e, p_b, Tilts(6, 25)));
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_LT((r.p_e - p_e).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((r.p_b - p_b).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT(r.rms_residual_mm, 1e-6);
  EXPECT_LT((r.X_e_tip.translation() - p_e).norm(), 1e-9);
  EXPECT_TRUE(r.X_e_tip.linear().isIdentity(0));
}

TEST(Pivot, RecoversAStickPastTheToolChanger) {
  const Eigen::Vector3d p_e(0.003, -0.002, 0.1016 + 0.25), p_b(0.4, 0.2, 0.0);
  const PivotResult r = SolvePivot(PivotPoses(p_e, p_b, Tilts(4, 20)));
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_EQ(r.poses, 4);
  EXPECT_LT((r.p_e - p_e).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((r.p_b - p_b).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Pivot, NoisyPosesGiveTheNoiseAsResidual) {
  // the flange positions the arm reports with 0.2 mm per axis: E|r|^2 = (3N - 6)/N sigma^2
  const Eigen::Vector3d p_e(0.0, 0.0, 0.35), p_b(0.5, 0.0, 0.02);
  const int n = 200;
  const double sigma = 2e-4;
  std::vector<Eigen::Isometry3d> poses = PivotPoses(p_e, p_b, Tilts(n, 25));
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  for (Eigen::Isometry3d& X : poses) X.translation() += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const PivotResult r = SolvePivot(poses);
  ASSERT_TRUE(r.ok) << r.reason;
  const double expected_mm = 1e3 * sigma * std::sqrt(3.0 - 6.0 / n);
  EXPECT_NEAR(r.rms_residual_mm, expected_mm, 0.1 * expected_mm);
  EXPECT_LT((r.p_e - p_e).norm(), 1e-4);  // the tip within 0.1 mm
  // 2 mm of noise is more than the 1 mm bound: refused, the residual named
  for (Eigen::Isometry3d& X : poses) X.translation() += 10 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const PivotResult slipped = SolvePivot(poses);
  EXPECT_FALSE(slipped.ok);
  EXPECT_THAT(slipped.reason, HasSubstr("did not stay on one point: RMS residual"));
}

TEST(Pivot, DegenerateRotationsRefused) {
  const Eigen::Vector3d p_e(0, 0, 0.3), p_b(0.5, 0, 0);
  // all one rotation: p_e and p_b cannot be told apart
  const Eigen::Matrix3d down = Rot({1, 0, 0}, 180);
  const PivotResult same = SolvePivot(PivotPoses(p_e, p_b, {down, down, down, down, down}));
  EXPECT_FALSE(same.ok);
  EXPECT_THAT(same.reason, HasSubstr("do not span two axes"));
  // all about one axis (the stick's): its component along it unobservable
  std::vector<Eigen::Matrix3d> spin;
  for (int i = 0; i < 6; ++i) spin.push_back(down * Rot({0, 0, 1}, 30.0 * i));
  EXPECT_FALSE(SolvePivot(PivotPoses(p_e, p_b, spin)).ok);
  // too few poses
  const PivotResult few = SolvePivot(PivotPoses(p_e, p_b, Tilts(3, 25)));
  EXPECT_FALSE(few.ok);
  EXPECT_THAT(few.reason, HasSubstr("at least 4 flange poses"));
}

TEST(Pivot, ConditioningOfASpread) {
  // rotations +-theta about x and about y (and none): sigma_min / sigma_max =
  // 2 sin(theta/2) / sqrt(8 + 2 cos theta), kPivotMinSingularRatio refuses below +-9 deg
  // (the header's statement)
  auto ratio = [](double deg) {
    const Eigen::Matrix3d down = Rot({1, 0, 0}, 180);
    const std::vector<Eigen::Matrix3d> r = {down, Rot({1, 0, 0}, deg) * down, Rot({1, 0, 0}, -deg) * down,
                                            Rot({0, 1, 0}, deg) * down, Rot({0, 1, 0}, -deg) * down};
    return SolvePivot(PivotPoses({0, 0, 0.3}, {0.5, 0, 0}, r)).singular_ratio;
  };
  for (double deg : {2.0, 6.0, 9.0, 12.0, 20.0}) {
    const double t = deg * M_PI / 180;
    EXPECT_NEAR(ratio(deg), 2 * std::sin(t / 2) / std::sqrt(8 + 2 * std::cos(t)), 1e-12) << deg;
  }
  EXPECT_LT(ratio(8.5), kPivotMinSingularRatio);
  EXPECT_GT(ratio(9.5), kPivotMinSingularRatio);
}

}  // namespace
}  // namespace softservo::rig

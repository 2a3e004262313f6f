// Perception on analytic RGB-D frames (tests/support/rgbd_scene.h): a table, a half
// ellipsoid 100 x 70 x 60 mm (semi-axes) lying on it, a green disc of radius 6 mm on its
// surface, a stick of radius 4 mm from a tool tip on the surface upward, seen by a camera
// ~0.5 m away looking obliquely down (eye (0, -0.25, 0.45), target (0, 0, 0.02)).
#include "core/perception/perception.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <opencv2/core/utility.hpp>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <random>

#include "tests/support/rgbd_scene.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;
using testing::RenderScene;
using testing::SyntheticScene;

SyntheticScene Scene() {
  SyntheticScene s;
  s.Place();
  return s;
}

StickHint HintFor(const SyntheticScene& s) {
  const Eigen::Isometry3d T_cam_world = s.T_world_cam.inverse();
  StickHint hint;
  hint.valid = true;
  hint.tip_cam = T_cam_world * s.stick_tip_world;
  hint.direction_cam = T_cam_world.linear() * s.stick_direction_world.normalized();
  hint.radius = s.stick_radius;
  return hint;
}

Eigen::Vector3d MarkerCam(const SyntheticScene& s) { return s.T_world_cam.inverse() * s.marker_world; }

// angle [deg] and offset [m] between a plane and the truth
std::pair<double, double> PlaneError(const Eigen::Vector4d& plane, const Eigen::Vector4d& truth) {
  const double c = std::clamp(plane.head<3>().dot(truth.head<3>()), -1.0, 1.0);
  return {std::acos(c) * 180.0 / M_PI, std::abs(plane(3) - truth(3))};
}

// One clean frame shared by the tests that only read it.
const RgbdFrame& CleanFrame() {
  static const RgbdFrame frame = RenderScene(Scene());
  return frame;
}

TEST(Perception, SceneHasWhatTheTestsAssume) {
  // the scene's parts are all in view: without this the other tests could pass vacuously
  const SyntheticScene s = Scene();
  const RgbdFrame& f = CleanFrame();
  const Eigen::Vector2d m = s.intrinsics.Project(MarkerCam(s));
  ASSERT_GT(m.x(), 20);
  ASSERT_LT(m.x(), 620);
  ASSERT_GT(m.y(), 20);
  ASSERT_LT(m.y(), 460);
  const uint8_t* c = f.Rgb(static_cast<int>(std::lround(m.x())), static_cast<int>(std::lround(m.y())));
  EXPECT_GT(c[1], 2 * c[0]) << "the marker's centre pixel is green";
  EXPECT_NEAR(f.Depth(static_cast<int>(std::lround(m.x())), static_cast<int>(std::lround(m.y()))),
              MarkerCam(s).z(), 2e-3);
  const Eigen::Vector3d tip_cam = HintFor(s).tip_cam;
  EXPECT_GT(tip_cam.z(), 0.3);
}

TEST(Perception, PlaneWithin1DegAnd1mm) {
  const SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(CleanFrame(), HintFor(s));
  ASSERT_TRUE(r.plane_found) << r.reason;
  const auto [angle_deg, offset_m] = PlaneError(r.plane_cam, s.PlaneCam());
  EXPECT_LT(angle_deg, 1.0);
  EXPECT_LT(offset_m, 1e-3);
  // noise-free: the least-squares refit is far better than the tolerance
  EXPECT_LT(angle_deg, 0.01);
  EXPECT_LT(offset_m, 1e-5);
  EXPECT_NEAR(r.plane_cam.head<3>().norm(), 1.0, 1e-12);
  EXPECT_GT(r.plane_cam(3), 0) << "normal toward the camera";
  EXPECT_GE(r.table_hull_vertices, 3);
}

TEST(Perception, ObjectCloudIsTheEllipsoidWithoutTableStickOrNeighbours) {
  SyntheticScene s = Scene();
  s.distractor = true;  // a ball beside the table, above the table's plane
  const RgbdFrame frame = RenderScene(s);
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(frame, HintFor(s));
  ASSERT_TRUE(r.object_found) << r.reason;
  ASSERT_TRUE(r.valid) << r.reason;
  const int n = static_cast<int>(r.object_cam.cols());
  ASSERT_GT(n, 10000) << "the ellipsoid covers ~20k pixels";
  EXPECT_EQ(static_cast<int>(r.object_pixel.size()), n);
  EXPECT_GT(r.stick_points_removed, 500);

  const Eigen::Vector3d a = s.stick_direction_world.normalized();
  int on_ellipsoid = 0, near_stick = 0, on_table = 0, beside_table = 0;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d p = s.T_world_cam * Eigen::Vector3d(r.object_cam.col(k));
    if (std::abs(s.EllipsoidDistance(p)) < 1e-3) ++on_ellipsoid;
    const Eigen::Vector3d q = p - s.stick_tip_world;
    const double axial = q.dot(a);
    if (axial > -1e-3 && axial < s.stick_length && (q - axial * a).norm() < s.stick_radius + 1e-3) {
      ++near_stick;
    }
    if (p.z() < 0.004) ++on_table;
    if (std::abs(p.x()) > s.table_half_x) ++beside_table;
  }
  EXPECT_GT(on_ellipsoid, 0.99 * n) << on_ellipsoid << " of " << n;
  EXPECT_EQ(near_stick, 0);
  EXPECT_EQ(on_table, 0) << "points below h_min = 5 mm";
  EXPECT_EQ(beside_table, 0) << "the distractor ball is outside the table's hull";

  // without the hint the stick stays in the cloud: the removal above did the work
  Perception no_hint(s.intrinsics, {});
  const PerceptionResult r2 = no_hint.Process(frame);
  int stick_points = 0;
  for (int k = 0; k < r2.object_cam.cols(); ++k) {
    const Eigen::Vector3d q = s.T_world_cam * Eigen::Vector3d(r2.object_cam.col(k)) - s.stick_tip_world;
    const double axial = q.dot(a);
    if (axial > 0.005 && (q - axial * a).norm() < s.stick_radius + 1e-3) ++stick_points;
  }
  EXPECT_GT(stick_points, 500);
  EXPECT_EQ(r2.stick_points_removed, 0);

  // and without the prism's hull the distractor would be there: it is above the plane
  int distractor_pixels = 0;
  const Eigen::Isometry3d T_cam_world = s.T_world_cam.inverse();
  const Eigen::Vector2d c = s.intrinsics.Project(T_cam_world * s.distractor_centre);
  EXPECT_TRUE(c.x() > 0 && c.x() < s.intrinsics.width - 1 && c.y() > 0 && c.y() < s.intrinsics.height - 1)
      << "the distractor is in view";
  for (int v = 0; v < frame.height; ++v)
    for (int u = 0; u < frame.width; ++u) {
      const float z = frame.Depth(u, v);
      if (!std::isfinite(z)) continue;
      const Eigen::Vector3d p = s.T_world_cam * s.intrinsics.Unproject(u, v, z);
      if ((p - s.distractor_centre).norm() < s.distractor_radius + 1e-4 && p.z() > 0.02) ++distractor_pixels;
    }
  EXPECT_GT(distractor_pixels, 100);
}

// The crop box (stage 3, in the world frame here through the camera's pose): x >= 0 keeps
// the ellipsoid's +x half and nothing of the -x half; a box away from the object leaves
// no object, the reason naming the crop; without a box nothing is cropped.
TEST(Perception, CropBoxKeepsOnlyThePointsInsideIt) {
  const SyntheticScene s = Scene();
  const RgbdFrame& frame = CleanFrame();
  Perception whole(s.intrinsics, {});
  const PerceptionResult all = whole.Process(frame, HintFor(s));
  ASSERT_TRUE(all.object_found) << all.reason;
  EXPECT_EQ(all.crop_points_removed, 0);
  PerceptionConfig c;
  c.crop_R_box_cam = s.T_world_cam.linear();
  c.crop_t_box_cam = s.T_world_cam.translation();
  c.crop_min_m.x() = 0.0;
  Perception cropped(s.intrinsics, c);
  const PerceptionResult half = cropped.Process(frame, HintFor(s));
  ASSERT_TRUE(half.object_found) << half.reason;
  const Eigen::Index n = half.object_cam.cols(), n_all = all.object_cam.cols();
  int negative_x = 0;
  for (Eigen::Index k = 0; k < n; ++k)
    if ((s.T_world_cam * Eigen::Vector3d(half.object_cam.col(k))).x() < 0) ++negative_x;
  EXPECT_EQ(negative_x, 0);
  EXPECT_GT(n, 0.25 * n_all);
  EXPECT_LT(n, 0.75 * n_all);
  EXPECT_GT(half.crop_points_removed, 0.25 * n_all);
  EXPECT_GE(n + half.crop_points_removed, n_all) << "the crop removes candidates, the hull the rest";
  // a box beside the object: no object, and the crop said
  c.crop_min_m = Eigen::Vector3d(0.5, 0.5, 0.0);
  Perception away(s.intrinsics, c);
  const PerceptionResult none = away.Process(frame, HintFor(s));
  EXPECT_FALSE(none.object_found);
  EXPECT_FALSE(none.valid);
  EXPECT_THAT(none.reason, HasSubstr("no object"));
  EXPECT_THAT(none.reason, HasSubstr("points above the table outside the crop box"));
  // an inverted box is a bad config
  c.crop_min_m = Eigen::Vector3d(0.1, 0, 0);
  c.crop_max_m = Eigen::Vector3d(0.0, 1, 1);
  EXPECT_THROW(Perception(s.intrinsics, c), std::invalid_argument);
}

TEST(Perception, MarkerWithin1mmWithoutNoise) {
  const SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(CleanFrame(), HintFor(s));
  ASSERT_TRUE(r.marker_found) << r.reason;
  const Eigen::Vector3d truth = MarkerCam(s);
  EXPECT_LT((r.marker_cam - truth).norm(), 1e-3) << "error " << 1e3 * (r.marker_cam - truth).norm() << " mm";
  EXPECT_LT((r.marker_px - s.intrinsics.Project(truth)).norm(), 0.5);
  // radius 6 mm at ~0.42 m: ~8.8 px, ~240 px of area (foreshortened)
  EXPECT_GT(r.marker_area_px, 100);
  EXPECT_GE(r.marker_depth_points, r.marker_area_px * 9 / 10);
  RecordProperty("marker_error_um", static_cast<int>(1e6 * (r.marker_cam - truth).norm()));
}

TEST(Perception, MarkerWithin2mmRmsAndPlaneWithNoise) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;  // 1.5 mm std at 0.5 m
  s.quantize_mm = true;
  s.colour_noise = 4.0;
  std::mt19937_64 rng(20240601);
  Perception perception(s.intrinsics, {});
  const Eigen::Vector3d truth = MarkerCam(s);
  const StickHint hint = HintFor(s);
  double sum_sq = 0, max_angle_deg = 0, max_offset_m = 0;
  const int frames = 30;
  for (int k = 0; k < frames; ++k) {
    const PerceptionResult r = perception.Process(RenderScene(s, &rng), hint);
    ASSERT_TRUE(r.valid) << "frame " << k << ": " << r.reason;
    sum_sq += (r.marker_cam - truth).squaredNorm();
    const auto [angle_deg, offset_m] = PlaneError(r.plane_cam, s.PlaneCam());
    EXPECT_LT(angle_deg, 1.0) << "frame " << k;
    EXPECT_LT(offset_m, 1e-3) << "frame " << k;
    max_angle_deg = std::max(max_angle_deg, angle_deg);
    max_offset_m = std::max(max_offset_m, offset_m);
  }
  const double rms = std::sqrt(sum_sq / frames);
  EXPECT_LT(rms, 2e-3) << "RMS " << 1e3 * rms << " mm";
  RecordProperty("marker_rms_um", static_cast<int>(1e6 * rms));
  RecordProperty("plane_max_angle_mdeg", static_cast<int>(1e3 * max_angle_deg));
  RecordProperty("plane_max_offset_um", static_cast<int>(1e6 * max_offset_m));
}

TEST(Perception, DepthInMillimetresGivesTheSameMeasurements) {
  const SyntheticScene s = Scene();
  RgbdFrame mm = CleanFrame();
  mm.depth_m.clear();  // only the RealSense-style 16-bit depth
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(mm, HintFor(s));
  ASSERT_TRUE(r.valid) << r.reason;
  const auto [angle_deg, offset_m] = PlaneError(r.plane_cam, s.PlaneCam());
  EXPECT_LT(angle_deg, 1.0);
  EXPECT_LT(offset_m, 1e-3);
  EXPECT_LT((r.marker_cam - MarkerCam(s)).norm(), 1e-3);
}

TEST(Perception, AllNanDepthIsInvalid) {
  SyntheticScene s = Scene();
  s.all_nan = true;
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(RenderScene(s), HintFor(s));
  EXPECT_FALSE(r.valid);
  EXPECT_FALSE(r.plane_found);
  EXPECT_FALSE(r.object_found);
  EXPECT_FALSE(r.marker_found);
  EXPECT_THAT(r.reason, HasSubstr("no valid depth (all 307200 pixels missing"));
  EXPECT_THAT(r.marker_reason, HasSubstr("valid depths on its"));
}

TEST(Perception, NoObjectInViewIsInvalid) {
  SyntheticScene s = Scene();
  s.object = false;
  s.stick = false;
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(RenderScene(s));
  EXPECT_FALSE(r.valid);
  EXPECT_TRUE(r.plane_found) << r.reason;
  EXPECT_FALSE(r.object_found);
  EXPECT_THAT(r.reason, HasSubstr("no object: 0 points above the table inside its hull (need >= 200)"));
}

TEST(Perception, OccludedMarkerIsNotFound) {
  SyntheticScene s = Scene();
  s.marker = false;  // painted out
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(RenderScene(s), HintFor(s));
  EXPECT_FALSE(r.valid);
  EXPECT_TRUE(r.object_found) << r.reason;
  EXPECT_FALSE(r.marker_found);
  EXPECT_THAT(r.reason, HasSubstr("marker not found"));
  EXPECT_EQ(r.marker_reason, r.reason);
}

class PerceptionTracking : public ::testing::TestWithParam<int> {};

// with the search window around the track (80 px) and with the whole image every frame (0)
TEST_P(PerceptionTracking, DetectsOcclusionAndJumpsAndReacquires) {
  SyntheticScene s = Scene();
  const StickHint hint = HintFor(s);
  PerceptionConfig config;
  config.marker_search_radius_px = GetParam();
  Perception perception(s.intrinsics, config);
  ASSERT_TRUE(perception.Process(RenderScene(s), hint).marker_found);

  // three quarters of the disc hidden: the centroid would be biased
  SyntheticScene partly = s;
  partly.marker_cut = -0.4;
  PerceptionResult r = perception.Process(RenderScene(partly), hint);
  EXPECT_FALSE(r.marker_found);
  EXPECT_THAT(r.marker_reason, HasSubstr("partly occluded"));
  EXPECT_TRUE(r.object_found);

  // gone, then back where it was: found at once
  SyntheticScene gone = s;
  gone.marker = false;
  EXPECT_FALSE(perception.Process(RenderScene(gone), hint).marker_found);
  EXPECT_TRUE(perception.Process(RenderScene(s), hint).marker_found);

  // moved 40 mm (~60 px): a jump, accepted only after 3 consistent frames
  SyntheticScene moved = s;
  moved.marker_world = {0.02, -0.04, 0};
  moved.Place();
  const RgbdFrame moved_frame = RenderScene(moved);
  for (int k = 0; k < 2; ++k) {
    r = perception.Process(moved_frame, hint);
    EXPECT_FALSE(r.marker_found) << "frame " << k;
    EXPECT_THAT(r.marker_reason, HasSubstr("marker jumped"));
  }
  r = perception.Process(moved_frame, hint);
  ASSERT_TRUE(r.marker_found) << r.marker_reason;
  EXPECT_LT((r.marker_cam - MarkerCam(moved)).norm(), 1e-3);

  // a fresh tracker takes the marker wherever it is
  perception.Reset();
  EXPECT_TRUE(perception.Process(RenderScene(s), hint).marker_found);
}

INSTANTIATE_TEST_SUITE_P(SearchRadius, PerceptionTracking, ::testing::Values(80, 0));

// The area a whole disc would have on the marker's fitted plane (marker.cc Lift):
// pi r^2 fx fy |n.P| / P_z^3 at the disc's centre P with the surface's normal n — here
// from the ellipsoid's own normal at the marker, beside the fit's plane.
TEST(Perception, ExpectedMarkerAreaIsAWholeDiscsOnTheSurfacesPlane) {
  const SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  const PerceptionResult r = perception.Process(CleanFrame(), HintFor(s));
  ASSERT_TRUE(r.marker_found) << r.reason;
  const Eigen::Vector3d q = s.marker_world.cwiseQuotient(s.semi_axes);
  const Eigen::Vector3d n_world = q.cwiseQuotient(s.semi_axes).normalized();  // grad of |p / a|^2
  const Eigen::Vector3d n = s.T_world_cam.linear().transpose() * n_world;
  const Eigen::Vector3d P = MarkerCam(s);
  const double r_m = PerceptionConfig{}.marker_radius_m;
  ASSERT_EQ(r_m, s.marker_radius);
  const double analytic = M_PI * r_m * r_m * s.intrinsics.fx * s.intrinsics.fy * std::abs(n.dot(P)) / std::pow(P.z(), 3);
  // the fit's plane sees the disc's chord plane (its sagitta): a few per cent
  EXPECT_NEAR(r.marker_expected_area_px, analytic, 0.05 * analytic);
  // the whole disc's component: its pixels, the opening's edge and the surface's curvature
  EXPECT_NEAR(r.marker_area_px / r.marker_expected_area_px, 1.0, 0.1)
      << r.marker_area_px << " px against " << r.marker_expected_area_px << " px expected";
  RecordProperty("area_over_expected_x1000", static_cast<int>(1000 * r.marker_area_px / r.marker_expected_area_px));
}

// A marker hidden a little more each frame (2 % of its radius a frame, as beside the tip
// at a dent's rim): the test against the last frame's area never trips, and the centroid
// walks off (a disc cut at -0.2 r keeps 37 % of its area, its centroid 0.53 r = 3.2 mm
// away); against the whole disc's area on its plane, at 0.7, it refuses every frame from
// a cut at ~0.32 r (69 % kept, the centroid 0.26 r = 1.5 mm off) on.
TEST(Perception, AMarkerHiddenALittleMoreEachFrameIsRefusedAgainstItsExpectedArea) {
  const SyntheticScene s = Scene();
  const StickHint hint = HintFor(s);
  const Eigen::Vector3d truth = MarkerCam(s);
  for (const double ratio : {0.0, 0.7}) {
    PerceptionConfig config;
    config.marker_min_expected_area_ratio = ratio;
    Perception perception(s.intrinsics, config);
    int accepted = 0, refused = 0, hidden = 0;
    double worst_accepted_m = 0;
    for (int k = 0; k <= 60; ++k) {
      SyntheticScene partly = s;
      partly.marker_cut = 1.0 - 0.02 * k;  // whole at k = 0, 0.2 of the radius past the centre's cut at k = 60
      const PerceptionResult r = perception.Process(RenderScene(partly), hint);
      if (r.marker_found) {
        ++accepted;
        worst_accepted_m = std::max(worst_accepted_m, (r.marker_cam - truth).norm());
        if (ratio > 0) {
          EXPECT_GE(r.marker_area_px, ratio * r.marker_expected_area_px) << "frame " << k;
        }
      } else {
        ++refused;
        // against the expected area first; once far below the last accepted frame's, the
        // last-frame test says so too (with the test off no frame is refused: below)
        EXPECT_THAT(r.marker_reason, HasSubstr("partly")) << "frame " << k;
        if (r.marker_reason.find("partly hidden") != std::string::npos) ++hidden;
        EXPECT_TRUE(r.object_found);
      }
    }
    if (ratio == 0) {
      EXPECT_EQ(refused, 0) << "the last-frame test trips: the scene does not test what it says";
      EXPECT_GT(worst_accepted_m, 2.5e-3) << "the centroid must walk off without the expected-area test";
    } else {
      EXPECT_GT(hidden, 10) << "refused by the expected area";
      EXPECT_GT(accepted, 10);
      EXPECT_LT(worst_accepted_m, 2e-3);
    }
    RecordProperty(ratio > 0 ? "worst_accepted_um_ratio_0_7" : "worst_accepted_um_off",
                   static_cast<int>(1e6 * worst_accepted_m));
  }
}

TEST(Perception, ExpectedAreaSettingsAreChecked) {
  const SyntheticScene s = Scene();
  PerceptionConfig c;
  c.marker_min_expected_area_ratio = 1.5;
  EXPECT_THROW(Perception(s.intrinsics, c), std::invalid_argument);
  c.marker_min_expected_area_ratio = 0.7;
  c.marker_radius_m = 0;
  EXPECT_THROW(Perception(s.intrinsics, c), std::invalid_argument);
}

TEST(Perception, FreshInstancesGiveBitIdenticalResults) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;
  s.quantize_mm = true;
  s.colour_noise = 4.0;
  std::mt19937_64 rng(7);
  const RgbdFrame frame = RenderScene(s, &rng);
  PerceptionConfig config;
  config.plane_tracking = false;  // every frame from scratch: the same answer again
  Perception a(s.intrinsics, config), b(s.intrinsics, config);
  const PerceptionResult ra = a.Process(frame, HintFor(s));
  const PerceptionResult rb = b.Process(frame, HintFor(s));
  ASSERT_TRUE(ra.valid) << ra.reason;
  EXPECT_EQ(std::memcmp(ra.plane_cam.data(), rb.plane_cam.data(), sizeof(double) * 4), 0);
  ASSERT_EQ(ra.object_cam.cols(), rb.object_cam.cols());
  EXPECT_EQ(std::memcmp(ra.object_cam.data(), rb.object_cam.data(),
                        sizeof(double) * 3 * ra.object_cam.cols()), 0);
  EXPECT_EQ(ra.object_pixel, rb.object_pixel);
  EXPECT_EQ(std::memcmp(ra.marker_cam.data(), rb.marker_cam.data(), sizeof(double) * 3), 0);
  EXPECT_EQ(std::memcmp(ra.marker_px.data(), rb.marker_px.data(), sizeof(double) * 2), 0);
  // and the same instance again on the same frame (the plane and track it holds do not
  // change the answer)
  const PerceptionResult ra2 = a.Process(frame, HintFor(s));
  EXPECT_EQ(std::memcmp(ra.plane_cam.data(), ra2.plane_cam.data(), sizeof(double) * 4), 0);
  EXPECT_EQ(std::memcmp(ra.marker_cam.data(), ra2.marker_cam.data(), sizeof(double) * 3), 0);
  EXPECT_EQ(ra.object_pixel, ra2.object_pixel);
}

// The per-pixel loops in AVX2 (PerceptionConfig::simd_pixels, the default) against the
// scalar loops (false, the reference), frame after frame of noisy frames with tracking, at
// full resolution and with the camera loop's 3 mm voxels, and with a depth range that cuts
// the far table (pixels invalid by range as well as by NaN): every output the same bits.
TEST(Perception, SimdPixelLoopsGiveTheScalarLoopsBits) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;
  s.quantize_mm = true;
  s.colour_noise = 4.0;
  std::mt19937_64 rng(11);
  for (const double voxel : {0.0, 0.003}) {
    for (const double max_depth : {3.0, 0.62}) {
      PerceptionConfig fast, reference;
      fast.voxel_leaf_m = reference.voxel_leaf_m = voxel;
      fast.max_depth_m = reference.max_depth_m = max_depth;
      reference.simd_pixels = false;
      Perception a(s.intrinsics, fast), b(s.intrinsics, reference);
      for (int k = 0; k < 4; ++k) {
        const RgbdFrame frame = RenderScene(s, &rng);
        const PerceptionResult ra = a.Process(frame, HintFor(s));
        const PerceptionResult rb = b.Process(frame, HintFor(s));
        const std::string at = "voxel " + std::to_string(voxel) + ", max depth " + std::to_string(max_depth) +
                               ", frame " + std::to_string(k);
        ASSERT_TRUE(rb.object_found) << at << ": " << rb.reason;
        EXPECT_EQ(ra.valid, rb.valid) << at;
        EXPECT_EQ(ra.reason, rb.reason) << at;
        EXPECT_EQ(std::memcmp(ra.plane_cam.data(), rb.plane_cam.data(), sizeof(double) * 4), 0) << at;
        EXPECT_EQ(ra.plane_inliers, rb.plane_inliers) << at;
        EXPECT_EQ(ra.plane_tracked, rb.plane_tracked) << at;
        EXPECT_EQ(ra.table_hull_vertices, rb.table_hull_vertices) << at;
        EXPECT_EQ(ra.crop_points_removed, rb.crop_points_removed) << at;
        EXPECT_EQ(ra.stick_points_removed, rb.stick_points_removed) << at;
        ASSERT_EQ(ra.object_cam.cols(), rb.object_cam.cols()) << at;
        EXPECT_EQ(std::memcmp(ra.object_cam.data(), rb.object_cam.data(), sizeof(double) * 3 * ra.object_cam.cols()),
                  0) << at;
        EXPECT_EQ(ra.object_pixel, rb.object_pixel) << at;
        EXPECT_EQ(ra.marker_found, rb.marker_found) << at;
        EXPECT_EQ(std::memcmp(ra.marker_cam.data(), rb.marker_cam.data(), sizeof(double) * 3), 0) << at;
        EXPECT_EQ(ra.marker_depth_points, rb.marker_depth_points) << at;
        if (voxel == 0) {
          EXPECT_GT(ra.object_pixel.size(), 1000u) << at;
        }
      }
    }
  }
}

// The plane tracked from frame to frame (the default) against every frame from scratch
// (RANSAC + refits, plane_tracking = false) on a sequence of noisy frames: the planes
// agree within 0.02 deg and 0.2 mm (both are least-squares refits on the same pixels,
// from different starting inlier sets), the object clouds within 0.5 % of their points,
// the marker bit for bit (it does not depend on the plane).
TEST(Perception, TrackedPlaneAgreesWithThePlaneFoundFromScratch) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;
  s.quantize_mm = true;
  s.colour_noise = 4.0;
  PerceptionConfig scratch_config;
  scratch_config.plane_tracking = false;
  Perception tracked(s.intrinsics, {}), scratch(s.intrinsics, scratch_config);
  std::mt19937_64 rng(21);
  for (int f = 0; f < 6; ++f) {
    const RgbdFrame frame = RenderScene(s, &rng);
    const PerceptionResult a = tracked.Process(frame, HintFor(s));
    const PerceptionResult b = scratch.Process(frame, HintFor(s));
    ASSERT_TRUE(a.valid && b.valid) << a.reason << " / " << b.reason;
    EXPECT_EQ(a.plane_tracked, f > 0) << "frame " << f;
    EXPECT_FALSE(b.plane_tracked);
    const auto [angle_deg, offset_m] = PlaneError(a.plane_cam, b.plane_cam);
    EXPECT_LT(angle_deg, 0.02) << "frame " << f;
    EXPECT_LT(offset_m, 2e-4) << "frame " << f;
    EXPECT_NEAR(a.object_cam.cols(), b.object_cam.cols(), 0.005 * b.object_cam.cols()) << "frame " << f;
    EXPECT_EQ(a.marker_cam, b.marker_cam);
  }
}

// A frame the tracked plane does not fit (the camera moved 5 cm: refits from the last
// plane keep no inliers, RANSAC finds the table 50 mm away, refused as a jump) loses
// nothing: the next frame from the old view is tracked again, and after Reset() the new
// view's plane is found from scratch, exactly as a fresh instance finds it.
TEST(Perception, LostPlaneTrackRecovers) {
  const SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  ASSERT_TRUE(perception.Process(CleanFrame(), HintFor(s)).plane_found);
  SyntheticScene lifted = s;
  lifted.T_world_cam.translation().z() += 0.05;
  const RgbdFrame lifted_frame = RenderScene(lifted);
  const PerceptionResult lost = perception.Process(lifted_frame);
  EXPECT_FALSE(lost.plane_found);
  EXPECT_FALSE(lost.plane_tracked);
  EXPECT_THAT(lost.reason, HasSubstr("plane jumped"));
  const PerceptionResult back = perception.Process(CleanFrame(), HintFor(s));
  EXPECT_TRUE(back.valid) << back.reason;
  EXPECT_TRUE(back.plane_tracked);
  perception.Reset();
  const PerceptionResult found = perception.Process(lifted_frame);
  Perception fresh(s.intrinsics, {});
  const PerceptionResult reference = fresh.Process(lifted_frame);
  ASSERT_TRUE(found.plane_found) << found.reason;
  EXPECT_FALSE(found.plane_tracked);
  EXPECT_EQ(found.plane_cam, reference.plane_cam);
  EXPECT_EQ(found.object_pixel, reference.object_pixel);
}

TEST(Perception, ResultsDoNotDependOnOpenCvThreadCount) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;
  s.quantize_mm = true;
  s.colour_noise = 4.0;
  std::mt19937_64 rng(11);
  const RgbdFrame frame = RenderScene(s, &rng);
  PerceptionConfig config;
  config.marker_search_radius_px = 0;  // the whole image through OpenCV
  const int default_threads = cv::getNumThreads();
  std::vector<PerceptionResult> results;
  for (int threads : {1, 4}) {
    cv::setNumThreads(threads);
    Perception perception(s.intrinsics, config);
    results.push_back(perception.Process(frame, HintFor(s)));
  }
  cv::setNumThreads(default_threads);
  ASSERT_TRUE(results[0].valid) << results[0].reason;
  EXPECT_EQ(std::memcmp(results[0].marker_cam.data(), results[1].marker_cam.data(), sizeof(double) * 3), 0);
  EXPECT_EQ(std::memcmp(results[0].marker_px.data(), results[1].marker_px.data(), sizeof(double) * 2), 0);
  EXPECT_EQ(results[0].marker_area_px, results[1].marker_area_px);
  EXPECT_EQ(results[0].object_pixel, results[1].object_pixel);
}

TEST(Perception, PlaneJumpIsRefused) {
  SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  ASSERT_TRUE(perception.Process(RenderScene(s), HintFor(s)).plane_found);
  SyntheticScene lifted = s;  // the camera moved 5 cm up: the table seems to jump
  lifted.T_world_cam.translation().z() += 0.05;
  const PerceptionResult r = perception.Process(RenderScene(lifted));
  EXPECT_FALSE(r.plane_found);
  EXPECT_THAT(r.reason, HasSubstr("plane jumped"));
  EXPECT_THAT(r.reason, HasSubstr("50.0 mm"));
  perception.Reset();
  EXPECT_TRUE(perception.Process(RenderScene(lifted)).plane_found);
}

TEST(Perception, VoxelFilterThinsTheObject) {
  const SyntheticScene s = Scene();
  PerceptionConfig config;
  config.voxel_leaf_m = 0.004;
  Perception perception(s.intrinsics, config);
  Perception plain(s.intrinsics, {});
  const PerceptionResult r = perception.Process(CleanFrame(), HintFor(s));
  const PerceptionResult full = plain.Process(CleanFrame(), HintFor(s));
  ASSERT_TRUE(r.object_found) << r.reason;
  EXPECT_LT(r.object_cam.cols(), full.object_cam.cols() / 4);
  EXPECT_GT(r.object_cam.cols(), 500);
  EXPECT_TRUE(r.object_pixel.empty());
}

// The voxel filter against pcl::VoxelGrid on the same object points: the same cubes
// (both index a point by floor(x / leaf) in float) and centroids within 1e-6 m (PCL sums
// in float, we in double).
TEST(Perception, VoxelFilterAgreesWithPclVoxelGrid) {
  SyntheticScene s = Scene();
  s.depth_noise_k = 0.006;
  std::mt19937_64 rng(3);
  const RgbdFrame frame = RenderScene(s, &rng);
  PerceptionConfig config;
  config.voxel_leaf_m = 0.003;
  const PerceptionResult r = Perception(s.intrinsics, config).Process(frame, HintFor(s));
  const PerceptionResult full = Perception(s.intrinsics, {}).Process(frame, HintFor(s));
  ASSERT_TRUE(r.object_found && full.object_found) << r.reason;
  pcl::PointCloud<pcl::PointXYZ>::Ptr points(new pcl::PointCloud<pcl::PointXYZ>);
  for (Eigen::Index k = 0; k < full.object_cam.cols(); ++k) {
    const Eigen::Vector3f p = full.object_cam.col(k).cast<float>();  // exact: float points
    points->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setLeafSize(0.003f, 0.003f, 0.003f);
  grid.setInputCloud(points);
  pcl::PointCloud<pcl::PointXYZ> reference;
  grid.filter(reference);
  ASSERT_EQ(static_cast<size_t>(r.object_cam.cols()), reference.size());
  auto sorted = [](std::vector<Eigen::Vector3d> v) {
    std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) {
      return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
    });
    return v;
  };
  std::vector<Eigen::Vector3d> ours, theirs;
  for (Eigen::Index k = 0; k < r.object_cam.cols(); ++k) ours.push_back(r.object_cam.col(k));
  for (const auto& p : reference) theirs.emplace_back(p.x, p.y, p.z);
  ours = sorted(ours);
  theirs = sorted(theirs);
  double worst = 0;
  for (size_t k = 0; k < ours.size(); ++k) worst = std::max(worst, (ours[k] - theirs[k]).norm());
  EXPECT_LT(worst, 1e-6);
}

TEST(Perception, BadFrameAndBadConfigSayWhat) {
  const SyntheticScene s = Scene();
  Perception perception(s.intrinsics, {});
  RgbdFrame small = CleanFrame();
  small.width = 320;
  PerceptionResult r = perception.Process(small);
  EXPECT_FALSE(r.valid);
  EXPECT_THAT(r.reason, HasSubstr("frame is 320 x 480, the intrinsics expect 640 x 480"));
  RgbdFrame no_depth = CleanFrame();
  no_depth.depth_m.clear();
  no_depth.depth_mm.clear();
  r = perception.Process(no_depth);
  EXPECT_THAT(r.reason, HasSubstr("expected 307200 in one"));

  StickHint bad_hint;
  bad_hint.valid = true;
  bad_hint.direction_cam.setZero();
  r = perception.Process(CleanFrame(), bad_hint);
  EXPECT_FALSE(r.valid);
  EXPECT_THAT(r.reason, HasSubstr("stick hint: expected a finite tip, a non-zero direction"));

  PerceptionConfig config;
  config.plane_subsample = 0;
  config.marker_max_jump_px = -1;
  try {
    Perception p(s.intrinsics, config);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("plane_subsample: expected >= 1, got 0"));
    EXPECT_THAT(e.what(), HasSubstr("marker_max_jump_px: expected > 0 px, got -1"));
  }
}

TEST(PerceptionHelpers, FitPlaneLeastSquaresIsExactOnAPlane) {
  Eigen::Matrix3Xd points(3, 4);
  // z = 0.5 - 0.1 x on a few points: n ~ (0.1, 0, 1)/|.|, d > 0
  points << 0, 1, 0, 1, 0, 0, 1, 1, 0.5, 0.4, 0.5, 0.4;
  const Eigen::Vector4d plane = FitPlaneLeastSquares(points);
  const Eigen::Vector3d n = Eigen::Vector3d(0.1, 0, 1).normalized();
  EXPECT_NEAR(std::abs(plane.head<3>().dot(n)), 1.0, 1e-12);
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(plane.head<3>().dot(points.col(k)) + plane(3), 0, 1e-12);
  EXPECT_GT(plane(3), 0);
  EXPECT_EQ(FitPlaneLeastSquares(points.leftCols(2)), Eigen::Vector4d::Zero());
}

TEST(PerceptionHelpers, ConvexHull2dDropsInteriorAndCollinearPoints) {
  Eigen::Matrix2Xd points(2, 7);
  points << 0, 1, 1, 0, 0.5, 0.5, 1,  //
      0, 0, 1, 1, 0.5, 0, 0.5;
  const std::vector<int> hull = ConvexHull2d(points);
  EXPECT_EQ(hull, (std::vector<int>{0, 1, 2, 3}));  // counter-clockwise from the lowest-left
}

}  // namespace
}  // namespace softservo

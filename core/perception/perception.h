// Perception of one RGB-D frame (paper IV-B; docs/architecture.md, core/perception): the table plane, the
// object's points and the marker that stands for the feature point x_f.
//
// Pipeline of Perception::Process (each stage in perception.cc / marker.cc):
//   1. cloud   depth -> organized pcl::PointCloud<PointXYZ> (width x height, NaN where
//              depth is missing or outside [min_depth_m, max_depth_m]) with the pinhole
//              intrinsics of rgbd.h.
//   2. plane   tracked: the last accepted plane refined on this frame's every
//              plane_subsample-th pixel in u and v (below) and accepted if it keeps enough
//              inliers and does not jump; re-verifying it costs ~0.2 ms where RANSAC costs
//              ~2. Else (first frame, after Reset, lost track, plane_tracking = false)
//              found: RANSAC (pcl::SACSegmentation, SACMODEL_PLANE) on those pixels; PCL's
//              plane model seeds its generator with 12345 when built non-random, and a
//              fresh segmenter is built per frame, so the found plane depends on this
//              frame only. Refined by least squares (smallest eigenvector of the inliers'
//              covariance, double), the inlier gate shrinking to 2.5 x the inliers' RMS
//              distance so that the object's foot does not tilt it, and oriented toward
//              the camera (d > 0). Compared to the last accepted plane: a jump is a
//              failure (the table does not move for an eye-to-hand camera; a jump means
//              RANSAC locked onto something else; Reset() after moving the camera).
//   3. prism   the table region's convex hull: for every image row the leftmost and
//              rightmost table inliers (a row of pixels sees a straight line on the
//              plane, so these two bound the row's inliers on it; the hull of all row
//              extremes is the hull of all inliers), projected onto the plane, hull by
//              Andrew's monotone chain, vertices closer than hull_simplify_m to their
//              neighbours' chord dropped. Candidates: full-resolution pixels with height
//              z (n . K^-1 [u v 1]) + d in (h_min, h_max) = (object_min_height_m,
//              object_max_height_m), from the depth image; kept if their projection onto
//              the plane falls inside that hull (the test of pcl::ExtractPolygonalPrismData,
//              done here on the candidates: ~20x cheaper): what stands on the table, not
//              what is beside it (floor, walls, the robot's base off the table).
//      crop    with a crop box (crop_min_m / crop_max_m, in the box's frame: the camera's
//              pose in it is crop_R_box_cam, crop_t_box_cam; CameraSensing puts it in the
//              control frame), only the candidates inside it are the object's, before the
//              prism's test: what the lab knows is not the object (the wrist, the force
//              sensor, a cable, a hand) is left out by place. The table plane is fitted on
//              the whole image: it needs the table around the object.
//   4. stick   geometric removal with the StickHint: points within stick radius +
//              stick_margin_m of the stick's axis, from stick_tip_margin_m below the tip
//              to stick_length_m above it. Geometry rather than colour because the tool
//              pose is known from the robot's kinematics on the real rig as well as in
//              simulation, it does not depend on the stick's colour or the lighting, and
//              it removes the stick's mixed depth pixels at its silhouette, which have no
//              reliable colour. Without a valid hint nothing is removed.
//   5. voxel   optional (voxel_leaf_m > 0): the centroid of the points in each of
//              pcl::VoxelGrid's cubes (floor(x / leaf) per axis), found by a hash table
//              kept across frames, in the order the cubes are first met.
//   6. marker  colour image: HSV threshold (OpenCV), morphological opening, connected
//              components; the largest component near the previous track (or anywhere
//              when not tracking); sub-pixel centre = centroid of the component's pixels
//              in the opened mask (first image moments). Lifted to 3D with a robust depth: inverse depths of
//              the component's valid pixels, outliers beyond max(3 * 1.4826 MAD,
//              marker_depth_outlier_m) from the median rejected, then 1/z fitted as an
//              affine function of (u, v) (exact for a plane: 1/z = -(n . K^-1 [u v 1]) / d)
//              and evaluated at the centre. On a curved surface of radius R the fit sees
//              the disc's mean sagitta, so the point is ~r^2/(4R) behind the surface along
//              the ray (0.15 mm for r = 6 mm, R = 60 mm); the image centroid of the
//              projected disc differs from the projection of its centre by O(r^2/z) (tens
//              of micrometres at 0.5 m).
//      tracking: found -> track updated. Lost (reason given) when no component, the
//              area is below marker_min_area_px or below marker_min_area_ratio times the
//              tracked area (partly occluded: its centroid would be biased), or (with
//              marker_min_expected_area_ratio > 0) below that ratio times the area a whole
//              disc of marker_radius_m would have on the fitted plane, the nearest
//              component jumped more than marker_max_jump_px, or too few valid depths. A
//              jumped component is accepted as the new track only after it has been seen
//              at the same place (within marker_max_jump_px) in marker_reacquire_frames
//              consecutive frames.
//
// Deterministic: no threads of our own, PCL's RANSAC single-threaded with a fixed seed,
// the plane track a function of the frame sequence,
// OpenCV used per pixel (identical whatever its thread count), components ranked by
// (area, centroid) not by label, sums in a fixed order. Same frame sequence -> bit-
// identical results.
//
// Pure computation: no clocks. Per-stage times are filled only when the caller injects a
// clock (as the loop does).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/perception/rgbd.h"

namespace softservo {

// Parameters of Perception. Units SI; pixel quantities in pixels.
struct PerceptionConfig {
  // --- cloud
  double min_depth_m = 0.1;   // [m] depths outside [min, max] are treated as missing
  double max_depth_m = 3.0;   // [m]
  // The per-pixel loops (the cloud, the heights above the plane) eight pixels at a time,
  // and the prism's point-in-hull test four hull edges at a time, in AVX2 where the CPU
  // has it: each pixel's and edge's operations the same, in the same order, so the same
  // bits (tests/core/perception_test.cc holds the two to the same bits); and the voxel
  // keys' floor by a corrected truncation (the same integers for finite coordinates);
  // false: the scalar loops and std::floor (the reference).
  bool simd_pixels = true;

  // --- table plane
  int plane_subsample = 8;             // [px] stride in u and v of the RANSAC and refit cloud (>= 1)
  double plane_threshold_m = 0.006;    // [m] inlier distance of RANSAC and of the LS refit;
                                       // > 2 x depth noise at the far table (D435 ~3 mm at 0.8 m)
  int plane_max_iterations = 200;      // RANSAC trials (PCL stops earlier at plane_probability)
  double plane_probability = 0.999;    // RANSAC confidence of an outlier-free sample
  int plane_refine_iterations = 3;     // least-squares refits on the inliers (>= 0)
  double plane_refine_sigma = 2.5;     // refit gate = this x RMS inlier distance, clamped to
  double plane_refine_min_gate_m = 0.0005;  // [m] [this, plane_threshold_m]
  double plane_min_inlier_fraction = 0.2;  // inliers / valid subsampled points, else "no plane"
  int plane_min_inliers = 300;         // inliers in the subsampled cloud, else "no plane"
  double max_plane_jump_deg = 5.0;     // [deg] normal change vs the last accepted plane; <= 0: off
  double max_plane_jump_m = 0.02;      // [m] change of d vs the last accepted plane; <= 0: off
  bool plane_tracking = true;          // refit from the last accepted plane, RANSAC only when
                                       // that fails; false: RANSAC every frame (the reference)

  // --- object (points above the table, inside the table's hull)
  double object_min_height_m = 0.005;  // [m] h_min: >= ~2 x depth noise, cuts the object's foot
  double object_max_height_m = 0.4;    // [m] h_max: ignores what is near the camera
  int object_min_points = 200;         // fewer object points -> "no object"
  double hull_simplify_m = 0.002;      // [m] table-hull vertices this close to their neighbours'
                                       // chord are dropped (the hull shrinks by at most this)
  double voxel_leaf_m = 0.0;           // [m] VoxelGrid leaf; 0: off (then object_pixel is filled)
  // the crop box (stage 3): [m] corners in the box's frame (infinite: no bound on that side;
  // all infinite: no crop), and the camera's pose in that frame (p_box = R p_cam + t)
  Eigen::Vector3d crop_min_m = Eigen::Vector3d::Constant(-std::numeric_limits<double>::infinity());
  Eigen::Vector3d crop_max_m = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Matrix3d crop_R_box_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d crop_t_box_cam = Eigen::Vector3d::Zero();  // [m]

  // --- robot stick (geometric removal with StickHint)
  double stick_margin_m = 0.003;       // [m] removed radius = hint radius + margin
  double stick_tip_margin_m = 0.002;   // [m] removal starts this far below the tip
  double stick_length_m = 0.5;         // [m] removal ends this far above the tip

  // --- marker (OpenCV HSV: H in [0, 180), S, V in [0, 255])
  int marker_h_min = 45, marker_h_max = 75;  // hue band (green = 60); h_min > h_max wraps (red)
  int marker_s_min = 120, marker_s_max = 255;
  int marker_v_min = 50, marker_v_max = 255;
  int marker_open_px = 3;              // side of the opening's square kernel; <= 1: off
  int marker_min_area_px = 15;         // smaller components are not the marker
  double marker_min_area_ratio = 0.5;  // area / tracked area below this -> "partly occluded"
  double marker_radius_m = 0.006;      // [m] the marker disc's radius (its expected area)
  // area / the area a whole disc of marker_radius_m would have on the marker's fitted
  // plane below this -> "partly hidden"; 0: off (the default: measured first, its results
  // in docs/findings.md#robustness)
  double marker_min_expected_area_ratio = 0;
  double marker_max_jump_px = 25.0;    // [px] farther from the track -> "jumped"
  int marker_search_radius_px = 80;    // [px] half side of the window searched around the track;
                                       // <= 0: whole image every frame
  int marker_reacquire_frames = 3;     // frames a jumped component must persist to be re-acquired
  int marker_min_depth_points = 8;     // valid depths needed on the marker
  double marker_depth_outlier_m = 0.004;  // [m] minimum outlier gate around the median depth
};

// The robot's stick (the tool) in the camera frame, from the robot's kinematics and the
// camera-to-base transform. The stick is the segment from tip_cam along direction_cam.
struct StickHint {
  bool valid = false;
  Eigen::Vector3d tip_cam = Eigen::Vector3d::Zero();        // [m] tool tip, camera frame
  Eigen::Vector3d direction_cam = Eigen::Vector3d::UnitZ(); // unit, from the tip toward the robot
  double radius = 0.004;                                    // [m]
};

struct PerceptionResult {
  bool valid = false;   // plane, object and marker all found (what the loop needs)
  std::string reason;   // empty when valid; else every failure, "; "-separated

  bool plane_found = false;
  Eigen::Vector4d plane_cam = Eigen::Vector4d::Zero();  // (n, d): n . p + d = 0, |n| = 1, d > 0
                                                        // (n toward the camera), camera frame
  int plane_inliers = 0;        // inliers in the subsampled cloud after refinement
  bool plane_tracked = false;   // refit from the last plane (no RANSAC this frame)
  int table_hull_vertices = 0;  // vertices of the table hull used by the prism

  bool object_found = false;
  Eigen::Matrix3Xd object_cam;        // [m] (3 x num_object) object points, camera frame,
                                      // stick removed, raster order (voxel centroids if voxel_leaf_m > 0)
  std::vector<int32_t> object_pixel;  // (num_object) pixel index v * width + u of each point;
                                      // empty when the voxel filter is on
  int stick_points_removed = 0;       // object points removed as the stick's
  int crop_points_removed = 0;        // points above the table left out by the crop box

  bool marker_found = false;
  std::string marker_reason;                          // why not found (also in reason)
  Eigen::Vector2d marker_px = Eigen::Vector2d::Zero();   // [px] sub-pixel centre (u, v)
  Eigen::Vector3d marker_cam = Eigen::Vector3d::Zero();  // [m] 3-D centre, camera frame
  int marker_area_px = 0;        // pixels of the chosen component (0 if none)
  double marker_expected_area_px = 0;  // a whole disc on the fitted plane (0: not lifted, no plane)
  int marker_depth_points = 0;   // valid depths kept for the marker's depth

  // [ms] per stage (cloud, plane, heights, prism, stick, voxel, marker, total), in order; filled
  // only when Process is given a clock.
  std::vector<std::pair<std::string, double>> stage_ms;
};

using PerceptionClock = std::function<double()>;  // seconds, monotonic; may be empty

// Holds the scratch buffers and the tracking state across frames (marker track, last
// accepted plane). Not thread-safe: one instance per camera.
class Perception {
 public:
  // Throws std::invalid_argument listing every bad intrinsic or config field.
  Perception(const CameraIntrinsics& intrinsics, PerceptionConfig config);
  ~Perception();
  Perception(Perception&&) noexcept;
  Perception& operator=(Perception&&) noexcept;

  // A frame whose size disagrees with the intrinsics, or whose buffers have the wrong
  // length, gives valid = false with the reason (no exception). Depth is read from
  // depth_m, or from depth_mm when depth_m is empty.
  PerceptionResult Process(const RgbdFrame& frame, const StickHint& stick = {},
                           const PerceptionClock& clock = {});

  // Forgets the marker track and the last plane (e.g. after the camera moved).
  void Reset();

  const CameraIntrinsics& intrinsics() const;
  const PerceptionConfig& config() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Least-squares plane through points (3 x n, n >= 3): the centroid and the smallest
// eigenvector of their covariance; oriented so that d = -n . centroid > 0 (toward the
// origin, i.e. the camera) — if the plane passes through the origin, n as the solver gives.
// Returns zero if n < 3.
Eigen::Vector4d FitPlaneLeastSquares(const Eigen::Matrix3Xd& points);

// Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise, no repeated or
// collinear vertices; returns indices into `points` (2 x n). Ties broken by index, so the
// result is deterministic.
std::vector<int> ConvexHull2d(const Eigen::Matrix2Xd& points);

}  // namespace softservo

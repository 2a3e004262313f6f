// Perception of one RGB-D frame: cloud, table plane, prism, stick, voxel (stages 1-5
// of perception.h); the marker (stage 6) is in marker.cc.
#include "core/perception/perception.h"

#include <pcl/ModelCoefficients.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "core/perception/marker.h"
#include "core/util/cpu.h"

#if defined(__x86_64__)
#include <immintrin.h>
#define SOFTSERVO_TARGET_AVX2 __attribute__((target("avx2")))
#endif

namespace softservo {

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string Fmt(const char* format, double a, double b = 0, double c = 0, double d = 0) {
  char buffer[256];
  std::snprintf(buffer, sizeof(buffer), format, a, b, c, d);
  return buffer;
}

void AddReason(std::string& reason, const std::string& what) {
  if (!reason.empty()) reason += "; ";
  reason += what;
}

std::string ValidateConfig(const CameraIntrinsics& K, const PerceptionConfig& c) {
  std::string errors;
  auto check = [&](bool ok, const std::string& what) {
    if (!ok) AddReason(errors, what);
  };
  check(K.width > 0 && K.height > 0,
        Fmt("intrinsics: expected width, height > 0, got %.0f x %.0f", K.width, K.height));
  check(K.fx > 0 && K.fy > 0 && std::isfinite(K.fx) && std::isfinite(K.fy),
        Fmt("intrinsics: expected fx, fy > 0, got %g, %g", K.fx, K.fy));
  check(std::isfinite(K.cx) && std::isfinite(K.cy), "intrinsics: cx, cy must be finite");
  check(c.min_depth_m >= 0 && c.max_depth_m > c.min_depth_m,
        Fmt("min_depth_m, max_depth_m: expected 0 <= min < max, got %g, %g", c.min_depth_m,
            c.max_depth_m));
  check(c.plane_subsample >= 1, Fmt("plane_subsample: expected >= 1, got %.0f", c.plane_subsample));
  check(c.plane_threshold_m > 0,
        Fmt("plane_threshold_m: expected > 0 m, got %g", c.plane_threshold_m));
  check(c.plane_max_iterations >= 1,
        Fmt("plane_max_iterations: expected >= 1, got %.0f", c.plane_max_iterations));
  check(c.plane_probability > 0 && c.plane_probability < 1,
        Fmt("plane_probability: expected in (0, 1), got %g", c.plane_probability));
  check(c.plane_refine_iterations >= 0,
        Fmt("plane_refine_iterations: expected >= 0, got %.0f", c.plane_refine_iterations));
  check(c.plane_refine_sigma > 0 && c.plane_refine_min_gate_m > 0,
        Fmt("plane_refine_sigma, plane_refine_min_gate_m: expected > 0, got %g, %g",
            c.plane_refine_sigma, c.plane_refine_min_gate_m));
  check(c.plane_min_inlier_fraction >= 0 && c.plane_min_inlier_fraction <= 1,
        Fmt("plane_min_inlier_fraction: expected in [0, 1], got %g", c.plane_min_inlier_fraction));
  check(c.plane_min_inliers >= 3,
        Fmt("plane_min_inliers: expected >= 3, got %.0f", c.plane_min_inliers));
  check(c.object_min_height_m >= 0 && c.object_max_height_m > c.object_min_height_m,
        Fmt("object_min_height_m, object_max_height_m: expected 0 <= min < max, got %g, %g",
            c.object_min_height_m, c.object_max_height_m));
  check(c.hull_simplify_m >= 0, Fmt("hull_simplify_m: expected >= 0 m, got %g", c.hull_simplify_m));
  check(c.object_min_points >= 1,
        Fmt("object_min_points: expected >= 1, got %.0f", c.object_min_points));
  check(c.voxel_leaf_m >= 0, Fmt("voxel_leaf_m: expected >= 0 m, got %g", c.voxel_leaf_m));
  for (int i = 0; i < 3; ++i)
    check(c.crop_min_m[i] < c.crop_max_m[i] && !std::isnan(c.crop_min_m[i]) && !std::isnan(c.crop_max_m[i]),
          Fmt("crop_min_m, crop_max_m: expected min < max on every axis, got %g, %g", c.crop_min_m[i], c.crop_max_m[i]));
  check(c.crop_R_box_cam.allFinite() && c.crop_t_box_cam.allFinite() &&
            (c.crop_R_box_cam.transpose() * c.crop_R_box_cam - Eigen::Matrix3d::Identity()).norm() < 1e-6,
        Fmt("crop_R_box_cam, crop_t_box_cam: expected a rotation and a finite translation, got |R^T R - I| = %g",
            (c.crop_R_box_cam.transpose() * c.crop_R_box_cam - Eigen::Matrix3d::Identity()).norm()));
  check(c.stick_margin_m >= 0 && c.stick_tip_margin_m >= 0 && c.stick_length_m > 0,
        Fmt("stick_margin_m, stick_tip_margin_m >= 0 and stick_length_m > 0 expected, got %g, %g, %g",
            c.stick_margin_m, c.stick_tip_margin_m, c.stick_length_m));
  check(c.marker_h_min >= 0 && c.marker_h_min <= 180 && c.marker_h_max >= 0 && c.marker_h_max <= 180,
        Fmt("marker_h_min, marker_h_max: expected in [0, 180], got %.0f, %.0f", c.marker_h_min,
            c.marker_h_max));
  check(c.marker_s_min >= 0 && c.marker_s_min <= c.marker_s_max && c.marker_s_max <= 255,
        Fmt("marker_s_min, marker_s_max: expected 0 <= min <= max <= 255, got %.0f, %.0f",
            c.marker_s_min, c.marker_s_max));
  check(c.marker_v_min >= 0 && c.marker_v_min <= c.marker_v_max && c.marker_v_max <= 255,
        Fmt("marker_v_min, marker_v_max: expected 0 <= min <= max <= 255, got %.0f, %.0f",
            c.marker_v_min, c.marker_v_max));
  check(c.marker_min_area_px >= 1,
        Fmt("marker_min_area_px: expected >= 1, got %.0f", c.marker_min_area_px));
  check(c.marker_min_area_ratio >= 0 && c.marker_min_area_ratio <= 1,
        Fmt("marker_min_area_ratio: expected in [0, 1], got %g", c.marker_min_area_ratio));
  check(c.marker_radius_m > 0, Fmt("marker_radius_m: expected > 0 m, got %g", c.marker_radius_m));
  check(c.marker_min_expected_area_ratio >= 0 && c.marker_min_expected_area_ratio <= 1,
        Fmt("marker_min_expected_area_ratio: expected in [0, 1], got %g", c.marker_min_expected_area_ratio));
  check(c.marker_max_jump_px > 0,
        Fmt("marker_max_jump_px: expected > 0 px, got %g", c.marker_max_jump_px));
  check(c.marker_reacquire_frames >= 1,
        Fmt("marker_reacquire_frames: expected >= 1, got %.0f", c.marker_reacquire_frames));
  check(c.marker_min_depth_points >= 1,
        Fmt("marker_min_depth_points: expected >= 1, got %.0f", c.marker_min_depth_points));
  check(c.marker_depth_outlier_m > 0,
        Fmt("marker_depth_outlier_m: expected > 0 m, got %g", c.marker_depth_outlier_m));
  return errors;
}

// Orthonormal basis (e1, e2) of the plane with normal n.
void PlaneBasis(const Eigen::Vector3d& n, Eigen::Vector3d& e1, Eigen::Vector3d& e2) {
  Eigen::Index axis;
  n.cwiseAbs().minCoeff(&axis);
  e1 = n.cross(Eigen::Vector3d::Unit(axis)).normalized();
  e2 = n.cross(e1);
}

#if defined(__x86_64__)
static_assert(sizeof(pcl::PointXYZ) == 4 * sizeof(float), "PointXYZ: x, y, z and the padding float");

// BuildCloud's loop over pixels [0, w) of one row, eight at a time (w % 8 left to the
// caller): z = depth, valid if min_z <= z <= max_z (false for NaN), p = (rx z, ry z, z, 1)
// and depth_z = z, else both NaN. The same float operations per pixel as the scalar loop;
// the point's fourth float is written 1, which PointXYZ's constructor put there and the
// scalar loop leaves. Returns the valid count and how many pixels it did.
SOFTSERVO_TARGET_AVX2 int CloudRowAvx2(const float* depth, const float* ray_x, float ray_y, float min_z,
                                       float max_z, int w, pcl::PointXYZ* points, float* depth_z, int& done) {
  const __m256 nan = _mm256_set1_ps(std::numeric_limits<float>::quiet_NaN());
  const __m256 lo = _mm256_set1_ps(min_z), hi = _mm256_set1_ps(max_z), ry = _mm256_set1_ps(ray_y);
  const __m256 one = _mm256_set1_ps(1.0f);
  int valid = 0, u = 0;
  for (; u + 8 <= w; u += 8) {
    const __m256 z = _mm256_loadu_ps(depth + u);
    const __m256 ok = _mm256_and_ps(_mm256_cmp_ps(z, lo, _CMP_GE_OQ), _mm256_cmp_ps(z, hi, _CMP_LE_OQ));
    valid += std::popcount(static_cast<unsigned>(_mm256_movemask_ps(ok)));
    const __m256 x = _mm256_blendv_ps(nan, _mm256_mul_ps(_mm256_loadu_ps(ray_x + u), z), ok);
    const __m256 y = _mm256_blendv_ps(nan, _mm256_mul_ps(ry, z), ok);
    const __m256 zz = _mm256_blendv_ps(nan, z, ok);
    _mm256_storeu_ps(depth_z + u, zz);
    // (x, y, z, 1) per pixel: a 4 x 4 transpose in each 128-bit half
    const __m256 t0 = _mm256_unpacklo_ps(x, y), t1 = _mm256_unpackhi_ps(x, y);
    const __m256 t2 = _mm256_unpacklo_ps(zz, one), t3 = _mm256_unpackhi_ps(zz, one);
    const __m256 p0 = _mm256_shuffle_ps(t0, t2, 0x44), p1 = _mm256_shuffle_ps(t0, t2, 0xEE);
    const __m256 p2 = _mm256_shuffle_ps(t1, t3, 0x44), p3 = _mm256_shuffle_ps(t1, t3, 0xEE);
    float* out = reinterpret_cast<float*>(points + u);
    _mm256_storeu_ps(out, _mm256_permute2f128_ps(p0, p1, 0x20));       // pixels 0, 1
    _mm256_storeu_ps(out + 8, _mm256_permute2f128_ps(p2, p3, 0x20));   // 2, 3
    _mm256_storeu_ps(out + 16, _mm256_permute2f128_ps(p0, p1, 0x31));  // 4, 5
    _mm256_storeu_ps(out + 24, _mm256_permute2f128_ps(p2, p3, 0x31));  // 6, 7
  }
  done = u;
  return valid;
}

// FindCandidatesAndHull's loop over pixels [0, w) of one row, eight at a time (w % 8 left
// to the caller): height = z (nx rx + row_term) + df in the scalar loop's order; the first
// and last u with |height| < thr, and the candidates (h_min < height < h_max) in
// ascending u. Returns how many pixels it did.
SOFTSERVO_TARGET_AVX2 int HeightsRowAvx2(const float* row, const float* ray_x, float nx, float row_term, float df,
                                         float thr, float h_min, float h_max, int w, int base, int& first, int& last,
                                         pcl::Indices& candidates) {
  const __m256 vnx = _mm256_set1_ps(nx), vrt = _mm256_set1_ps(row_term), vdf = _mm256_set1_ps(df);
  const __m256 vthr = _mm256_set1_ps(thr), vnthr = _mm256_set1_ps(-thr);
  const __m256 vmin = _mm256_set1_ps(h_min), vmax = _mm256_set1_ps(h_max);
  int u = 0;
  for (; u + 8 <= w; u += 8) {
    const __m256 height = _mm256_add_ps(
        _mm256_mul_ps(_mm256_loadu_ps(row + u), _mm256_add_ps(_mm256_mul_ps(vnx, _mm256_loadu_ps(ray_x + u)), vrt)),
        vdf);
    const unsigned table = static_cast<unsigned>(_mm256_movemask_ps(
        _mm256_and_ps(_mm256_cmp_ps(height, vthr, _CMP_LT_OQ), _mm256_cmp_ps(height, vnthr, _CMP_GT_OQ))));
    unsigned above = static_cast<unsigned>(_mm256_movemask_ps(
        _mm256_and_ps(_mm256_cmp_ps(height, vmin, _CMP_GT_OQ), _mm256_cmp_ps(height, vmax, _CMP_LT_OQ))));
    if (table) {
      if (first < 0) first = u + std::countr_zero(table);
      last = u + 31 - std::countl_zero(table);
    }
    for (; above; above &= above - 1) candidates.push_back(base + u + std::countr_zero(above));
  }
  return u;
}

// RunPrism's point-in-hull test of the projection (a, b), four edges at a time: edge k
// starts at (x0[k], y0[k]) and runs by (dx[k], dy[k]) (the scalar test's p1 - p0), padded
// to a multiple of 4 with zero edges (0 >= 0: inside). The scalar test's expression per
// edge, (dx (b - y0) - dy (a - x0)) >= 0, in the same order; inside if it holds on every
// edge (the scalar loop stops at the first that fails: the same answer).
SOFTSERVO_TARGET_AVX2 bool InsideHullAvx2(double a, double b, const double* x0, const double* y0, const double* dx,
                                          const double* dy, int padded) {
  const __m256d va = _mm256_set1_pd(a), vb = _mm256_set1_pd(b), zero = _mm256_setzero_pd();
  for (int k = 0; k < padded; k += 4) {
    const __m256d t = _mm256_sub_pd(_mm256_mul_pd(_mm256_loadu_pd(dx + k), _mm256_sub_pd(vb, _mm256_loadu_pd(y0 + k))),
                                    _mm256_mul_pd(_mm256_loadu_pd(dy + k), _mm256_sub_pd(va, _mm256_loadu_pd(x0 + k))));
    if (_mm256_movemask_pd(_mm256_cmp_pd(t, zero, _CMP_GE_OQ)) != 0xF) return false;
  }
  return true;
}
#endif

}  // namespace

Eigen::Vector4d FitPlaneLeastSquares(const Eigen::Matrix3Xd& points) {
  const Eigen::Index n = points.cols();
  if (n < 3) return Eigen::Vector4d::Zero();
  const Eigen::Vector3d centroid = points.rowwise().sum() / static_cast<double>(n);
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d q = points.col(i) - centroid;
    cov += q * q.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Vector3d normal = eig.eigenvectors().col(0);  // smallest eigenvalue first
  double d = -normal.dot(centroid);
  if (d < 0) {
    normal = -normal;
    d = -d;
  }
  return {normal.x(), normal.y(), normal.z(), d};
}

std::vector<int> ConvexHull2d(const Eigen::Matrix2Xd& points) {
  const int n = static_cast<int>(points.cols());
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    if (points(0, a) != points(0, b)) return points(0, a) < points(0, b);
    if (points(1, a) != points(1, b)) return points(1, a) < points(1, b);
    return a < b;
  });
  // drop exact duplicates
  order.erase(std::unique(order.begin(), order.end(),
                          [&](int a, int b) { return points.col(a) == points.col(b); }),
              order.end());
  if (order.size() < 3) return order;
  auto cross = [&](int o, int a, int b) {
    return (points(0, a) - points(0, o)) * (points(1, b) - points(1, o)) -
           (points(1, a) - points(1, o)) * (points(0, b) - points(0, o));
  };
  std::vector<int> hull(2 * order.size());
  size_t k = 0;
  for (int i : order) {  // lower chain
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], i) <= 0) --k;
    hull[k++] = i;
  }
  for (size_t j = order.size() - 1, lower = k + 1; j-- > 0;) {  // upper chain
    const int i = order[j];
    while (k >= lower && cross(hull[k - 2], hull[k - 1], i) <= 0) --k;
    hull[k++] = i;
  }
  hull.resize(k - 1);  // the last point repeats the first
  return hull;
}

struct Perception::Impl {
  CameraIntrinsics intrinsics;
  PerceptionConfig config;

  // tracking state
  bool has_plane = false;
  Eigen::Vector4d last_plane = Eigen::Vector4d::Zero();
  internal::MarkerTrack track;

  // scratch
  std::vector<float> ray_x, ray_y;  // (u - cx)/fx per column, (v - cy)/fy per row
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud{new pcl::PointCloud<pcl::PointXYZ>};
  std::vector<float> depth_z;        // (width * height) [m] valid depth, NaN otherwise
  pcl::PointCloud<pcl::PointXYZ>::Ptr subsampled{new pcl::PointCloud<pcl::PointXYZ>};  // RANSAC input
  pcl::IndicesPtr candidates{new pcl::Indices};
  Eigen::Matrix3Xd refit_points;     // plane refit inliers
  Eigen::Vector3d hull_e1, hull_e2;  // the plane's basis of the hull's coordinates
  Eigen::Matrix2Xd hull_flat;        // table hull, counter-clockwise, plane coordinates
  std::vector<double> edge_x0, edge_y0, edge_dx, edge_dy;  // its edges for InsideHullAvx2
  std::vector<uint64_t> voxel_keys;  // open-addressing table of the voxel filter (kEmpty: free)
  std::vector<int32_t> voxel_slot;   // voxel index of each used key
  std::vector<size_t> voxel_used;    // table positions used this frame
  std::vector<Eigen::Vector4d> voxel_sum;  // per voxel: sum of x, y, z and the count
  std::vector<int> row_min_u, row_max_u;
  internal::MarkerDetector marker;

  PerceptionResult Process(const RgbdFrame& frame, const StickHint& stick,
                           const PerceptionClock& clock);
  // stages; each returns false with a reason in `result`
  int BuildCloud(const RgbdFrame& frame);
  bool FitPlane(PerceptionResult& result);
  bool RansacPlane(Eigen::Vector4d& plane, PerceptionResult& result);
  int RefinePlane(Eigen::Vector4d& plane);
  std::string PlaneJump(const Eigen::Vector4d& plane) const;
  void VoxelCentroids(const pcl::Indices& object, Eigen::Matrix3Xd& centroids);
  bool FindCandidatesAndHull(PerceptionResult& result);
  void RunPrism(pcl::Indices& object, int& cropped);
  bool RemoveStick(const StickHint& stick, pcl::Indices& object, PerceptionResult& result);
};

// Stage 1: organized cloud; returns the number of valid pixels.
int Perception::Impl::BuildCloud(const RgbdFrame& frame) {
  const int w = intrinsics.width, h = intrinsics.height;
  const bool metres = !frame.depth_m.empty();
  const float min_z = static_cast<float>(config.min_depth_m);
  const float max_z = static_cast<float>(config.max_depth_m);
  constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
  int valid = 0;
#if defined(__x86_64__)
  const bool simd = config.simd_pixels && metres && CpuHasAvx2();
#endif
  for (int v = 0; v < h; ++v) {
    int u0 = 0;
#if defined(__x86_64__)
    if (simd) {
      const size_t row = static_cast<size_t>(v) * w;
      valid += CloudRowAvx2(frame.depth_m.data() + row, ray_x.data(), ray_y[v], min_z, max_z, w,
                            &(*cloud)[row], depth_z.data() + row, u0);
    }
#endif
    for (int u = u0; u < w; ++u) {
      const size_t i = static_cast<size_t>(v) * w + u;
      const float z = metres ? frame.depth_m[i]
                             : (frame.depth_mm[i] == 0 ? kNaN : 0.001f * frame.depth_mm[i]);
      pcl::PointXYZ& p = (*cloud)[i];
      if (z >= min_z && z <= max_z) {  // false for NaN
        p.x = ray_x[u] * z;
        p.y = ray_y[v] * z;
        p.z = z;
        depth_z[i] = z;
        ++valid;
      } else {
        p.x = p.y = p.z = kNaN;
        depth_z[i] = kNaN;
      }
    }
  }
  return valid;
}

// Stage 2a: RANSAC on the subsampled cloud; false (with the reason) if it finds no plane.
bool Perception::Impl::RansacPlane(Eigen::Vector4d& plane, PerceptionResult& result) {
  // a fresh segmenter per frame: its plane model seeds its generator with 12345
  pcl::SACSegmentation<pcl::PointXYZ> seg(/*random=*/false);
  seg.setOptimizeCoefficients(false);  // refined below, in double
  seg.setModelType(pcl::SACMODEL_PLANE);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setDistanceThreshold(config.plane_threshold_m);
  seg.setMaxIterations(config.plane_max_iterations);
  seg.setProbability(config.plane_probability);
  seg.setNumberOfThreads(-1);  // no OpenMP: deterministic
  seg.setInputCloud(subsampled);
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  seg.segment(inliers, coefficients);
  if (coefficients.values.size() != 4 ||
      static_cast<int>(inliers.indices.size()) < config.plane_min_inliers) {
    AddReason(result.reason, Fmt("no plane: RANSAC found %.0f inliers of %.0f points (need >= %.0f)",
                                 inliers.indices.size(), subsampled->size(), config.plane_min_inliers));
    return false;
  }
  plane = Eigen::Vector4d(coefficients.values[0], coefficients.values[1], coefficients.values[2],
                          coefficients.values[3]);
  plane /= plane.head<3>().norm();
  if (plane(3) < 0) plane = -plane;
  return true;
}

// Stage 2b: least-squares refits of `plane` on the subsampled points within the gate
// (plane_threshold_m at first, then refine_sigma x the inliers' RMS distance, so the
// refit does not lean on the object's foot, the points just above the table). Returns
// the final inlier count.
int Perception::Impl::RefinePlane(Eigen::Vector4d& plane) {
  refit_points.resize(3, static_cast<Eigen::Index>(subsampled->size()));
  int n_in = 0;
  double sum_sq = 0;
  auto gather = [&](const Eigen::Vector4d& pl, double gate) {
    n_in = 0;
    sum_sq = 0;
    for (const pcl::PointXYZ& q : *subsampled) {
      const Eigen::Vector3d p = q.getVector3fMap().cast<double>();
      const double dist = pl.head<3>().dot(p) + pl(3);
      if (std::abs(dist) < gate) {
        refit_points.col(n_in++) = p;
        sum_sq += dist * dist;
      }
    }
  };
  gather(plane, config.plane_threshold_m);
  for (int it = 0; it < config.plane_refine_iterations && n_in >= 3; ++it) {
    const double rms = std::sqrt(sum_sq / n_in);
    plane = FitPlaneLeastSquares(refit_points.leftCols(n_in));
    gather(plane, std::clamp(config.plane_refine_sigma * rms, config.plane_refine_min_gate_m,
                             config.plane_threshold_m));
  }
  return n_in;
}

// Empty if `plane` is within the jump limits of the last accepted plane (or there is
// none), else by how much it jumped.
std::string Perception::Impl::PlaneJump(const Eigen::Vector4d& plane) const {
  if (!has_plane) return {};
  const double cos_angle = std::clamp(plane.head<3>().dot(last_plane.head<3>()), -1.0, 1.0);
  const double angle_deg = std::acos(cos_angle) * 180.0 / kPi;
  const double offset_m = std::abs(plane(3) - last_plane(3));
  if ((config.max_plane_jump_deg > 0 && angle_deg > config.max_plane_jump_deg) ||
      (config.max_plane_jump_m > 0 && offset_m > config.max_plane_jump_m)) {
    return Fmt("plane jumped %.2f deg, %.1f mm from the last frame's (limits %.2f deg, %.1f mm)", angle_deg,
               1e3 * offset_m, config.max_plane_jump_deg, 1e3 * config.max_plane_jump_m);
  }
  return {};
}

// Stage 2: the plane tracked from the last accepted one (refits from it, accepted if
// supported and not jumped), else found by RANSAC and refined; jump check.
bool Perception::Impl::FitPlane(PerceptionResult& result) {
  const int w = intrinsics.width, h = intrinsics.height, s = config.plane_subsample;
  // a compact copy: RANSAC visits every point once per trial, cache-friendly this way
  subsampled->clear();
  for (int v = s / 2; v < h; v += s) {
    for (int u = s / 2; u < w; u += s) {
      const pcl::PointXYZ& p = (*cloud)[static_cast<size_t>(v) * w + u];
      if (std::isfinite(p.z)) subsampled->push_back(p);
    }
  }
  const int n_sub = static_cast<int>(subsampled->size());
  if (n_sub < config.plane_min_inliers) {
    AddReason(result.reason, Fmt("no plane: %.0f valid depths in the subsampled cloud (need >= %.0f)",
                                 n_sub, config.plane_min_inliers));
    return false;
  }
  auto supported = [&](int n_in) {
    return n_in >= config.plane_min_inliers && n_in >= config.plane_min_inlier_fraction * n_sub;
  };
  Eigen::Vector4d plane = last_plane;
  int n_in = 0;
  result.plane_tracked = config.plane_tracking && has_plane;
  if (result.plane_tracked) {
    n_in = RefinePlane(plane);
    result.plane_tracked = supported(n_in) && PlaneJump(plane).empty();
  }
  if (!result.plane_tracked) {  // (re-)found from this frame alone
    if (!RansacPlane(plane, result)) return false;
    n_in = RefinePlane(plane);
  }
  result.plane_inliers = n_in;
  if (!supported(n_in)) {
    AddReason(result.reason,
              Fmt("no plane: %.0f inliers of %.0f valid subsampled points (need >= %.0f and >= %.2f of them)",
                  n_in, n_sub, config.plane_min_inliers, config.plane_min_inlier_fraction));
    return false;
  }
  if (const std::string jump = PlaneJump(plane); !jump.empty()) {
    AddReason(result.reason, jump);
    return false;
  }
  result.plane_cam = plane;
  result.plane_found = true;
  return true;
}

// Stage 3a: candidates above the plane (full resolution) and the table hull.
bool Perception::Impl::FindCandidatesAndHull(PerceptionResult& result) {
  const int w = intrinsics.width, h = intrinsics.height;
  const Eigen::Vector3d n = result.plane_cam.head<3>();
  const double d = result.plane_cam(3);
  const double thr = config.plane_threshold_m;
  const double h_min = config.object_min_height_m, h_max = config.object_max_height_m;
  candidates->clear();
  row_min_u.assign(h, -1);
  row_max_u.assign(h, -1);
  // heights in float (the cloud's precision); NaN points fail every comparison
  const float nx = static_cast<float>(n.x()), ny = static_cast<float>(n.y()),
              nz = static_cast<float>(n.z()), df = static_cast<float>(d);
  const float thr_f = static_cast<float>(thr), h_min_f = static_cast<float>(h_min),
              h_max_f = static_cast<float>(h_max);
  // height = n . (z ray(u, v)) + d = z (nx rx(u) + ny ry(v) + nz) + d, from the depth
  // image (a quarter of the cloud's bytes)
#if defined(__x86_64__)
  const bool simd = config.simd_pixels && CpuHasAvx2();
#endif
  for (int v = 0; v < h; ++v) {
    const float* row = &depth_z[static_cast<size_t>(v) * w];
    const float row_term = ny * ray_y[v] + nz;
    int first = -1, last = -1;
    int u0 = 0;
#if defined(__x86_64__)
    if (simd)
      u0 = HeightsRowAvx2(row, ray_x.data(), nx, row_term, df, thr_f, h_min_f, h_max_f, w, v * w, first, last,
                          *candidates);
#endif
    for (int u = u0; u < w; ++u) {
      const float height = row[u] * (nx * ray_x[u] + row_term) + df;  // toward the camera
      if (height < thr_f && height > -thr_f) {
        if (first < 0) first = u;
        last = u;
      }
      if (height > h_min_f && height < h_max_f) candidates->push_back(v * w + u);
    }
    row_min_u[v] = first;
    row_max_u[v] = last;
  }
  // row extremes of the table inliers, on the plane, in plane coordinates
  Eigen::Vector3d e1, e2;
  PlaneBasis(n, e1, e2);
  std::vector<Eigen::Vector3d> extremes;
  for (int v = 0; v < h; ++v) {
    if (row_min_u[v] < 0) continue;
    for (int u : {row_min_u[v], row_max_u[v]}) {
      const Eigen::Vector3d p = (*cloud)[v * w + u].getVector3fMap().cast<double>();
      extremes.push_back(p - (n.dot(p) + d) * n);
      if (row_min_u[v] == row_max_u[v]) break;
    }
  }
  Eigen::Matrix2Xd flat(2, extremes.size());
  for (size_t k = 0; k < extremes.size(); ++k) flat.col(k) << e1.dot(extremes[k]), e2.dot(extremes[k]);
  std::vector<int> hull_index = ConvexHull2d(flat);
  // drop vertices within hull_simplify_m of the chord of their neighbours: the polygon
  // loses slivers that thin, and the prism's point-in-polygon test gets cheaper
  for (bool changed = true; changed && hull_index.size() > 3;) {
    changed = false;
    for (size_t k = 0; k < hull_index.size() && hull_index.size() > 3; ++k) {
      const Eigen::Vector2d a = flat.col(hull_index[(k + hull_index.size() - 1) % hull_index.size()]);
      const Eigen::Vector2d b = flat.col(hull_index[k]);
      const Eigen::Vector2d c = flat.col(hull_index[(k + 1) % hull_index.size()]);
      const Eigen::Vector2d ac = c - a, ab = b - a;
      const double chord = ac.norm();
      if (chord > 0 && std::abs(ac.x() * ab.y() - ac.y() * ab.x()) / chord < config.hull_simplify_m) {
        hull_index.erase(hull_index.begin() + static_cast<std::ptrdiff_t>(k));
        changed = true;
        --k;
      }
    }
  }
  result.table_hull_vertices = static_cast<int>(hull_index.size());
  if (hull_index.size() < 3) {
    AddReason(result.reason, Fmt("no table hull: %.0f hull vertices from the plane's inliers",
                                 hull_index.size()));
    return false;
  }
  hull_e1 = e1;
  hull_e2 = e2;
  hull_flat.resize(2, static_cast<Eigen::Index>(hull_index.size()));
  for (size_t k = 0; k < hull_index.size(); ++k) hull_flat.col(static_cast<Eigen::Index>(k)) = flat.col(hull_index[k]);
  return true;
}

// Stage 3b: the prism over the candidates (whose heights are in (h_min, h_max)): those
// inside the crop box (when there is one; `cropped` counts the others) whose projection
// onto the plane falls inside the table hull (on or left of every counter-clockwise edge).
void Perception::Impl::RunPrism(pcl::Indices& object, int& cropped) {
  object.clear();
  cropped = 0;
  const Eigen::Index m = hull_flat.cols();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const bool crop = (config.crop_min_m.array() > -kInf).any() || (config.crop_max_m.array() < kInf).any();
#if defined(__x86_64__)
  const bool simd = config.simd_pixels && CpuHasAvx2();
  const int padded = static_cast<int>((m + 3) / 4 * 4);
  if (simd) {
    for (std::vector<double>* e : {&edge_x0, &edge_y0, &edge_dx, &edge_dy}) e->assign(padded, 0.0);
    for (Eigen::Index k = 0; k < m; ++k) {
      const Eigen::Vector2d p0 = hull_flat.col(k), p1 = hull_flat.col((k + 1) % m);
      edge_x0[k] = p0.x();
      edge_y0[k] = p0.y();
      edge_dx[k] = p1.x() - p0.x();
      edge_dy[k] = p1.y() - p0.y();
    }
  }
#endif
  for (const int index : *candidates) {
    const Eigen::Vector3d p = (*cloud)[index].getVector3fMap().cast<double>();
    if (crop) {
      const Eigen::Vector3d q = config.crop_R_box_cam * p + config.crop_t_box_cam;
      if ((q.array() < config.crop_min_m.array()).any() || (q.array() > config.crop_max_m.array()).any()) {
        ++cropped;
        continue;
      }
    }
    const double a = hull_e1.dot(p), b = hull_e2.dot(p);  // e1, e2 _|_ n: the projection's coordinates
#if defined(__x86_64__)
    if (simd) {
      if (InsideHullAvx2(a, b, edge_x0.data(), edge_y0.data(), edge_dx.data(), edge_dy.data(), padded))
        object.push_back(index);
      continue;
    }
#endif
    bool inside = true;
    for (Eigen::Index k = 0; k < m && inside; ++k) {
      const Eigen::Vector2d p0 = hull_flat.col(k), p1 = hull_flat.col((k + 1) % m);
      inside = (p1.x() - p0.x()) * (b - p0.y()) - (p1.y() - p0.y()) * (a - p0.x()) >= 0;
    }
    if (inside) object.push_back(index);
  }
}

// Stage 5: the centroids of the object's points per voxel_leaf_m cube (the cubes of
// pcl::VoxelGrid: index floor(x / leaf) per axis, in float), in the order the voxels are
// first met (raster order), sums in double in that order. An open-addressing hash table
// (kept across frames, cleared by the positions used) finds a point's voxel in O(1).
void Perception::Impl::VoxelCentroids(const pcl::Indices& object, Eigen::Matrix3Xd& centroids) {
  constexpr uint64_t kEmpty = ~uint64_t{0};
  size_t capacity = 1024;
  while (capacity < 2 * object.size()) capacity *= 2;
  if (voxel_keys.size() < capacity) {
    voxel_keys.assign(capacity, kEmpty);
    voxel_slot.assign(capacity, -1);
  }
  const size_t mask = voxel_keys.size() - 1;
  const int shift = 64 - std::countr_zero(voxel_keys.size());
  const float inverse_leaf = 1.0f / static_cast<float>(config.voxel_leaf_m);
  // floor(v) as an integer: std::floor (the reference, simd_pixels false), or the
  // truncation corrected by one below a negative non-integer (fast): the same integer for
  // every finite v within +-2^63 (a float of magnitude >= 2^24 is an integer, so the
  // truncation is exact there; below it the truncated integer converts back exactly)
  const bool fast_floor = config.simd_pixels;
  auto floor_int = [fast_floor](float v) -> int64_t {
    if (!fast_floor) return static_cast<int64_t>(std::floor(v));
    const int64_t t = static_cast<int64_t>(v);
    return t - static_cast<int64_t>(static_cast<float>(t) > v);
  };
  voxel_sum.clear();
  voxel_used.clear();
  for (const int index : object) {
    const pcl::PointXYZ& q = (*cloud)[index];
    uint64_t key = 0;
    for (const float c : {q.x, q.y, q.z}) {  // 21 bits per axis: +-2^20 voxels
      key = (key << 21) | static_cast<uint64_t>(floor_int(c * inverse_leaf) + (1 << 20));
    }
    size_t at = static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> shift);
    while (voxel_keys[at] != kEmpty && voxel_keys[at] != key) at = (at + 1) & mask;
    if (voxel_keys[at] == kEmpty) {
      voxel_keys[at] = key;
      voxel_slot[at] = static_cast<int32_t>(voxel_sum.size());
      voxel_used.push_back(at);
      voxel_sum.emplace_back(Eigen::Vector4d::Zero());
    }
    voxel_sum[voxel_slot[at]] += Eigen::Vector4d(q.x, q.y, q.z, 1.0);
  }
  centroids.resize(3, static_cast<Eigen::Index>(voxel_sum.size()));
  for (size_t k = 0; k < voxel_sum.size(); ++k) {
    centroids.col(static_cast<Eigen::Index>(k)) = voxel_sum[k].head<3>() / voxel_sum[k](3);
  }
  for (const size_t at : voxel_used) voxel_keys[at] = kEmpty;
}

// Stage 4: geometric removal of the stick (capped cylinder around its axis).
bool Perception::Impl::RemoveStick(const StickHint& stick, pcl::Indices& object,
                                   PerceptionResult& result) {
  if (!stick.valid) return true;
  const double dir_norm = stick.direction_cam.norm();
  if (!stick.tip_cam.allFinite() || !std::isfinite(dir_norm) || dir_norm < 1e-9 ||
      !(stick.radius >= 0)) {
    AddReason(result.reason, Fmt("stick hint: expected a finite tip, a non-zero direction and "
                                 "radius >= 0, got |direction| = %g, radius = %g m",
                                 dir_norm, stick.radius));
    return false;
  }
  const Eigen::Vector3d a = stick.direction_cam / dir_norm;
  const double r = stick.radius + config.stick_margin_m;
  const double t_min = -config.stick_tip_margin_m, t_max = config.stick_length_m;
  size_t kept = 0;
  for (size_t k = 0; k < object.size(); ++k) {
    const Eigen::Vector3d q = (*cloud)[object[k]].getVector3fMap().cast<double>() - stick.tip_cam;
    const double t = q.dot(a);
    const bool on_stick = t >= t_min && t <= t_max && (q - t * a).squaredNorm() < r * r;
    if (!on_stick) object[kept++] = object[k];
  }
  result.stick_points_removed = static_cast<int>(object.size() - kept);
  object.resize(kept);
  return true;
}

PerceptionResult Perception::Impl::Process(const RgbdFrame& frame, const StickHint& stick,
                                           const PerceptionClock& clock) {
  PerceptionResult result;
  const int w = intrinsics.width, h = intrinsics.height;
  const size_t num_pixels = static_cast<size_t>(w) * h;
  double t_start = clock ? clock() : 0, t_last = t_start;
  auto lap = [&](const char* stage) {
    if (!clock) return;
    const double t = clock();
    result.stage_ms.emplace_back(stage, 1e3 * (t - t_last));
    t_last = t;
  };

  // the frame must match the intrinsics
  std::string frame_error;
  if (frame.width != w || frame.height != h) {
    frame_error = Fmt("frame is %.0f x %.0f, the intrinsics expect %.0f x %.0f", frame.width,
                      frame.height, w, h);
  } else if (frame.rgb.size() != 3 * num_pixels) {
    frame_error = Fmt("frame.rgb has %.0f bytes, expected 3 x %.0f", frame.rgb.size(), num_pixels);
  } else if (!(frame.depth_m.size() == num_pixels ||
               (frame.depth_m.empty() && frame.depth_mm.size() == num_pixels))) {
    frame_error = Fmt("frame depth has %.0f (depth_m) and %.0f (depth_mm) values, expected %.0f in one",
                      frame.depth_m.size(), frame.depth_mm.size(), num_pixels);
  }
  if (!frame_error.empty()) {
    result.reason = frame_error;
    result.marker_reason = "no frame";
    return result;
  }

  const int valid = BuildCloud(frame);
  lap("cloud");
  pcl::Indices object;
  bool ok = true;
  if (valid == 0) {
    AddReason(result.reason, Fmt("no valid depth (all %.0f pixels missing or outside [%g, %g] m)",
                                 num_pixels, config.min_depth_m, config.max_depth_m));
    ok = false;
  } else {
    ok = FitPlane(result);
    lap("plane");
    if (ok) {
      has_plane = true;
      last_plane = result.plane_cam;
      ok = FindCandidatesAndHull(result);
      lap("heights");
    }
    if (ok) {
      RunPrism(object, result.crop_points_removed);
      lap("prism");
    }
    if (ok) {
      ok = RemoveStick(stick, object, result);
      lap("stick");
    }
    if (ok && static_cast<int>(object.size()) < config.object_min_points) {
      AddReason(result.reason,
                Fmt("no object: %.0f points above the table inside its hull (need >= %.0f)",
                    object.size(), config.object_min_points));
      if (result.crop_points_removed > 0)
        AddReason(result.reason, Fmt("%.0f points above the table outside the crop box", result.crop_points_removed));
      ok = false;
    }
  }
  if (ok) {
    result.object_found = true;
    if (config.voxel_leaf_m > 0) {
      VoxelCentroids(object, result.object_cam);
      lap("voxel");
    } else {
      result.object_cam.resize(3, static_cast<Eigen::Index>(object.size()));
      result.object_pixel.assign(object.begin(), object.end());
      for (size_t k = 0; k < object.size(); ++k) {
        result.object_cam.col(k) = (*cloud)[object[k]].getVector3fMap().cast<double>();
      }
    }
  }

  // the marker does not depend on the plane: always looked for
  const internal::MarkerDetection marker = this->marker.Detect(
      frame, depth_z.data(), 1, intrinsics,
      config, track);
  lap("marker");
  result.marker_found = marker.found;
  result.marker_reason = marker.reason;
  result.marker_px = marker.px;
  result.marker_cam = marker.cam;
  result.marker_area_px = marker.area_px;
  result.marker_expected_area_px = marker.expected_area_px;
  result.marker_depth_points = marker.depth_points;
  if (!marker.found) AddReason(result.reason, marker.reason);

  result.valid = ok && marker.found;
  if (clock) result.stage_ms.emplace_back("total", 1e3 * (clock() - t_start));
  return result;
}

Perception::Perception(const CameraIntrinsics& intrinsics, PerceptionConfig config)
    : impl_(std::make_unique<Impl>()) {
  const std::string errors = ValidateConfig(intrinsics, config);
  if (!errors.empty()) throw std::invalid_argument("Perception: " + errors);
  impl_->intrinsics = intrinsics;
  impl_->config = config;
  impl_->ray_x.resize(intrinsics.width);
  impl_->ray_y.resize(intrinsics.height);
  for (int u = 0; u < intrinsics.width; ++u) {
    impl_->ray_x[u] = static_cast<float>((u - intrinsics.cx) / intrinsics.fx);
  }
  for (int v = 0; v < intrinsics.height; ++v) {
    impl_->ray_y[v] = static_cast<float>((v - intrinsics.cy) / intrinsics.fy);
  }
  impl_->cloud->width = static_cast<uint32_t>(intrinsics.width);
  impl_->cloud->height = static_cast<uint32_t>(intrinsics.height);
  impl_->cloud->is_dense = false;
  impl_->cloud->resize(static_cast<size_t>(intrinsics.width) * intrinsics.height);
  impl_->depth_z.resize(static_cast<size_t>(intrinsics.width) * intrinsics.height);
  impl_->cloud->width = static_cast<uint32_t>(intrinsics.width);
  impl_->cloud->height = static_cast<uint32_t>(intrinsics.height);
}

Perception::~Perception() = default;
Perception::Perception(Perception&&) noexcept = default;
Perception& Perception::operator=(Perception&&) noexcept = default;

PerceptionResult Perception::Process(const RgbdFrame& frame, const StickHint& stick,
                                     const PerceptionClock& clock) {
  return impl_->Process(frame, stick, clock);
}

void Perception::Reset() {
  impl_->has_plane = false;
  impl_->last_plane.setZero();
  impl_->track = {};
}

const CameraIntrinsics& Perception::intrinsics() const { return impl_->intrinsics; }
const PerceptionConfig& Perception::config() const { return impl_->config; }

}  // namespace softservo

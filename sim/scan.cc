#include "sim/scan.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>

#include "core/model/embedding.h"
#include "sim/virtual_camera.h"
#include "sim/world.h"

namespace softservo {
namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

std::vector<Eigen::Isometry3d> ScanViewPoses(const CameraScenario& camera, int views) {
  if (views < 1 || views > 64)
    throw std::invalid_argument("scan views: expected 1..64, got " + std::to_string(views));
  std::vector<Eigen::Isometry3d> poses;
  const Eigen::Vector3d offset = camera.eye - camera.target;
  for (int k = 0; k < views; ++k) {
    const double angle = 2.0 * std::numbers::pi * k / views;
    const Eigen::Vector3d eye = camera.target + Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()) * offset;
    poses.push_back(sim::CameraLookAt(eye, camera.target));
  }
  return poses;
}

namespace {

// 1. The settled truth's volumes, at rest and settled.
void TruthVolumes(const SettledTruth& truth, ScanResult& result) {
  for (const auto& tet : truth.mesh.tets) {
    result.truth_volume_m3 += TetSignedVolume(truth.state.x, tet);
    result.truth_rest_volume_m3 += TetSignedVolume(truth.mesh.nodes, tet);
  }
}

// One view k: render (stick hidden), perceive with a fresh perception (no plane from
// another view), measure the table; the object's points in the world into `cloud`.
ScanView ScanOneView(const Scenario& s, const ScanOptions& options, const SettledTruth& truth,
                     const Eigen::Vector3d& feature, const Eigen::Isometry3d& pose, size_t k, Eigen::Matrix3Xd& cloud) {
  const Eigen::Matrix3Xd& x = truth.state.x;
  ScanView view;
  view.T_world_cam = pose;
  sim::VirtualCamera camera(s.camera.intrinsics, pose, CameraImageNoise(s.camera) /* no drops or latency: the object is at rest, every view is kept */,
                            s.seed * 0x9E3779B97F4A7C15ull + 211 + k, truth.mesh, x, feature, s.camera.marker_radius);
  const RgbdFrame& frame = camera.Capture(x, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 0.0);
  Perception perception(s.camera.intrinsics, options.perception);
  const PerceptionResult seen = perception.Process(frame);
  view.object_found = seen.plane_found && seen.object_found;
  if (seen.plane_found) {
    const Eigen::Vector3d n_world = pose.linear() * seen.plane_cam.head<3>();
    view.plane_tilt_deg = std::acos(std::min(1.0, std::abs(n_world.z()))) * 180.0 / std::numbers::pi;
    // the plane n.p + d = 0 in world: n_w . p_w + (d - n_w . t) = 0, height at the foot (t_x, t_y)
    const Eigen::Vector3d t = pose.translation();
    const double d_world = seen.plane_cam[3] - n_world.dot(t);
    view.plane_offset_m = -(d_world + n_world.x() * t.x() + n_world.y() * t.y()) / n_world.z();
  }
  if (view.object_found) {
    view.object_points = static_cast<int>(seen.object_cam.cols());
    cloud = pose * seen.object_cam;
  } else {
    view.reason = seen.reason;
  }
  return view;
}

std::string ViewLine(const ScanView& view, size_t k) {
  const Eigen::Vector3d eye = view.T_world_cam.translation();
  char line[200];
  std::snprintf(line, sizeof line, "scan view %zu: eye (%.0f, %.0f, %.0f) mm, %d object points, table tilt %.2f deg, "
                "height %+.2f mm%s", k, 1e3 * eye.x(), 1e3 * eye.y(), 1e3 * eye.z(), view.object_points,
                view.plane_tilt_deg, 1e3 * view.plane_offset_m, view.object_found ? "" : " (object not found)");
  return line;
}

std::string SurfaceLine(const ScanResult& result) {
  const HeightFieldStats& h = result.height_field;
  char line[400];
  std::snprintf(line, sizeof line, "scan surface: %d points, footprint %d cells (%d added, %d removed, %d dropped), "
                "%.1f cm^2, height %.1f mm, outline smoothed %d passes, inset %.2f mm, volume %.2f cm^3 (settled "
                "truth %.2f cm^3), %zu triangles",
                h.points_used, h.cells_footprint, h.cells_added, h.cells_removed, h.cells_dropped,
                1e4 * h.footprint_area_m2, 1e3 * h.max_height_m, h.outline_smooth_iterations, 1e3 * h.outline_inset_m,
                1e6 * h.volume_m3, 1e6 * result.truth_volume_m3, result.surface.triangles.size());
  return line;
}

}  // namespace

ScanResult ScanTruthSurface(const Scenario& s, const SettledTruth& truth, const ScanOptions& options,
                            const std::function<void(const std::string&)>& log_fn, ClosedSurface* surface_out) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  const std::vector<Eigen::Isometry3d> poses = ScanViewPoses(s.camera, options.views);
  ScanResult result;
  TruthVolumes(truth, result);

  // 2. views: render (stick hidden), perceive, map the object's points to the world
  auto t0 = std::chrono::steady_clock::now();
  const Eigen::Matrix3Xd& x = truth.state.x;
  const Eigen::Vector3d feature = EmbedOnSurface(truth.mesh, x, SurfacePoint(s, s.feature_xy), 1e-3).Position(x);
  std::vector<Eigen::Matrix3Xd> clouds;
  std::string failures;
  for (size_t k = 0; k < poses.size(); ++k) {
    Eigen::Matrix3Xd cloud;
    const ScanView view = ScanOneView(s, options, truth, feature, poses[k], k, cloud);
    if (view.object_found) clouds.push_back(std::move(cloud));
    else failures += "\n  view " + std::to_string(k) + ": " + view.reason;
    log(ViewLine(view, k));
    result.views.push_back(view);
  }
  result.capture_s = Seconds(t0);
  if (clouds.empty())
    throw std::runtime_error("scan: no view found the object (" + std::to_string(poses.size()) + " views):" + failures);

  // 3. the closed surface
  t0 = std::chrono::steady_clock::now();
  result.surface = ReconstructHeightField(clouds, options.height_field, &result.height_field);
  result.reconstruct_s = Seconds(t0);
  if (surface_out) *surface_out = result.surface;
  log(SurfaceLine(result));
  return result;
}

}  // namespace softservo

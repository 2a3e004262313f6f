#include "tools/scan.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <stdexcept>

#include "sim/virtual_camera.h"
#include "sim/world.h"
#include "tools/io/gmsh_io.h"
#include "tools/io/digest.h"

namespace softservo {
namespace {

// Bump when a change here or in the reconstruction changes the scanned mesh: old cache
// entries then miss instead of being reused.
constexpr const char* kScanVersion = "scan-v2";

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

nlohmann::json Vec(const Eigen::VectorXd& v) {
  nlohmann::json j = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) j.push_back(v[i]);
  return j;
}

int TargetNodes(const Scenario& s, const ScanOptions& o) { return o.target_nodes > 0 ? o.target_nodes : s.coarse_nodes; }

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
  const io::HeightFieldStats& h = result.height_field;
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

ScanResult ScanSettledTruth(const Scenario& s, const std::string& cache_dir, const ScanOptions& options,
                            const std::function<void(const std::string&)>& log, io::ClosedSurface* surface_out) {
  ScanViewPoses(s.camera, options.views);  // (bad views refused before the truth is settled)
  const auto t0 = std::chrono::steady_clock::now();
  const SettledTruth truth = BuildSettledTruth(s, cache_dir, log);
  const double settle_s = Seconds(t0);
  ScanResult result = ScanSettledTruth(s, truth, options, log, surface_out);
  result.settle_s = settle_s;
  return result;
}

ScanResult ScanSettledTruth(const Scenario& s, const SettledTruth& truth, const ScanOptions& options,
                            const std::function<void(const std::string&)>& log_fn, io::ClosedSurface* surface_out) {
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

  // 3. the closed surface and its tetrahedra
  t0 = std::chrono::steady_clock::now();
  result.surface = io::ReconstructHeightField(clouds, options.height_field, &result.height_field);
  result.reconstruct_s = Seconds(t0);
  if (surface_out) *surface_out = result.surface;
  log(SurfaceLine(result));
  t0 = std::chrono::steady_clock::now();
  result.mesh = io::GenerateMeshFromSurface(result.surface, TargetNodes(s, options), &result.mesh_log);
  result.mesh_s = Seconds(t0);
  return result;
}

std::string ScanCacheFileName(const Scenario& s, const ScanOptions& o) {
  if (s.scan_inputs.empty())
    throw std::logic_error("ScanCacheFileName: the scenario has no scan inputs (it was not made by ParseScenario)");
  const CameraIntrinsics& in = s.camera.intrinsics;
  const io::HeightFieldParams& h = o.height_field;
  const PerceptionConfig& p = o.perception;
  // everything that reaches the scanned mesh: the scenario keys that do (the key table's
  // reaches_scan, as resolved), and the scan's own options, which are not scenario keys
  const nlohmann::json key = {
      {"version", kScanVersion},
      {"scenario", nlohmann::json::parse(s.scan_inputs)},
      {"views", o.views},
      {"target_nodes", TargetNodes(s, o)},
      {"clip_m", {in.z_near, in.z_far}},
      {"height_field",
       {h.cell_m, h.height_quantile, h.min_points_per_cell, h.min_height_m, h.max_height_m, h.closing_cells, h.opening_cells,
        h.smooth_iterations, h.boundary_smooth_iterations, h.outline_inset_cells, h.wall_rows, h.max_cells}},
      // the object's cloud (the marker's settings do not reach it)
      {"perception",
       {p.min_depth_m, p.max_depth_m, p.plane_subsample, p.plane_threshold_m, p.plane_max_iterations,
        p.plane_probability, p.plane_refine_iterations, p.plane_refine_sigma, p.plane_refine_min_gate_m,
        p.plane_min_inlier_fraction, p.plane_min_inliers, p.max_plane_jump_deg, p.max_plane_jump_m, p.plane_tracking,
        p.object_min_height_m, p.object_max_height_m, p.object_min_points, p.hull_simplify_m, p.voxel_leaf_m,
        Vec(p.crop_min_m), Vec(p.crop_max_m), Vec(Eigen::Map<const Eigen::VectorXd>(p.crop_R_box_cam.data(), 9)),
        Vec(p.crop_t_box_cam), p.stick_margin_m, p.stick_tip_margin_m, p.stick_length_m}}};
  return std::string("scan-") + ObjectShapeName(s.shape) + "-" + std::to_string(TargetNodes(s, o)) + "-" +
         io::Sha256Hex(key.dump()).substr(0, 16) + ".msh";
}

TetMesh ScanCoarseMeshCached(const Scenario& s, const std::string& cache_dir,
                             const std::function<const SettledTruth&()>& truth,
                             const std::function<void(const std::string&)>& log) {
  namespace fs = std::filesystem;
  ScanOptions options;
  options.views = s.coarse_scan_views;
  if (cache_dir.empty()) return ScanSettledTruth(s, truth(), options, log).mesh;
  const fs::path file = fs::path(cache_dir) / ScanCacheFileName(s, options);
  bool made = false;
  TetMesh mesh = io::CachedMesh(
      file.string(),
      [&] {
        made = true;
        return ScanSettledTruth(s, truth(), options, log).mesh;
      },
      {}, log);
  if (!made && log) log("scanned coarse mesh from the cache: " + file.string());
  return mesh;
}

}  // namespace softservo

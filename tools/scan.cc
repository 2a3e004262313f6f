#include "tools/scan.h"

#include <chrono>
#include <filesystem>
#include <stdexcept>

#include "io/gmsh_io.h"
#include "io/digest.h"
#include "io/eigen_json.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

// Bump when a change here, in the views (sim/scan.cc) or in the reconstruction
// (core/perception/height_field.cc) changes the scanned mesh: old cache entries then miss
// instead of being reused.
constexpr const char* kScanVersion = "scan-v2";

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

int TargetNodes(const Scenario& s, const ScanOptions& o) { return o.target_nodes > 0 ? o.target_nodes : s.coarse_nodes; }

}  // namespace

ScanResult ScanSettledTruth(const Scenario& s, const std::string& cache_dir, const ScanOptions& options,
                            const std::function<void(const std::string&)>& log, ClosedSurface* surface_out) {
  ScanViewPoses(s.camera, options.views);  // (bad views refused before the truth is settled)
  const auto t0 = std::chrono::steady_clock::now();
  const SettledTruth truth = BuildSettledTruth(s, cache_dir, log);
  const double settle_s = Seconds(t0);
  ScanResult result = ScanSettledTruth(s, truth, options, log, surface_out);
  result.settle_s = settle_s;
  return result;
}

ScanResult ScanSettledTruth(const Scenario& s, const SettledTruth& truth, const ScanOptions& options,
                            const std::function<void(const std::string&)>& log, ClosedSurface* surface_out) {
  ScanResult result = ScanTruthSurface(s, truth, options, log, surface_out);
  const auto t0 = std::chrono::steady_clock::now();
  result.mesh = io::GenerateMeshFromSurface(result.surface, TargetNodes(s, options), &result.mesh_log);
  result.mesh_s = Seconds(t0);
  return result;
}

std::string ScanCacheFileName(const Scenario& s, const ScanOptions& o) {
  if (s.scan_inputs.empty())
    throw std::logic_error("ScanCacheFileName: the scenario has no scan inputs (it was not made by ParseScenario)");
  const CameraIntrinsics& in = s.camera.intrinsics;
  const HeightFieldParams& h = o.height_field;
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
        io::JsonArray(p.crop_min_m), io::JsonArray(p.crop_max_m),
        io::JsonArray(Eigen::Map<const Eigen::VectorXd>(p.crop_R_box_cam.data(), 9)), io::JsonArray(p.crop_t_box_cam),
        p.stick_margin_m, p.stick_tip_margin_m, p.stick_length_m}}};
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

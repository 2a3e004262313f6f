// The coarse model from the camera (paper IV-B, first paragraph; docs/commands.md#scan): the
// scenario's truth is settled on the table, the virtual RGB-D camera views it from the
// scenario's pose and from views-1 more poses around it, perception extracts the
// object's points in each view (table plane by RANSAC, points above it inside its hull;
// the stick is hidden), the points are mapped into the world frame with each view's
// pose, merged into a height field closed by the table plane (core/perception/height_field.h) and
// filled with Gmsh tetrahedra at /coarse/nodes (GenerateMeshFromSurface).
//
// Views: view 0 is the scenario's camera (/camera/eye_mm looking at /camera/target_mm);
// view k is that eye rotated by 2 pi k / views about the vertical axis through the
// target: the same distance and elevation, evenly around the object. Each view gets
// its own seeded sensor noise (from /seed and k), so a scan is deterministic.
// Poses are the true ones (the calibration error of /camera/calibration_error is that
// of the eye-to-hand transform used during the run, not of the scan).
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "core/perception/perception.h"
#include "core/perception/height_field.h"
#include "tools/scenario.h"

namespace softservo {

struct ScanOptions {
  int views = 4;                    // camera poses around the object, in [1, 64]
  int target_nodes = 0;             // 0 = the scenario's /coarse/nodes
  HeightFieldParams height_field;
  PerceptionConfig perception;      // defaults; voxel filter off (every pixel counts)
};

// What one view saw.
struct ScanView {
  Eigen::Isometry3d T_world_cam = Eigen::Isometry3d::Identity();
  bool object_found = false;
  std::string reason;                // perception's, when the object was not found
  int object_points = 0;
  double plane_tilt_deg = 0;         // [deg] measured table normal vs world z
  double plane_offset_m = 0;         // [m] measured table height at the camera's foot point
};

struct ScanResult {
  TetMesh mesh;                      // the coarse mesh (reordered, validated)
  ClosedSurface surface;         // the closed surface it fills
  HeightFieldStats height_field;
  std::vector<ScanView> views;
  double truth_volume_m3 = 0;        // [m^3] of the settled truth (its tets at the settled positions)
  double truth_rest_volume_m3 = 0;   // [m^3] of the truth mesh at rest
  std::string mesh_log;              // GenerateMeshFromSurface's attempts
  double settle_s = 0, capture_s = 0, reconstruct_s = 0, mesh_s = 0;  // [s] wall time per stage
};

// The view poses (T_world_cam) for a camera scenario; throws std::invalid_argument for
// views outside [1, 64].
std::vector<Eigen::Isometry3d> ScanViewPoses(const CameraScenario& camera, int views);

// Scans and meshes the settled truth as above. Throws std::runtime_error when no view
// sees the object or the reconstruction/meshing fails (the message says which). `log`
// receives progress lines; `surface_out`, if given, the closed surface as soon as it
// is built (also when the meshing then fails).
ScanResult ScanSettledTruth(const Scenario& s, const SettledTruth& truth, const ScanOptions& options = {},
                            const std::function<void(const std::string&)>& log = {},
                            ClosedSurface* surface_out = nullptr);
// The same on the scenario's truth, meshed through the cache in cache_dir and settled here.
ScanResult ScanSettledTruth(const Scenario& s, const std::string& cache_dir, const ScanOptions& options = {},
                            const std::function<void(const std::string&)>& log = {},
                            ClosedSurface* surface_out = nullptr);

// The cache file name of a scan: "scan-<shape>-<N>-<16 hex digits>.msh", the digits a
// SHA-256 over everything that determines the scanned mesh: the resolved values of the
// scenario keys that reach it (Scenario::scan_inputs, the key table's reaches_scan: object,
// truth, seed, frame rate, task points, camera, views, node count), the options (views,
// target nodes, reconstruction and perception parameters) and a version of this code.
// Throws std::logic_error for a scenario not made by ParseScenario (no scan inputs).
std::string ScanCacheFileName(const Scenario& s, const ScanOptions& options = {});

// ScanSettledTruth(s, truth(), {views = /coarse/scan_views}).mesh through a file cache
// like GenerateMeshCached: reads <cache_dir>/ScanCacheFileName if it loads, else asks
// `truth` for the settled truth, scans it and writes the mesh (binary MSH 4.1,
// atomically). Empty cache_dir = no cache.
TetMesh ScanCoarseMeshCached(const Scenario& s, const std::string& cache_dir,
                             const std::function<const SettledTruth&()>& truth,
                             const std::function<void(const std::string&)>& log = {});

}  // namespace softservo

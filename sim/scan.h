// The coarse model from the camera (paper IV-B, first paragraph; docs/commands.md#scan): the
// scenario's truth is settled on the table, the virtual RGB-D camera views it from the
// scenario's pose and from views-1 more poses around it, perception extracts the
// object's points in each view (table plane by RANSAC, points above it inside its hull;
// the stick is hidden), the points are mapped into the world frame with each view's
// pose, merged into a height field closed by the table plane (core/perception/height_field.h); the
// tetrahedra at /coarse/nodes (Gmsh) and the cache are tools/scan.h's.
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

#include "core/mesh/closed_surface.h"
#include "core/mesh/tet_mesh.h"
#include "core/perception/height_field.h"
#include "core/perception/perception.h"
#include "sim/experiment.h"
#include "sim/scenario.h"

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
  TetMesh mesh;                      // the coarse mesh (reordered, validated; by tools/scan.h, Gmsh)
  ClosedSurface surface;         // the closed surface it fills
  HeightFieldStats height_field;
  std::vector<ScanView> views;
  double truth_volume_m3 = 0;        // [m^3] of the settled truth (its tets at the settled positions)
  double truth_rest_volume_m3 = 0;   // [m^3] of the truth mesh at rest
  std::string mesh_log;              // GenerateMeshFromSurface's attempts (tools/scan.h)
  double settle_s = 0, capture_s = 0, reconstruct_s = 0, mesh_s = 0;  // [s] wall time per stage
};

// The view poses (T_world_cam) for a camera scenario; throws std::invalid_argument for
// views outside [1, 64].
std::vector<Eigen::Isometry3d> ScanViewPoses(const CameraScenario& camera, int views);

// The views and the closed surface of the settled truth as above, everything of a
// ScanResult but the mesh (its tetrahedra: ScanSettledTruth, tools/scan.h). Throws
// std::runtime_error when no view sees the object or the reconstruction fails. `log`
// receives progress lines; `surface_out`, if given, the closed surface.
ScanResult ScanTruthSurface(const Scenario& s, const SettledTruth& truth, const ScanOptions& options = {},
                            const std::function<void(const std::string&)>& log = {},
                            ClosedSurface* surface_out = nullptr);

}  // namespace softservo

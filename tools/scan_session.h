// The coarse model from recorded real frames (`softservo scan --camera SESSION
// --calibration FILE`): the same perception, height field and Gmsh as the virtual scan
// (tools/scan.h), on the first frames of a session (`rig --record`, `run --record`)
// instead of renders of the simulated truth. Each frame's object points (table plane by
// RANSAC, points above it inside its hull, the stick removed with the frame's tool tip and
// the session's stick direction) are mapped to the table frame with the calibration's
// camera pose in the table frame (io::Calibration::CameraInTable), merged into one height field closed by the table plane and filled with Gmsh
// tetrahedra. The camera of an eye-to-hand rig does not move: the frames are one view,
// their noise averaged by the height field's quantile per cell.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "rig/session.h"
#include "tools/io/scan_mesh.h"
#include "tools/scan.h"

namespace softservo {

struct SessionScanResult {
  TetMesh mesh;                       // the coarse mesh (validated)
  io::ClosedSurface surface;          // the closed surface it fills
  io::HeightFieldStats height_field;
  int frames_used = 0;                // frames whose object was found
  int frames_read = 0;
  std::vector<std::string> skipped;   // "frame k: why" for the frames without the object
  std::string mesh_log;               // GenerateMeshFromSurface's attempts
};

// Scans the first `frames` frames of the session (all if it has fewer) at
// options.target_nodes nodes. Throws rig::SessionError for a bad frame and
// std::runtime_error when no frame shows the object or the meshing fails.
SessionScanResult ScanSession(const rig::SessionReader& session, const Eigen::Isometry3d& X_bc, int frames,
                              const ScanOptions& options, const std::function<void(const std::string&)>& log = {});

}  // namespace softservo

// The coarse model from real frames (`softservo scan --camera SESSION|realsense
// --calibration FILE`, repeatable): the same perception, height field and Gmsh as the
// virtual scan (tools/scan.h), on the frames of one or more captures — recorded sessions
// (`rig --record`, `run --record`) or a live camera with no arm needed — instead of
// renders of the simulated truth. Each frame's object points (table plane by RANSAC,
// points above it inside its hull, the stick removed with the frame's tool tip and the
// session's stick direction when the capture has them, points outside the crop box left
// out) are mapped to the table frame with that capture's camera pose in the table frame
// (io::Calibration::CameraInTable), merged over every capture into one height field
// closed by the table plane and filled with Gmsh tetrahedra. An eye-to-hand camera does
// not move: one capture's frames are one view (their noise averaged by the height field's
// quantile per cell); views from other camera placements, each with its own calibration,
// fill what one view cannot see.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/devices/frame_source.h"
#include "core/mesh/tet_mesh.h"
#include "rig/session.h"
#include "core/perception/height_field.h"
#include "tools/scan.h"

namespace softservo {

// One camera placement's frames: a recorded session (with each frame's tool tip: the stick
// is removed) or a live frame source (no arm: nothing to remove but what the crop box
// leaves out), and the camera's pose in the table frame.
struct ScanCapture {
  std::string name;                                   // the session's folder, or the camera's name
  const rig::SessionReader* session = nullptr;        // recorded frames, or
  FrameSource* live = nullptr;                        // live ones (Grab within `timeout_s` each)
  double timeout_s = 5.0;                             // [s] a live frame's wait
  Eigen::Isometry3d X_bc = Eigen::Isometry3d::Identity();  // the camera in the table frame
  int frames = 3;                                     // the first frames of a session / frames grabbed
};

struct SessionScanResult {
  TetMesh mesh;                       // the coarse mesh (validated)
  ClosedSurface surface;          // the closed surface it fills
  HeightFieldStats height_field;
  int frames_used = 0;                // frames whose object was found, over every capture
  int frames_read = 0;
  std::vector<int> frames_used_per_capture;
  int crop_points_removed = 0;        // over the frames used
  std::vector<std::string> skipped;   // "NAME frame k: why" for the frames without the object
  std::string mesh_log;               // GenerateMeshFromSurface's attempts
};

// The crop box [m], in the table frame (infinite corners: no bound on that side), put into
// `perception` for a camera at X_bc in the table frame (PerceptionConfig's crop frame).
void SetTableCrop(PerceptionConfig& perception, const Eigen::Vector3d& min_m, const Eigen::Vector3d& max_m,
                  const Eigen::Isometry3d& X_bc);

// Scans every capture's frames (a session's first `frames`, all if it has fewer; a live
// source's next `frames`) at options.target_nodes nodes; with `crop` set, options'
// perception crops in the table frame (SetTableCrop per capture). Throws
// rig::SessionError for a bad session frame and std::runtime_error when a live grab
// fails, no frame shows the object, or the meshing fails.
struct TableCrop {
  Eigen::Vector3d min_m, max_m;  // [m] table frame
};
SessionScanResult ScanCaptures(const std::vector<ScanCapture>& captures, const ScanOptions& options,
                               const std::optional<TableCrop>& crop = std::nullopt,
                               const std::function<void(const std::string&)>& log = {});

}  // namespace softservo

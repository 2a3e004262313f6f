#include "tools/scan_session.h"

#include <algorithm>
#include <cstdio>
#include <stdexcept>

#include "core/perception/perception.h"
#include "tools/io/gmsh_io.h"

namespace softservo {
namespace {

// The stick of frame `meta` in the camera frame (as camera sensing hides it).
StickHint SessionStick(const rig::SessionInfo& info, const rig::SessionFrameMeta& meta, const Eigen::Isometry3d& X_bc) {
  StickHint stick;
  if (!meta.tool_tip.allFinite() || info.stick_direction.norm() == 0) return stick;
  const Eigen::Isometry3d X_cb = X_bc.inverse();
  stick.valid = true;
  stick.tip_cam = X_cb * meta.tool_tip;
  stick.direction_cam = (X_cb.linear() * info.stick_direction).normalized();
  stick.radius = info.stick_radius_m;
  return stick;
}

}  // namespace

SessionScanResult ScanSession(const rig::SessionReader& session, const Eigen::Isometry3d& X_bc, int frames,
                              const ScanOptions& options, const std::function<void(const std::string&)>& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  const rig::SessionInfo& info = session.info();
  SessionScanResult result;
  result.frames_read = std::min(frames, info.frames);
  std::vector<Eigen::Matrix3Xd> clouds;
  RgbdFrame frame;
  for (int k = 0; k < result.frames_read; ++k) {
    session.LoadFrame(k, frame);
    const rig::SessionFrameMeta meta = session.Meta(k);
    Perception perception(info.intrinsics, options.perception);  // each frame on its own: no plane tracked
    const PerceptionResult seen = perception.Process(frame, SessionStick(info, meta, X_bc));
    if (!(seen.plane_found && seen.object_found)) {
      result.skipped.push_back("frame " + std::to_string(k) + ": " + seen.reason);
      continue;
    }
    clouds.push_back(X_bc * seen.object_cam);
    char line[160];
    std::snprintf(line, sizeof line, "scan frame %d: %d object points (%d of the stick removed)", k,
                  static_cast<int>(seen.object_cam.cols()), seen.stick_points_removed);
    log(line);
  }
  result.frames_used = static_cast<int>(clouds.size());
  if (clouds.empty()) {
    std::string why;
    for (const std::string& s : result.skipped) why += "\n  " + s;
    throw std::runtime_error("scan: no frame of " + session.dir() + " showed the object (" +
                             std::to_string(result.frames_read) + " frames):" + why);
  }
  result.surface = io::ReconstructHeightField(clouds, options.height_field, &result.height_field);
  result.mesh = io::GenerateMeshFromSurface(result.surface, options.target_nodes, &result.mesh_log);
  return result;
}

}  // namespace softservo

#include "tools/scan_session.h"

#include <algorithm>
#include <cstdio>
#include <stdexcept>

#include "core/perception/perception.h"
#include "io/gmsh_io.h"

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

void SetTableCrop(PerceptionConfig& perception, const Eigen::Vector3d& min_m, const Eigen::Vector3d& max_m,
                  const Eigen::Isometry3d& X_bc) {
  perception.crop_min_m = min_m;
  perception.crop_max_m = max_m;
  perception.crop_R_box_cam = X_bc.linear();  // p_table = R p_cam + t
  perception.crop_t_box_cam = X_bc.translation();
}

SessionScanResult ScanCaptures(const std::vector<ScanCapture>& captures, const ScanOptions& options,
                               const std::optional<TableCrop>& crop,
                               const std::function<void(const std::string&)>& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  SessionScanResult result;
  std::vector<Eigen::Matrix3Xd> clouds;
  RgbdFrame frame;
  for (const ScanCapture& c : captures) {
    PerceptionConfig config = options.perception;
    if (crop) SetTableCrop(config, crop->min_m, crop->max_m, c.X_bc);
    const CameraIntrinsics intrinsics = c.session ? c.session->info().intrinsics : c.live->Intrinsics();
    const int n = c.session ? std::min(c.frames, c.session->info().frames) : c.frames;
    int used = 0;
    for (int k = 0; k < n; ++k) {
      StickHint stick;
      if (c.session) {
        c.session->LoadFrame(k, frame);
        stick = SessionStick(c.session->info(), c.session->Meta(k), c.X_bc);
      } else {
        std::string why;
        const GrabStatus s = c.live->Grab(frame, c.timeout_s, &why);
        if (s != GrabStatus::kOk)
          throw std::runtime_error("scan: " + c.name + " frame " + std::to_string(k) + ": " + GrabStatusName(s) +
                                   (why.empty() ? "" : " (" + why + ")"));
      }
      ++result.frames_read;
      Perception perception(intrinsics, config);  // each frame on its own: no plane tracked
      const PerceptionResult seen = perception.Process(frame, stick);
      if (!(seen.plane_found && seen.object_found)) {
        result.skipped.push_back(c.name + " frame " + std::to_string(k) + ": " + seen.reason);
        continue;
      }
      clouds.push_back(c.X_bc * seen.object_cam);
      result.crop_points_removed += seen.crop_points_removed;
      ++used;
      char line[240];
      std::snprintf(line, sizeof line, "scan %s frame %d: %d object points (%d of the stick removed, %d outside the crop box)",
                    c.name.c_str(), k, static_cast<int>(seen.object_cam.cols()), seen.stick_points_removed,
                    seen.crop_points_removed);
      log(line);
    }
    result.frames_used_per_capture.push_back(used);
  }
  result.frames_used = static_cast<int>(clouds.size());
  if (clouds.empty()) {
    std::string why;
    for (const std::string& s : result.skipped) why += "\n  " + s;
    std::string names;
    for (const ScanCapture& c : captures) names += (names.empty() ? "" : ", ") + c.name;
    throw std::runtime_error("scan: no frame of " + names + " showed the object (" + std::to_string(result.frames_read) +
                             " frames):" + why);
  }
  result.surface = ReconstructHeightField(clouds, options.height_field, &result.height_field);
  result.mesh = io::GenerateMeshFromSurface(result.surface, options.target_nodes, &result.mesh_log);
  return result;
}

}  // namespace softservo

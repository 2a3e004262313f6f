// Internal to softservo::perception (not installed with the public API): the marker
// detector and tracker of stage 6 of perception.h. Eigen + std only; OpenCV stays in
// marker.cc.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

#include "core/perception/perception.h"
#include "core/perception/rgbd.h"

namespace softservo::internal {

// Track of the marker across frames.
struct MarkerTrack {
  bool tracking = false;                          // a marker was accepted and not reset
  Eigen::Vector2d px = Eigen::Vector2d::Zero();   // [px] last accepted centre
  double area_px = 0;                             // [px] last accepted component area
  bool pending = false;                           // a far component waits for re-acquisition
  Eigen::Vector2d pending_px = Eigen::Vector2d::Zero();  // [px] where it was last seen
  int pending_frames = 0;                         // consecutive frames it was seen there
};

struct MarkerDetection {
  bool found = false;
  std::string reason;                             // why not, when !found
  Eigen::Vector2d px = Eigen::Vector2d::Zero();   // [px] sub-pixel centre
  Eigen::Vector3d cam = Eigen::Vector3d::Zero();  // [m] camera frame
  int area_px = 0;
  double expected_area_px = 0;  // a whole disc of marker_radius_m on the fitted plane (0: unknown)
  int depth_points = 0;
};

// Scratch images (OpenCV) behind a pointer.
class MarkerDetector {
 public:
  MarkerDetector();
  ~MarkerDetector();
  MarkerDetector(MarkerDetector&&) noexcept;
  MarkerDetector& operator=(MarkerDetector&&) noexcept;

  // depth_z: the z of pixel i at depth_z[i * depth_stride] (NaN = missing), the
  // organized cloud's z. Updates `track`.
  MarkerDetection Detect(const RgbdFrame& frame, const float* depth_z, int depth_stride,
                         const CameraIntrinsics& intrinsics, const PerceptionConfig& config,
                         MarkerTrack& track);

 private:
  struct Scratch;
  std::unique_ptr<Scratch> scratch_;
};

}  // namespace softservo::internal

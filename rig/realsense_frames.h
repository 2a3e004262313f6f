// `--camera realsense`: colour + depth from librealsense2 (rig/realsense_frames.cc, built
// only when find_package(realsense2) succeeds; Debian 12 has no package: build
// librealsense2 from source, README.md "On a real rig"). Depth is aligned to the colour
// stream (rs2::align), converted from the sensor's raw 16-bit units at its depth scale
// (rig/depth_units.h, kept in the frame's depth_scale_m) into m (NaN = missing) and mm
// (0 = missing).
#pragma once

#include <memory>

#include "core/devices/frame_source.h"

namespace softservo::rig {

struct RealSenseOptions {
  int width = 640, height = 480, fps = 30;
};

// Throws std::runtime_error when no device can be started.
std::unique_ptr<FrameSource> MakeRealSenseFrames(const RealSenseOptions& options);

}  // namespace softservo::rig

// `--camera realsense`: colour + depth from librealsense2 (rig/realsense_frames.cc, built
// only when find_package(realsense2) succeeds; Debian 12 has no package: build
// librealsense2 from source, README.md "On a real rig"). Depth is aligned to the colour
// stream (rs2::align), converted from the sensor's raw 16-bit units at its depth scale
// (rig/depth_units.h, kept in the frame's depth_scale_m) into m (NaN = missing) and mm
// (0 = missing).
#pragma once

#include <memory>

#include "core/devices/frame_source.h"
#include "rig/realsense_options.h"

namespace softservo::rig {

// The device `options.serial` (else the first found) streaming colour and depth at
// options' size and rate (checked first: CheckRealSenseOptions), its depth sensor set to
// options.preset (when given and the sensor supports RS2_OPTION_VISUAL_PRESET; else an
// error), options.warmup_frames framesets discarded before it returns. Throws
// std::runtime_error when the options are bad or no device can be started.
std::unique_ptr<FrameSource> MakeRealSenseFrames(const RealSenseOptions& options);

}  // namespace softservo::rig

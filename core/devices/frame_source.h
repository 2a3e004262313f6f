// A device interface of the loop's edge: the RGB-D camera, as a rig needs it: grab the next aligned colour + depth
// frame with its intrinsics, index and timestamp, with a timeout. Eigen only.
//
// Implementations: the virtual camera rendering the simulated truth at the arm's tip
// (sim/virtual_lab.h, `--camera virtual`), librealsense2 (rig/realsense_frames.cc, built
// only when find_package(realsense2) succeeds, `--camera realsense`), and a recorded
// session on disk (rig/session.h, `--camera SESSION`).
//
// A frame follows core/perception/rgbd.h's conventions: depth aligned to the colour
// image, z in the colour camera's frame, depth_m NaN / depth_mm 0 where missing. `index`
// is the source's frame counter: a repeated index is a stale frame (CameraSensing then
// reports an invalid observation); `stamp_s` is the acquisition time [s] (the device's
// clock, the simulation's, or the recording's).
#pragma once

#include <string>

#include "core/perception/rgbd.h"
#include "core/util/enum_names.h"

namespace softservo {

enum class GrabStatus {
  kOk,       // `frame` holds the next frame
  kTimeout,  // nothing within the timeout (`frame` untouched)
  kEnd,      // the source has no more frames (a recorded session played to its end)
  kError,    // the device or the file failed (`why` says how)
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual std::string Name() const = 0;  // "virtual", "realsense", the session's path
  // The colour stream's intrinsics (depth is aligned to it); constant for a source.
  virtual CameraIntrinsics Intrinsics() const = 0;
  // True if Grab waits for a device's own frame rate (a real camera, a session replayed
  // at its recorded rate); the rig then does not pace the loop itself.
  virtual bool Paced() const = 0;
  // The next frame, within timeout_s [s] of wall time. Reuses `frame`'s buffers.
  virtual GrabStatus Grab(RgbdFrame& frame, double timeout_s, std::string* why) = 0;
};

inline constexpr EnumName<GrabStatus> kGrabStatusNames[] = {
    {GrabStatus::kOk, "ok"}, {GrabStatus::kTimeout, "timeout"}, {GrabStatus::kEnd, "end"}, {GrabStatus::kError, "error"}};
static_assert(NamesEveryValue(kGrabStatusNames));
constexpr const char* GrabStatusName(GrabStatus status) { return NameOf(kGrabStatusNames, status); }

}  // namespace softservo

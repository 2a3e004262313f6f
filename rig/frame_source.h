// The frame-source interface (core/devices/frame_source.h) under the rig's namespace.
#pragma once

#include "core/devices/frame_source.h"

namespace softservo::rig {
using softservo::FrameSource;
using softservo::GrabStatus;
using softservo::GrabStatusName;
}  // namespace softservo::rig

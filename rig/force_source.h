// The force-source interface (core/devices/force_source.h) under the rig's namespace.
#pragma once

#include "core/devices/force_source.h"

namespace softservo::rig {
using softservo::ForceReading;
using softservo::ForceSource;
}  // namespace softservo::rig

// The arm interface (core/devices/arm.h) under the rig's namespace, for rig/ code.
#pragma once

#include "core/devices/arm.h"

namespace softservo::rig {
using softservo::Arm;
using softservo::ArmError;
using softservo::ArmJoints;
}  // namespace softservo::rig

// The tool's motion limits, one home for the simulated robot (sim/world.h) and the rig's
// safety layer (rig/safety.h): a speed limit, an acceleration limit and a workspace floor
// for the stick tip, applied to one frame's commanded velocity.
#pragma once

#include <Eigen/Core>
#include <limits>

namespace softservo {

struct ToolLimits {
  double v_max = 0.05;  // [m/s] tool speed limit
  double a_max = 1.0;   // [m/s^2] tool acceleration limit
  // [m] workspace floor: the tool tip never goes below this height (z, table frame).
  // A rigid stick cannot pass through the table; without it a near-singular gamma can
  // command the tip 100 mm below the table top (S-F, docs/findings.md#f8). -inf: no floor.
  double min_tip_z = -std::numeric_limits<double>::infinity();
  // [m] workspace box of the tip (table frame): the tool stops at its faces. +-inf: none.
  Eigen::Vector3d box_min = Eigen::Vector3d::Constant(-std::numeric_limits<double>::infinity());
  Eigen::Vector3d box_max = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
};

struct ToolMotion {
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();  // [m/s] the tool's velocity after this frame
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();     // [m] its displacement over the frame
  bool reaches_floor = false;  // the frame ends on the floor (delta.z cut, velocity.z = 0)
};

// One frame of dt [s] at constant velocity: the command saturated to v_max (direction
// kept), its downward part dropped on the floor, then the change from `velocity` limited
// to a_max dt; the displacement stops at the floor (a tip already below it is not pushed
// up). The box is StopAtWorkspaceBox's.
ToolMotion LimitToolMotion(const Eigen::Vector3d& command, const Eigen::Vector3d& velocity, double tip_z,
                           const ToolLimits& limits, double dt);

// The motion of a tip at `tip` cut where it would leave the box: on each axis the
// displacement stops at the face and that velocity component is zeroed (a tip already
// outside on an axis is not pulled in). No box (infinite faces): `motion` unchanged.
ToolMotion StopAtWorkspaceBox(ToolMotion motion, const Eigen::Vector3d& tip, const ToolLimits& limits);

}  // namespace softservo

#include "core/control/tool_limits.h"

#include <algorithm>

#include "core/control/controllers.h"

namespace softservo {

ToolMotion LimitToolMotion(const Eigen::Vector3d& command, const Eigen::Vector3d& velocity, double tip_z,
                           const ToolLimits& limits, double dt) {
  // on the floor the downward part of the command is dropped before the acceleration
  // limit, so it does not use up the budget of the motions the tool can make
  const double floor_z = std::min(tip_z, limits.min_tip_z);
  Eigen::Vector3d target = SaturateNorm(command, limits.v_max);
  if (tip_z <= floor_z && target.z() < 0) target.z() = 0;
  Eigen::Vector3d dv = target - velocity;
  const double dv_max = limits.a_max * dt;
  if (dv.norm() > dv_max) dv *= dv_max / dv.norm();
  ToolMotion m;
  m.velocity = velocity + dv;
  m.delta = m.velocity * dt;
  if (tip_z + m.delta.z() < floor_z) {  // reaching the floor this frame: stop there
    m.delta.z() = floor_z - tip_z;
    m.velocity.z() = 0;
    m.reaches_floor = true;
  }
  return m;
}

ToolMotion StopAtWorkspaceBox(ToolMotion m, const Eigen::Vector3d& tip, const ToolLimits& limits) {
  for (int i = 0; i < 3; ++i) {
    const double hi = std::max(tip[i], limits.box_max[i]), lo = std::min(tip[i], limits.box_min[i]);
    const double to = tip[i] + m.delta[i];
    if (to > hi || to < lo) {
      m.delta[i] = (to > hi ? hi : lo) - tip[i];
      m.velocity[i] = 0;
    }
  }
  return m;
}

}  // namespace softservo

#include "core/task/target.h"

namespace softservo {

std::optional<Eigen::Vector3d> KnownDesired(const TaskTarget& target) {
  if (const auto* fixed = std::get_if<FixedDesired>(&target)) return fixed->point;
  return std::nullopt;
}

Eigen::Vector3d DesiredAt(const TaskTarget& target, const Eigen::Vector3d& first_feature) {
  if (const auto* fixed = std::get_if<FixedDesired>(&target)) return fixed->point;
  return first_feature - std::get<DesiredFromFirstObservation>(target).initial_error;
}

FixedDesired ResolveTarget(const TaskTarget& target, const Eigen::Vector3d& feature) {
  return FixedDesired{DesiredAt(target, feature)};
}

}  // namespace softservo

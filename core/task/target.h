// The task's target: where the feature point is to go, x_f^des, as ONE value — a fixed
// desired point, or "from the first observation" with its initial error e(0). The loop
// (core/loop/closed_loop.h, CoarseSetup::target) takes it as it comes; a composer that
// knows the feature before the loop starts (run: the settled truth's feature; plan: the
// coarse model's at rest) resolves it to a fixed point first (ResolveTarget).
//
// Frames: the control frame, the one the loop's observations are in (the table frame as
// the camera's calibration sees it). e(0) = x_f - x_f^des is taken as given there: it is
// not rotated, nor mirrored (/task/error_frame's mirror is applied once, when the
// scenario is read: scenario/scenario_file.cc).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <variant>

namespace softservo {

// x_f^des [m], control frame, known before any observation.
struct FixedDesired {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
};

// x_f^des = the first observed feature - e(0): the task set from what is seen.
struct DesiredFromFirstObservation {
  Eigen::Vector3d initial_error = Eigen::Vector3d::Zero();  // [m] e(0) = x_f - x_f^des, control frame
};

using TaskTarget = std::variant<FixedDesired, DesiredFromFirstObservation>;

// x_f^des when the target fixes it before any observation; nullopt for a target from the
// first observation.
std::optional<Eigen::Vector3d> KnownDesired(const TaskTarget& target);

// x_f^des once `first_feature` [m] (control frame) is the first observed feature: the
// fixed point whatever was observed, or first_feature - e(0).
Eigen::Vector3d DesiredAt(const TaskTarget& target, const Eigen::Vector3d& first_feature);

// The target with its first feature known in advance: FixedDesired{DesiredAt(target,
// feature)} (a fixed target unchanged).
FixedDesired ResolveTarget(const TaskTarget& target, const Eigen::Vector3d& feature);

}  // namespace softservo

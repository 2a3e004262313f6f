// The simulated camera sensing of a SimWorld: the virtual RGB-D camera renders the
// truth, CameraSensing (core, the same code the rig runs) perceives it, and scripted
// sensing faults (scenario /camera/faults) break it on purpose.
#pragma once

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "core/loop/camera_sensing.h"
#include "core/util/enum_names.h"
#include "sim/virtual_camera.h"
#include "sim/world.h"

namespace softservo::sim {

struct SensingFaultWindow {
  enum class Kind { kOccludeMarker, kNoObject, kNanDepth, kRepeatFrame } kind;
  double from_s = 0, to_s = 0;  // [s] active for from_s <= t < to_s
};
// /camera/faults' kinds
inline constexpr EnumName<SensingFaultWindow::Kind> kSensingFaultKindNames[] = {
    {SensingFaultWindow::Kind::kOccludeMarker, "occlude_marker"},
    {SensingFaultWindow::Kind::kNoObject, "no_object"},
    {SensingFaultWindow::Kind::kNanDepth, "nan_depth"},
    {SensingFaultWindow::Kind::kRepeatFrame, "repeat_frame"}};
static_assert(NamesEveryValue(kSensingFaultKindNames));

class SimCamera final : public WorldCamera {
 public:
  // `camera`: renders with the TRUE pose; `sensing`: perceives with the calibrated one.
  // `truth_feature`: the marker's point on the truth; `world_to_control` = X_bc_est X_bc^-1
  // (identity without calibration error) expresses the truth feature as the camera
  // would see it if perception were perfect, so that Observation::truth_feature minus the
  // desired point (given in the camera's view, mapped the same way) is the true error.
  // `stick_direction`: the stick's axis (world, from the tip toward the robot).
  SimCamera(std::unique_ptr<VirtualCamera> camera, std::unique_ptr<CameraSensing> sensing,
            const EmbeddedPoint& truth_feature, const Eigen::Isometry3d& world_to_control,
            const Eigen::Vector3d& stick_direction, std::vector<SensingFaultWindow> faults);

  Observation Observe(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip, double t_s) override;
  // The first half of Observe: renders the truth (scripted faults applied) and returns
  // the frame perception would see (valid until the next call); the rig's virtual camera
  // (sim/virtual_lab.h) grabs its frames here. `stick_direction` zero: this camera's own.
  const RgbdFrame& Capture(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip, double t_s,
                           const Eigen::Vector3d& stick_direction = Eigen::Vector3d::Zero());
  // Where perception would see the truth's feature if it were perfect (control frame).
  Eigen::Vector3d TruthFeature(const Eigen::Matrix3Xd& truth_x) const {
    return world_to_control_ * truth_feature_.Position(truth_x);
  }
  const Eigen::Vector3d& stick_direction() const { return stick_direction_; }
  // X_bc_est X_bc^-1: the world frame into the control frame
  const Eigen::Isometry3d& world_to_control() const { return world_to_control_; }
  std::vector<std::pair<std::string, double>> StageTimes() const override { return stage_times_; }

  const VirtualCamera& camera() const { return *camera_; }
  const CameraSensing& sensing() const { return *sensing_; }
  // The frame perception saw last (after any scripted fault).
  const RgbdFrame& last_frame() const { return previous_; }

 private:
  bool Active(SensingFaultWindow::Kind kind, double t) const;

  std::unique_ptr<VirtualCamera> camera_;
  std::unique_ptr<CameraSensing> sensing_;
  EmbeddedPoint truth_feature_;
  Eigen::Isometry3d world_to_control_;
  Eigen::Vector3d stick_direction_;
  std::vector<SensingFaultWindow> faults_;
  RgbdFrame faulted_;        // copy of a frame broken by a fault
  RgbdFrame previous_;       // the frame delivered last (for repeat_frame)
  std::vector<std::pair<std::string, double>> stage_times_;
};

}  // namespace softservo::sim

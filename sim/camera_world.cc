#include "sim/camera_world.h"

#include <limits>

namespace softservo::sim {
namespace {

double NowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

SimCamera::SimCamera(std::unique_ptr<VirtualCamera> camera, std::unique_ptr<CameraSensing> sensing,
                     const EmbeddedPoint& truth_feature, const Eigen::Isometry3d& world_to_control,
                     const Eigen::Vector3d& stick_direction, std::vector<SensingFaultWindow> faults)
    : camera_(std::move(camera)),
      sensing_(std::move(sensing)),
      truth_feature_(truth_feature),
      world_to_control_(world_to_control),
      stick_direction_(stick_direction),
      faults_(std::move(faults)) {}

bool SimCamera::Active(SensingFaultWindow::Kind kind, double t) const {
  // (t accumulates substeps of the truth: compare with a tolerance far below a frame)
  constexpr double kEps = 1e-6;
  for (const auto& f : faults_)
    if (f.kind == kind && t >= f.from_s - kEps && t < f.to_s - kEps) return true;
  return false;
}

const RgbdFrame& SimCamera::Capture(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip, double t_s,
                                   const Eigen::Vector3d& stick_direction) {
  using Kind = SensingFaultWindow::Kind;
  // scripted faults that change what the camera sees
  camera_->set_hidden(VirtualCamera::kMarkerMesh, Active(Kind::kOccludeMarker, t_s) || Active(Kind::kNoObject, t_s));
  camera_->set_hidden(VirtualCamera::kObjectMesh, Active(Kind::kNoObject, t_s));
  const Eigen::Vector3d& stick = stick_direction.isZero() ? stick_direction_ : stick_direction;
  const RgbdFrame* frame = &camera_->Capture(truth_x, tool_tip, stick, t_s);
  // ... and faults of the sensor's output
  if (Active(Kind::kRepeatFrame, t_s) && previous_.index >= 0) {
    frame = &previous_;
  } else if (Active(Kind::kNanDepth, t_s)) {
    faulted_ = *frame;
    std::fill(faulted_.depth_m.begin(), faulted_.depth_m.end(), std::numeric_limits<float>::quiet_NaN());
    std::fill(faulted_.depth_mm.begin(), faulted_.depth_mm.end(), uint16_t{0});
    frame = &faulted_;
  }
  if (frame != &previous_) previous_ = *frame;
  return *frame;
}

Observation SimCamera::Observe(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip, double t_s) {
  const double t0 = NowS();
  const RgbdFrame& frame = Capture(truth_x, tool_tip, t_s);
  const double t1 = NowS();
  // perception, with the tool pose as the robot's kinematics give it (base frame: the
  // control frame's coordinates; only the camera's pose is uncertain)
  PerceptionClock clock = NowS;
  Observation obs = sensing_->Observe(frame, tool_tip, stick_direction_, clock);
  const double t2 = NowS();
  obs.truth_feature = TruthFeature(truth_x);
  stage_times_ = {{"render", 1e3 * (t1 - t0)}, {"perception", 1e3 * (t2 - t1)}};
  return obs;
}

}  // namespace softservo::sim

#include "rig/virtual_rig.h"

#include <stdexcept>

namespace softservo::rig {

GrabStatus VirtualFrames::Grab(RgbdFrame& frame, double /*timeout_s*/, std::string* /*why*/) {
  const MsmState& s = world_.truth_state();
  frame = camera_.Capture(s.x, world_.ToolTip(), s.t, arm_.StickDirection());
  return GrabStatus::kOk;
}

ForceReading VirtualForce::Latest() {
  ForceReading r;
  r.valid = true;
  r.force_n = world_.ToolForce();
  r.count = ++count_;
  return r;
}

RigHooks VirtualRigHooks(sim::SimWorld& world, sim::SimCamera& camera) {
  RigHooks hooks;
  hooks.on_moved = [&world](const Eigen::Vector3d& delta, double dt) { world.MoveTool(delta, dt); };
  hooks.truth_feature = [&world, &camera] { return camera.TruthFeature(world.truth_state().x); };
  return hooks;
}

sim::SimCamera& WorldSimCamera(sim::SimWorld& world) {
  auto* camera = dynamic_cast<sim::SimCamera*>(world.camera());
  if (!camera) throw std::runtime_error("--camera virtual needs the world's virtual camera (/sensing = camera)");
  return *camera;
}

}  // namespace softservo::rig

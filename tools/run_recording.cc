#include "tools/run_recording.h"

#include <filesystem>

#include "sim/camera_world.h"

namespace softservo {

std::string RecordRefusal(const Scenario& s, const std::string& dir) {
  if (s.sensing != Sensing::kCamera)
    return "--record needs /sensing = camera (a session holds camera frames); add --set /sensing=camera";
  if (!s.camera.noise || s.camera.depth_quantisation != 1e-3)
    return "--record needs the camera's 1 mm depth quantisation (/camera/noise/enabled = true, "
           "/camera/noise/depth_quantisation_mm = 1): a session stores depth as 16-bit mm, and the replay must "
           "perceive exactly what the run perceived";
  if (std::filesystem::exists(std::filesystem::path(dir) / "session.json"))
    return "--record: " + dir + " already holds a session (session.json); choose another folder";
  return {};
}

std::unique_ptr<RunRecording> StartRunRecording(const std::string& dir, const Scenario& scenario, SimulatedRun& exp,
                                                const std::string& config_text) {
  auto* camera = dynamic_cast<const sim::SimCamera*>(exp.world->camera());
  if (!camera) throw std::runtime_error("--record: the world has no simulated camera");
  rig::SessionInfo info;
  info.source = "run";
  info.intrinsics = camera->camera().intrinsics();
  info.X_bc_est = camera->sensing().X_bc_est();
  info.desired = exp.Desired();
  info.stick_direction = camera->stick_direction();
  info.stick_radius_m = scenario.stick_radius;
  info.frame_dt = scenario.loop.frame_dt;
  auto rec = std::make_unique<RunRecording>();
  rec->dir = dir;
  rec->writer = std::make_unique<rig::SessionWriter>(dir, info, config_text, scenario.camera.calibration_file);
  const sim::SimWorld* world = exp.world.get();
  const int tip = exp.truth.model->manipulated.at(0);
  auto probe = [camera, world, tip] {
    return rig::SensedFrame{&camera->last_frame(), world->truth_state().x.col(tip)};
  };
  rec->backend = std::make_unique<rig::RecordingBackend>(*exp.world, probe, *rec->writer, scenario.loop.frame_dt);
  return rec;
}

nlohmann::json RunRecording::Summary() const {
  return {{"session", dir}, {"frames", writer->frames()}, {"write_s", writer->seconds()}};
}

}  // namespace softservo

#include "sim/world.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace softservo::sim {

OracleMap BuildOracleMap(const TetMesh& coarse, const TetMesh& truth, const Eigen::Matrix3Xd& truth_x, double min_z) {
  OracleMap map;
  for (int i : coarse.boundary_nodes) {
    if (coarse.nodes(2, i) < min_z) continue;
    map.coarse_nodes.push_back(i);
    map.truth_points.push_back(EmbedOnSurface(truth, truth_x, coarse.nodes.col(i), min_z));
  }
  return map;
}

void SimWorld::SetThreads(int threads) {
  threads_ = threads;
  scratch_.Reserve(threads);
  if (implicit_) implicit_->Reserve(threads);
}

void SimWorld::SetImplicitTruth(ImplicitTruthOptions options) {
  implicit_ = std::make_unique<ImplicitTruth>(truth_, options);
  implicit_->Reserve(threads_);
}

SimWorld::SimWorld(const MsmModel& truth, MsmState state, const EmbeddedPoint& feature, OracleMap oracle,
                   ToolLimits robot, ForceSensor force_sensor, uint64_t seed)
    : truth_(truth),
      state_(std::move(state)),
      scratch_(truth),
      feature_(feature),
      oracle_(std::move(oracle)),
      robot_(robot),
      force_sensor_(force_sensor),
      rng_(seed) {
  if (truth.manipulated.size() != 1)
    throw std::invalid_argument("SimWorld: the truth needs exactly one manipulated node (the tool tip)");
  tip_ = truth.manipulated[0];
  for (int s = 0; s < truth.num_springs; ++s)
    if (truth.spring_a[s] == tip_ || truth.spring_b[s] == tip_) tip_springs_.push_back(s);
  force_tare_ = SpringForceOnTip();  // the F/T sensor is biased with the tool in contact at rest
}

void SimWorld::SetCamera(std::unique_ptr<WorldCamera> camera) { camera_ = std::move(camera); }

Eigen::Vector3d SimWorld::SpringForceOnTip() const {
  // (2) on the tip node: the force the object exerts on the tool
  return SpringForceOnNode(truth_, state_.x, tip_, tip_springs_);
}

Eigen::Vector3d SimWorld::ToolForce() const { return -(SpringForceOnTip() - force_tare_); }

Observation SimWorld::Sense() {
  Observation obs;
  if (!fault_.empty()) {
    obs.invalid_reason = "truth model faulted";
    return obs;
  }
  if (camera_) {
    obs = camera_->Observe(state_.x, state_.x.col(tip_), state_.t);
    // the camera's stages of this frame, beside the truth's of the last Act
    std::erase_if(stage_times_, [](const auto& st) { return st.first != "truth"; });
    for (const auto& st : camera_->StageTimes()) stage_times_.push_back(st);
  } else {
    obs.valid = true;
    obs.stamp_s = state_.t;
    obs.feature = feature_.Position(state_.x);
    obs.truth_feature = obs.feature;
    obs.observed_nodes = oracle_.coarse_nodes;
    obs.targets.resize(3, oracle_.truth_points.size());
    for (size_t k = 0; k < oracle_.truth_points.size(); ++k)
      obs.targets.col(k) = oracle_.truth_points[k].Position(state_.x);
    if (oracle_filter_) oracle_filter_(obs);
  }
  Eigen::Vector3d force = ToolForce();
  if (force_sensor_.noise_n > 0) {
    std::normal_distribution<double> noise(0.0, force_sensor_.noise_n);
    for (int c = 0; c < 3; ++c) force[c] += noise(rng_);
  }
  obs.force_n = force.norm();
  obs.tool_at_floor = state_.x(2, tip_) <= robot_.min_tip_z + 1e-9;
  return obs;
}

// The reference: the explicit substeps of truth.dt (AdvanceFrame, the packed path).
void SimWorld::AdvanceExplicit(const Eigen::Vector3d& delta, double frame_dt) {
  const double ratio = frame_dt / truth_.dt;
  const int substeps = static_cast<int>(std::lround(ratio));
  if (std::abs(ratio - substeps) > 1e-9 || substeps < 1)
    throw std::invalid_argument("SimWorld: frame time / truth dt = " + std::to_string(ratio) + " is not an integer");
  // the tool ramps over the frame's substeps: tip0 + delta (k + 1) / S, exact nonlinear
  // steps (AdvanceFrame: the packed path, bit-identical to a StepMsm loop)
  if (fault_.empty()) {
    FrameSpec frame;
    frame.substeps = substeps;
    frame.profile = ManipulationProfile::kRamp;
    frame.threads = threads_;
    delta_.col(0) = delta;
    if (!AdvanceFrame(truth_, state_, delta_, frame, scratch_))
      fault_ = "truth model: " + state_.fault.Describe();
  }
}

Eigen::Vector3d SimWorld::Act(const Eigen::Vector3d& velocity, double frame_dt) {
  // robot: speed limit, workspace floor, then acceleration limit, then the workspace box;
  // constant velocity over the frame (core/control/tool_limits.h)
  const ToolMotion motion = StopAtWorkspaceBox(
      LimitToolMotion(velocity, tool_velocity_, state_.x(2, tip_), robot_, frame_dt), state_.x.col(tip_), robot_);
  tool_velocity_ = motion.velocity;
  MoveTool(motion.delta, frame_dt);
  return motion.delta;
}

void SimWorld::MoveTool(const Eigen::Vector3d& delta, double frame_dt) {
  const auto start = std::chrono::steady_clock::now();
  if (implicit_) {
    if (fault_.empty() && !implicit_->AdvanceFrame(state_, delta, frame_dt, threads_))
      fault_ = "truth model: " + state_.fault.Describe();
  } else {
    AdvanceExplicit(delta, frame_dt);
  }
  // (the camera's stages from Sense, then the truth's from this frame)
  std::erase_if(stage_times_, [](const auto& st) { return st.first == "truth"; });
  stage_times_.emplace_back("truth",
                            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
}

}  // namespace softservo::sim

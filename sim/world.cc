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
  if (truth.manipulated.empty())
    throw std::invalid_argument("SimWorld: the truth needs a manipulated node (the tool tip)");
  tip_ = truth.manipulated[0];
  for (int s = 0; s < truth.num_springs; ++s)
    if (truth.spring_a[s] == tip_ || truth.spring_b[s] == tip_) tip_springs_.push_back(s);
  force_tare_ = SpringForceOnTip();  // the F/T sensor is biased with the tool in contact at rest
  for (size_t k = 1; k < truth.manipulated.size(); ++k) {
    const int tip = truth.manipulated[k];
    more_tips_.push_back(tip);
    std::vector<int32_t> springs;
    for (int s = 0; s < truth.num_springs; ++s)
      if (truth.spring_a[s] == tip || truth.spring_b[s] == tip) springs.push_back(s);
    more_tip_springs_.push_back(springs);
    more_force_tare_.push_back(SpringForceOnNode(truth_, state_.x, tip, springs));
    more_tool_velocity_.push_back(Eigen::Vector3d::Zero());
    more_robots_.push_back(robot);
  }
  if (!more_tips_.empty()) delta_.setZero(3, truth.manipulated.size());
}

void SimWorld::SetMoreTools(std::vector<ToolLimits> limits) {
  if (limits.size() != more_tips_.size())
    throw std::invalid_argument("SimWorld: " + std::to_string(more_tips_.size()) + " more tools, got limits for " +
                                std::to_string(limits.size()));
  more_robots_ = std::move(limits);
}

Eigen::Vector3d SimWorld::ToolForce(int tool) const {
  if (tool == 0) return ToolForce();
  const size_t k = static_cast<size_t>(tool - 1);
  return -(SpringForceOnNode(truth_, state_.x, more_tips_[k], more_tip_springs_[k]) - more_force_tare_[k]);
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
    if (!more_features_.empty()) {
      obs.more_features.resize(3, static_cast<Eigen::Index>(more_features_.size()));
      for (size_t p = 0; p < more_features_.size(); ++p) obs.more_features.col(p) = more_features_[p].Position(state_.x);
      obs.more_truth_features = obs.more_features;
    }
  }
  Eigen::Vector3d force = ToolForce();
  if (force_sensor_.noise_n > 0) {
    std::normal_distribution<double> noise(0.0, force_sensor_.noise_n);
    for (int c = 0; c < 3; ++c) force[c] += noise(rng_);
  }
  obs.force_n = force.norm();
  obs.tool_at_floor = state_.x(2, tip_) <= robot_.min_tip_z + 1e-9;
  // tools 2..M: their forces, each with its own noise after tool 1's draws
  for (size_t k = 0; k < more_tips_.size(); ++k) {
    Eigen::Vector3d f = ToolForce(static_cast<int>(k + 1));
    if (force_sensor_.noise_n > 0) {
      std::normal_distribution<double> noise(0.0, force_sensor_.noise_n);
      for (int c = 0; c < 3; ++c) f[c] += noise(rng_);
    }
    obs.more_force_n.push_back(f.norm());
  }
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

Eigen::Matrix3Xd SimWorld::ActTools(const Eigen::Matrix3Xd& velocities, double frame_dt) {
  if (velocities.cols() != num_tools())
    throw std::invalid_argument("SimWorld: " + std::to_string(num_tools()) + " tools, got " +
                                std::to_string(velocities.cols()) + " commands");
  if (more_tips_.empty()) return Backend::ActTools(velocities, frame_dt);
  Eigen::Matrix3Xd deltas(3, num_tools());
  for (int k = 0; k < num_tools(); ++k) {
    const int tip = k == 0 ? tip_ : more_tips_[k - 1];
    const ToolLimits& limits = k == 0 ? robot_ : more_robots_[k - 1];
    Eigen::Vector3d& velocity = k == 0 ? tool_velocity_ : more_tool_velocity_[k - 1];
    const ToolMotion motion = StopAtWorkspaceBox(
        LimitToolMotion(velocities.col(k), velocity, state_.x(2, tip), limits, frame_dt), state_.x.col(tip), limits);
    velocity = motion.velocity;
    deltas.col(k) = motion.delta;
  }
  const auto start = std::chrono::steady_clock::now();
  AdvanceExplicitTools(deltas, frame_dt);
  std::erase_if(stage_times_, [](const auto& st) { return st.first == "truth"; });
  stage_times_.emplace_back("truth",
                            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  return deltas;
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

void SimWorld::AdvanceExplicitTools(const Eigen::Matrix3Xd& deltas, double frame_dt) {
  if (implicit_) throw std::invalid_argument("SimWorld: the implicit truth moves one tool");
  const double ratio = frame_dt / truth_.dt;
  const int substeps = static_cast<int>(std::lround(ratio));
  if (std::abs(ratio - substeps) > 1e-9 || substeps < 1)
    throw std::invalid_argument("SimWorld: frame time / truth dt = " + std::to_string(ratio) + " is not an integer");
  if (!fault_.empty()) return;
  FrameSpec frame;
  frame.substeps = substeps;
  frame.profile = ManipulationProfile::kRamp;
  frame.threads = threads_;
  delta_ = deltas;
  if (!AdvanceFrame(truth_, state_, delta_, frame, scratch_)) fault_ = "truth model: " + state_.fault.Describe();
}

void SimWorld::MoveTool(const Eigen::Vector3d& delta, double frame_dt) {
  if (!more_tips_.empty()) {  // tool 1 moves, the others held
    Eigen::Matrix3Xd deltas = Eigen::Matrix3Xd::Zero(3, num_tools());
    deltas.col(0) = delta;
    AdvanceExplicitTools(deltas, frame_dt);
    return;
  }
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

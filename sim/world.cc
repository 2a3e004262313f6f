#include "sim/world.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace softservo::sim {
namespace {

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5),
// returned as barycentric weights (u, v, w) with point = u a + v b + w c.
Eigen::Vector3d ClosestOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                  const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {1 - v, v, 0};
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {1 - w, 0, w};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {0, 1 - w, w};
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return {1 - v - w, v, w};
}

}  // namespace

EmbeddedPoint EmbedOnSurface(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Vector3d& p,
                             double min_z) {
  EmbeddedPoint best;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (const auto& tri : mesh.boundary_triangles) {
    const Eigen::Vector3d a = x.col(tri[0]), b = x.col(tri[1]), c = x.col(tri[2]);
    if (a.z() < min_z && b.z() < min_z && c.z() < min_z) continue;
    const Eigen::Vector3d w = ClosestOnTriangle(p, a, b, c);
    const double d2 = (w[0] * a + w[1] * b + w[2] * c - p).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best.nodes = {tri[0], tri[1], tri[2]};
      best.weights = w;
    }
  }
  if (!std::isfinite(best_d2)) throw std::runtime_error("EmbedOnSurface: no boundary triangle above min_z");
  return best;
}

int NearestBoundaryNode(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Vector3d& p) {
  int best = -1;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (int i : mesh.boundary_nodes) {
    const double d2 = (x.col(i) - p).squaredNorm();
    if (d2 < best_d2) best_d2 = d2, best = i;
  }
  if (best < 0) throw std::runtime_error("NearestBoundaryNode: mesh has no boundary nodes");
  return best;
}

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

// The simulated world: a finer "truth" MSM of the object, a virtual robot whose stick
// tip holds the truth's manipulated node, a force sensor at the tip, and oracle sensing
// (feature and surface read from the truth, noise-free). It is a softservo::Backend.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/control/tool_limits.h"
#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/model/embedding.h"
#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "sim/truth_implicit.h"

namespace softservo::sim {

// Oracle correspondences: every coarse boundary node above `min_z` (at rest) gets the
// closest point of the truth's rest surface (EmbedOnSurface, core/model/embedding.h); p_hat
// is that point on the moving truth.
struct OracleMap {
  std::vector<int32_t> coarse_nodes;
  std::vector<EmbeddedPoint> truth_points;
};
OracleMap BuildOracleMap(const TetMesh& coarse, const TetMesh& truth, const Eigen::Matrix3Xd& truth_x,
                         double min_z);

// the virtual robot's limits: the tool's (one home with the rig's safety layer)

struct ForceSensor {
  double noise_n = 0.0;  // [N] std of white noise per axis, from the run's generator
};

// What the world asks of a camera (sensing = "camera"): an observation of the truth as it
// is now — rendered, perceived and mapped into the control frame by the implementation
// (sim/camera_sensing.h). Oracle sensing is used when the world has none.
class WorldCamera {
 public:
  virtual ~WorldCamera() = default;
  // `truth_x`: the truth's positions [m] (world frame); `tool_tip`: the stick's tip [m].
  virtual Observation Observe(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip, double t_s) = 0;
  // Per-stage times of the last Observe [ms] ("render", "perception", ...).
  virtual std::vector<std::pair<std::string, double>> StageTimes() const { return {}; }
};

class SimWorld final : public Backend {
 public:
  // `truth`'s manipulated nodes are the tool tips (tool 1 first; every tool with the
  // limits `robot` until SetMoreTools); `state` is its settled initial state; truth.dt
  // must divide the frame time.
  SimWorld(const MsmModel& truth, MsmState state, const EmbeddedPoint& feature, OracleMap oracle,
           ToolLimits robot, ForceSensor force_sensor, uint64_t seed);

  // Camera sensing instead of the oracle from now on (the camera reports positions in
  // the control frame, i.e. through its own calibrated pose, truth_feature included).
  void SetCamera(std::unique_ptr<WorldCamera> camera);
  const WorldCamera* camera() const { return camera_.get(); }  // null with oracle sensing
  WorldCamera* camera() { return camera_.get(); }

  // The truth advanced by backward Euler (sim/truth_implicit.h) instead of the explicit
  // substeps of truth.dt (the reference) from now on.
  void SetImplicitTruth(ImplicitTruthOptions options);
  const ImplicitTruth* implicit_truth() const { return implicit_.get(); }  // null: explicit
  // Oracle sensing: a filter of each frame's correspondences (observed_nodes, targets),
  // e.g. to the nodes a camera would see (sensing = oracle_visible); none: every one.
  using OracleFilter = std::function<void(Observation& obs)>;
  void SetOracleFilter(OracleFilter filter) { oracle_filter_ = std::move(filter); }

  // Several points and tools (docs/multipoint.md#wiring): points 2..F read by the oracle
  // (Observation::more_features), and tools 2..M's limits (one per tool after the first).
  void SetMoreFeatures(std::vector<EmbeddedPoint> features) { more_features_ = std::move(features); }
  void SetMoreTools(std::vector<ToolLimits> limits);
  int num_tools() const { return 1 + static_cast<int>(more_tips_.size()); }

  Observation Sense() override;
  Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) override;
  // Every tool through its own limits (LimitToolMotion, StopAtWorkspaceBox), then one
  // frame of the truth with all of them moving.
  Eigen::Matrix3Xd ActTools(const Eigen::Matrix3Xd& velocities, double frame_dt) override;
  // Moves the tool by `delta` [m] over one frame of frame_dt (a ramp over the truth's
  // substeps) without the robot's limits: Act after its limits, and the rig's virtual
  // lab (sim/virtual_lab.h), whose arm has made `delta` itself.
  void MoveTool(const Eigen::Vector3d& delta, double frame_dt);
  Eigen::Vector3d ToolTip() const { return state_.x.col(tip_); }  // [m] world frame
  // The truth, its camera and its force sensor share nothing with the loop's stages; a
  // caller that reads the camera between frames (a video of what it saw) turns it off:
  // beside the controller the camera has already seen the next frame by then.
  bool RunsBesideController() const override { return beside_controller_; }
  void SetRunsBesideController(bool beside) { beside_controller_ = beside; }
  std::string Fault() const override { return fault_; }
  std::vector<std::pair<std::string, double>> StageTimes() const override { return stage_times_; }
  // the truth's advance: 1 or 2 threads (the second one is started here, not in a frame)
  void SetThreads(int threads) override;

  const MsmState& truth_state() const { return state_; }
  Eigen::Vector3d ToolForce() const;  // [N] force the tool applies to the object, tared
  Eigen::Vector3d ToolForce(int tool) const;  // [N] the same for tool `tool` (0: ToolForce())

 private:
  Eigen::Vector3d SpringForceOnTip() const;
  void AdvanceExplicit(const Eigen::Vector3d& delta, double frame_dt);
  void AdvanceExplicitTools(const Eigen::Matrix3Xd& deltas, double frame_dt);

  const MsmModel& truth_;
  MsmState state_;
  PropagationState scratch_;  // for AdvanceFrame (the packed layout of the truth, its second thread)
  EmbeddedPoint feature_;
  OracleMap oracle_;
  ToolLimits robot_;
  ForceSensor force_sensor_;
  std::mt19937_64 rng_;
  int tip_;
  std::vector<int32_t> tip_springs_;
  Eigen::Vector3d tool_velocity_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d force_tare_ = Eigen::Vector3d::Zero();
  std::string fault_;
  std::vector<std::pair<std::string, double>> stage_times_;
  std::unique_ptr<WorldCamera> camera_;
  std::unique_ptr<ImplicitTruth> implicit_;
  OracleFilter oracle_filter_;
  int threads_ = 1;
  bool beside_controller_ = true;
  Eigen::Matrix3Xd delta_ = Eigen::Matrix3Xd::Zero(3, 1);  // [m] the tip's displacement of a frame
  // tools 2..M (empty with one tool): tips, their springs, tares, velocities and limits
  std::vector<int> more_tips_;
  std::vector<std::vector<int32_t>> more_tip_springs_;
  std::vector<Eigen::Vector3d> more_force_tare_, more_tool_velocity_;
  std::vector<ToolLimits> more_robots_;
  std::vector<EmbeddedPoint> more_features_;  // points 2..F
};

}  // namespace softservo::sim

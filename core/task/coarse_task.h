// The coarse task, the controller's side of an experiment (Pinocchio / MuJoCo style: a
// plain model struct and free functions over it): the coarse MSM built on a mesh, the
// feature point embedded on its surface, the manipulated node, the target (one value:
// core/task/target.h), and what camera sensing of the task needs — perception's
// settings and the stick's geometry. `run`, `rig`, `plan` and `replay` build it the same
// way: a CoarseTaskSpec from the scenario (scenario/scenario_file.h, ScenarioTask), then
// BuildCoarseTask on the coarse mesh. Nothing of the simulated world reaches it: the
// world (sim/) or the rig's devices attach the sensing afterwards.
//
// Pure computation: no files, no clock, no device.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/model/msm.h"
#include "core/perception/perception.h"
#include "core/task/target.h"

namespace softservo {

// [m] surface above this height counts as the object's top, not its face on the table
// (the feature's embedding, the oracle's correspondences)
inline constexpr double kTableClearance = 1e-3;

// [m] perception removes the stick's points this far above the stick's top: the flange
// and the force sensor on the stick's axis
inline constexpr double kStickRemovalAbove = 0.25;

// The tool's stick: a rod from the tip up to the flange.
struct StickGeometry {
  double radius = 0;  // [m] (/robot/stick_radius_mm)
  double length = 0;  // [m] (/robot/stick_length_mm)
};

// The coarse task as stated, table frame, SI: what BuildCoarseTask needs.
struct CoarseTaskSpec {
  MsmParams params;                // the coarse MSM's (dt = 1 / the coarse rate; no weight by default)
  double fixed_below_x = 0;        // [m] nodes with x below this are fixed (the restricted side)
  // [m] the manipulated node is the coarse boundary node nearest this point: the
  // scenario's point on the object at rest, or (rig, replay) the arm's start tip
  Eigen::Vector3d manipulated_point = Eigen::Vector3d::Zero();
  Eigen::Vector3d feature_point = Eigen::Vector3d::Zero();  // [m] the feature on the object at rest
  TaskTarget target;               // x_f^des, fixed or from the first observation
  // Several points (docs/multipoint.md#wiring): features 2..F with their targets, tools
  // 2..M (each its boundary node nearest the point), and every feature's weight; empty:
  // one feature, one tool
  std::vector<Eigen::Vector3d> more_feature_points;  // [m] (F - 1)
  std::vector<TaskTarget> more_targets;              // (F - 1)
  std::vector<Eigen::Vector3d> more_manipulated_points;  // [m] (M - 1)
  Eigen::VectorXd feature_weights;                   // [-] (F) w_p > 0; empty: all 1
  StickGeometry stick;
  PerceptionConfig perception;     // camera sensing's settings (CameraPerception)
};

// Perception's settings for camera sensing of the task (the simulated camera's, the rig's,
// the replay's): the crop box [m] (table frame: CameraSensing places it), the stick
// removed over its length + kStickRemovalAbove, a 3 mm voxel filter, at least 1000 object
// points, the marker's radius [m] (its expected area).
PerceptionConfig CameraPerception(const Eigen::Vector3d& crop_min, const Eigen::Vector3d& crop_max,
                                  const StickGeometry& stick, double marker_radius);

// The coarse task built: its model, and the loop's part of the setup on it.
struct CoarseTask {
  CoarseTaskSpec spec;
  TetMesh mesh;
  std::unique_ptr<MsmModel> model;  // (setup.model points here)
  // model, rest state, feature, target (spec.target); `correspond` is the sensing's,
  // set by whoever attaches it (camera sensing: MakeCameraCorrection)
  CoarseSetup setup;
  int manipulated_node = -1;
  std::vector<int> more_manipulated_nodes;  // tools 2..M
};

// Builds the task on `mesh`: the nodes below spec.fixed_below_x fixed, the boundary node
// nearest spec.manipulated_point manipulated, spec.feature_point embedded on the surface
// above kTableClearance, the state at rest. Throws std::runtime_error when the
// manipulated node lies in the fixed region (MsmBuildError for an unstable model).
CoarseTask BuildCoarseTask(const CoarseTaskSpec& spec, TetMesh mesh);

}  // namespace softservo

// The wiring of a simulated experiment (Fig. 1's right-hand side), in stages that each
// command composes as it needs:
//   (a) the coarse task (core/task/coarse_task.h): the controller's coarse MSM from a
//       mesh — model, rest state, feature, target — what the loop, `rig`, `plan` and
//       `replay` need; no truth;
//   (b) SettledTruth: the truth MSM from its mesh, settled under gravity (what `scan`,
//       `calibrate --simulate` and the simulated world need);
//   (c) the sensing attached to either: the simulated world on (b) with oracle or
//       virtual-camera sensing, the camera's correction on (a) — AttachSimulatedWorld,
//       which `run` calls; the virtual lab (sim/virtual_lab.h) for `rig --camera virtual`.
// `run` composes all three into a SimulatedRun; the desired point of a run is defined
// by the truth (the task's target resolved on the truth's settled feature): the run's
// true error is the simulator's score.
//
// The meshes come from the caller (tools/ meshes the shape with Gmsh through its cache,
// or scans the settled truth): sim/ does no file I/O.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/model/msm.h"
#include "core/perception/perception.h"
#include "core/task/coarse_task.h"
#include "sim/scenario.h"
#include "sim/world.h"

namespace softservo {

namespace sim {
class SimCamera;  // sim/camera_world.h
}

using ExperimentLog = std::function<void(const std::string&)>;

// (b) The truth settled under gravity on the table.
struct SettledTruth {
  TetMesh mesh;
  std::unique_ptr<MsmModel> model;  // the truth's model with the tool's node manipulated
  MsmParams params;                 // its parameters (dt = frame_dt / substeps)
  int substeps = 1;                 // explicit substeps per frame
  int64_t settle_steps = 0;
  MsmState state;                   // settled, v = 0, t = 0
  EmbeddedPoint feature;            // the marker's point on the truth's surface
  std::vector<EmbeddedPoint> more_features;  // points 2..F on it (/task/features; empty: one)
  double height_rest = 0, height_settled = 0;  // [m] the top before and after settling
  nlohmann::json info;              // nodes, stiffness, dt, sag, stability, ...
};

// Builds and settles (b) on `mesh`; throws std::runtime_error when the truth does not
// settle within 60 s. `log` receives progress lines.
SettledTruth SettleTruth(const Scenario& s, TetMesh mesh, const ExperimentLog& log = {});

// (c) for `run`: the simulated world on the truth with the scenario's sensing, the
// camera's correction on the coarse model, and the truth-defined desired point: the
// coarse task's target resolved on the truth's settled feature (table frame), then, with
// the camera, where the camera should see it (mapped like the feature, by its
// SimCamera::world_to_control): the task's target is a FixedDesired from here on.
struct SimulatedRun {
  CoarseTask coarse;
  SettledTruth truth;
  std::unique_ptr<sim::SimWorld> world;
  std::unique_ptr<TetMesh> camera_truth_mesh;  // the mesh the virtual camera draws (stable address)
  nlohmann::json info;  // what was built: {"coarse", "truth", "camera", ...}
  // [m] x_f^des, control frame (the coarse task's target, resolved)
  Eigen::Vector3d Desired() const { return *KnownDesired(coarse.setup.target); }
};

SimulatedRun AttachSimulatedWorld(const Scenario& s, CoarseTask coarse, SettledTruth truth);

// Where the scenario's virtual camera renders from (world = table frame): with
// /camera/calibration_file, the file's camera pose (a run that predicts a rig's puts its
// camera where the lab's calibration says the real one is); without, the look from
// /camera/eye_mm at /camera/target_mm.
Eigen::Isometry3d SimCameraPose(const CameraScenario& cam);

// The scenario's virtual camera on a truth (drawn from `mesh`, which must outlive it):
// rendering from SimCameraPose, perceiving through it times the scenario's calibration
// error (/camera/calibration_*_deg, _mm; none: perception's pose is the render's), with
// perception's settings for the crop box and the stick (core/task's CameraPerception).
std::unique_ptr<sim::SimCamera> MakeSimCamera(const Scenario& s, const SettledTruth& truth, const TetMesh& mesh);

// The scenario's manipulated and feature points on the object at rest [m].
Eigen::Vector3d ManipulatedPoint(const Scenario& s);
Eigen::Vector3d FeaturePoint(const Scenario& s);

}  // namespace softservo

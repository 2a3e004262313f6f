// The wiring of one simulated experiment (Fig. 1's right-hand side): from a Scenario and
// its two meshes, the controller's coarse MSM, the truth MSM settled under gravity, the
// simulated world (robot, force sensor, oracle or virtual-camera sensing) and the loop's
// CoarseSetup (model, rest state, feature, desired point, correction).
//
// The meshes come from the caller (tools/ meshes the shape with Gmsh through its cache,
// or scans the settled truth): sim/ does no file I/O.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/perception/perception.h"
#include "core/model/msm.h"
#include "sim/scenario.h"
#include "sim/world.h"

namespace softservo {

// The two meshes of an experiment: the controller's (coarse) and the truth's.
struct ExperimentMeshes {
  TetMesh coarse, truth;
};

// A built experiment: meshes, both models, the world and the controller's setup.
struct Experiment {
  TetMesh coarse_mesh, truth_mesh;
  std::unique_ptr<MsmModel> coarse, truth;
  std::unique_ptr<sim::SimWorld> world;
  CoarseSetup setup;
  std::unique_ptr<TetMesh> camera_truth_mesh;  // the mesh the virtual camera draws (stable address)
  nlohmann::json info;  // what was built: node counts, stability, truth dt, sag, ...
};

// Perception's settings for camera sensing (the simulated camera's and the rig's).
PerceptionConfig CameraPerceptionConfig();

using ExperimentLog = std::function<void(const std::string&)>;

// Builds the experiment of s on the given meshes. `log` receives progress lines. Throws
// std::runtime_error when the manipulated point lies in the fixed region or the truth
// does not settle within 60 s.
Experiment BuildExperiment(const Scenario& s, ExperimentMeshes meshes, const ExperimentLog& log = {});

}  // namespace softservo

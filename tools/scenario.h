// Scenario files: every setting of one run, validated strictly (tools/io/json_reader.h),
// and the construction of the simulated experiment they describe. Field reference:
// docs/scenario.md (checked against ScenarioKeys() by a test).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"
#include "core/mesh/tet_mesh.h"
#include "core/model/msm.h"
#include "core/perception/rgbd.h"
#include "sim/virtual_camera.h"
#include "sim/world.h"

namespace softservo {

// A window of simulated sensing faults (camera sensing), for robustness tests.
struct SensingFault {
  std::string kind;    // "occlude_marker" | "no_object" | "nan_depth" | "repeat_frame"
  double from_s = 0;   // [s] simulation time the fault starts
  double to_s = 0;     // [s] ... and ends (exclusive)
};

// The virtual RGB-D camera (sensing = "camera"); all in the world (table) frame.
struct CameraScenario {
  CameraIntrinsics intrinsics;                                  // D435-like 640x480 by default
  Eigen::Vector3d eye = Eigen::Vector3d(0.0, -0.25, 0.45);       // [m] true optical centre
  Eigen::Vector3d target = Eigen::Vector3d(0.0, 0.0, 0.02);      // [m] point on the optical axis
  // eye-to-hand calibration error: the pose perception uses is the true one times
  // this error (rotation about the camera's own axes, then translation in them)
  Eigen::Vector3d calibration_rotation_deg = Eigen::Vector3d::Zero();  // [deg] (x, y, z)
  Eigen::Vector3d calibration_translation = Eigen::Vector3d::Zero();   // [m]
  bool noise = true;                       // false: a perfect depth and colour sensor
  double depth_std_at_half_m = 0.0015;     // [m] depth noise std at z = 0.5 m (grows with z^2)
  double depth_quantisation = 0.001;       // [m]
  double grazing_deg = 75.0;               // [deg] no depth where the view ray is this oblique
  double color_std = 2.0;                  // [8-bit levels] colour noise std
  double drop_probability = 0.0;           // per frame: the previous frame is delivered again
  int latency_frames = 0;                  // frames between acquisition and delivery
  double marker_radius = 0.006;            // [m] the green marker disc at the feature point
  std::vector<SensingFault> faults;
};

struct Scenario {
  std::string name;
  uint64_t seed = 1;
  // object
  std::string shape = "half-ellipsoid";
  Eigen::Vector3d size = Eigen::Vector3d(0.10, 0.07, 0.06);  // [m]
  double fixed_below_x = -0.085;   // [m] nodes with x < this are fixed (the restricted side)
  // coarse model (the controller's)
  int coarse_nodes = 7103;
  Eigen::Vector3d coarse_stiffness = Eigen::Vector3d(30, 10, 30);  // [N/m]
  double coarse_damping = 0.35;    // [N s/m]
  double coarse_node_mass = 0.0;   // [kg]; 0 = D^2 / (4 k_max)
  double coarse_rate = 600.0;      // [Hz]
  double coarse_weight_density = 0.0;  // [kg/m^3]; 0: the rest shape already carries the weight
  // where the coarse mesh comes from: "geometry" (the shape meshed by Gmsh) or "scan"
  // (the settled truth scanned by the virtual camera from coarse_scan_views views and
  // meshed, tools/scan.h)
  std::string coarse_source = "geometry";
  int coarse_scan_views = 4;
  // truth
  int truth_nodes = 20000;
  // the truth's K is that of a reference MSM of kTruthReferenceNodes nodes [N/m],
  // rescaled to the truth's own resolution
  static constexpr int kTruthReferenceNodes = 7103;
  Eigen::Vector3d truth_reference_stiffness = Eigen::Vector3d(30, 10, 30);
  double truth_stiffness_scale = 1.0;   // true K / continuum-equivalent of the coarse K
  double truth_stiffness_variation = 0.0;  // relative std of a per-spring factor (seeded)
  double truth_damping_per_s = 10.0;  // [1/s] alpha of D_i = alpha m_i; 0: 2 sqrt(m k_max)
  double truth_damping_scale = 1.0;
  double truth_density = 1000.0;   // [kg/m^3] physical, for the weight
  double truth_settle_speed = 2e-4;  // [m/s]
  // task
  Eigen::Vector2d feature_xy = Eigen::Vector2d(-0.02, 0.0);      // [m] on the top surface
  Eigen::Vector2d manipulated_xy = Eigen::Vector2d(0.055, 0.0);  // [m]
  Eigen::Vector3d initial_error = Eigen::Vector3d(0.035, -0.030, 0.010);  // [m] e(0) = x_f - x_des
  // loop
  LoopConfig loop;
  sim::RobotLimits robot;
  sim::ForceSensor force_sensor;
  std::string sensing = "oracle";
  CameraScenario camera;
  double frame_rate = 30.0;  // [Hz]
};

// Parses and validates; throws io::ScenarioError listing every problem. `resolved`
// receives the complete scenario with every default filled in.
Scenario ParseScenario(const nlohmann::json& doc, const std::string& file, nlohmann::json* resolved);

// Every key a scenario may hold, as JSON pointers (for the docs check).
std::vector<std::string> ScenarioKeys();

// A built experiment: meshes, both models, the world and the controller's setup.
struct Experiment {
  TetMesh coarse_mesh, truth_mesh;
  std::unique_ptr<MsmModel> coarse, truth;
  std::unique_ptr<sim::SimWorld> world;
  CoarseSetup setup;
  std::unique_ptr<TetMesh> camera_truth_mesh;  // the mesh the virtual camera draws (stable address)
  nlohmann::json info;  // what was built: node counts, stability, truth dt, sag, ...
};

// The default mesh cache: $SOFTSERVO_CACHE, else $XDG_CACHE_HOME/softservo, else
// ~/.cache/softservo.
std::string DefaultCacheDir();

// The CPUs this process may run on (its affinity mask: taskset, a Slurm allocation).
int AvailableCpus();

// Builds the experiment (meshes through the cache). `log` receives progress lines.
Experiment BuildExperiment(const Scenario& s, const std::string& cache_dir,
                           const std::function<void(const std::string&)>& log = {});

// The per-image sensor noise of the scenario's camera (/camera/noise/...), without
// frame drops or latency (the caller adds those where frames are delivered in time).
sim::SensorNoise CameraImageNoise(const CameraScenario& cam);

// Top-surface point above (x, y) of the shape at rest [m].
Eigen::Vector3d SurfacePoint(const Scenario& s, const Eigen::Vector2d& xy);

}  // namespace softservo

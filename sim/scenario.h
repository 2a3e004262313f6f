// The description of one simulated experiment: the object, both models, the task, the
// loop, the robot, the sensors and the virtual camera, in SI units. Filled from a scenario
// file by scenario/scenario_file.h (ParseScenario, the key table: docs/scenario.md); built into
// models and a world by sim/experiment.h.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"
#include "core/perception/rgbd.h"
#include "core/util/enum_names.h"
#include "sim/camera_world.h"
#include "sim/virtual_camera.h"
#include "sim/world.h"

namespace softservo {

// The scenario's choices, as enums once parsed; their names in files (and the key table's
// choices, scenario/scenario_keys.cc) are the tables beside them (core/util/enum_names.h).
enum class ObjectShape { kHalfEllipsoid, kSlab };
inline constexpr EnumName<ObjectShape> kObjectShapeNames[] = {{ObjectShape::kHalfEllipsoid, "half-ellipsoid"},
                                                              {ObjectShape::kSlab, "slab"}};
static_assert(NamesEveryValue(kObjectShapeNames));
constexpr const char* ObjectShapeName(ObjectShape shape) { return NameOf(kObjectShapeNames, shape); }

enum class CoarseSource { kGeometry, kScan };
inline constexpr EnumName<CoarseSource> kCoarseSourceNames[] = {{CoarseSource::kGeometry, "geometry"},
                                                                {CoarseSource::kScan, "scan"}};
static_assert(NamesEveryValue(kCoarseSourceNames));
constexpr const char* CoarseSourceName(CoarseSource source) { return NameOf(kCoarseSourceNames, source); }

enum class TruthIntegrator { kExplicit, kImplicit };  // (sim/truth_implicit.h)
inline constexpr EnumName<TruthIntegrator> kTruthIntegratorNames[] = {{TruthIntegrator::kExplicit, "explicit"},
                                                                      {TruthIntegrator::kImplicit, "implicit"}};
static_assert(NamesEveryValue(kTruthIntegratorNames));

// oracle: every coarse surface node above the table corrected from the truth;
// oracle_visible: only those the camera would see (its visibility test, true pose)
enum class Sensing { kOracle, kCamera, kOracleVisible };
inline constexpr EnumName<Sensing> kSensingNames[] = {
    {Sensing::kOracle, "oracle"}, {Sensing::kCamera, "camera"}, {Sensing::kOracleVisible, "oracle_visible"}};
static_assert(NamesEveryValue(kSensingNames));
constexpr const char* SensingName(Sensing sensing) { return NameOf(kSensingNames, sensing); }

// Every field below is set by ParseScenario (scenario/scenario_file.h) from the scenario file,
// with the defaults of the key table (scenario/scenario_keys.cc, docs/scenario.md): the
// initialisers here are zeros, not defaults.

// The virtual RGB-D camera (sensing = camera); all in the world (table) frame.
struct CameraScenario {
  CameraIntrinsics intrinsics;
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();     // [m] true optical centre
  Eigen::Vector3d target = Eigen::Vector3d::Zero();  // [m] point on the optical axis
  // eye-to-hand calibration error: the pose perception uses is the true one times
  // this error (rotation about the camera's own axes, then translation in them)
  Eigen::Vector3d calibration_rotation_deg = Eigen::Vector3d::Zero();  // [deg] (x, y, z)
  Eigen::Vector3d calibration_translation = Eigen::Vector3d::Zero();   // [m]
  // /camera/calibration_file (the path as resolved; "" none) and its camera pose in the
  // table frame: the virtual camera then renders from it, in place of eye -> target
  // (SimCameraPose, sim/experiment.h), and perception starts from it
  std::string calibration_file;
  std::optional<Eigen::Isometry3d> calibrated_pose;
  bool noise = false;                  // false: a perfect depth and colour sensor
  double depth_std_at_half_m = 0;      // [m] depth noise std at z = 0.5 m (grows with z^2)
  double depth_quantisation = 0;       // [m]
  double grazing_deg = 0;              // [deg] no depth where the view ray is this oblique
  double color_std = 0;                // [8-bit levels] colour noise std
  double drop_probability = 0;         // per frame: the previous frame is delivered again
  int latency_frames = 0;              // frames between acquisition and delivery
  double marker_radius = 0;            // [m] the green marker disc at the feature point
  // [m] perception's crop box, table frame (/camera/crop_*_mm): the object's points only inside it
  Eigen::Vector3d crop_min = Eigen::Vector3d::Zero(), crop_max = Eigen::Vector3d::Zero();
  std::vector<sim::SensingFaultWindow> faults;
};

struct Scenario {
  std::string name;
  uint64_t seed = 0;
  // object
  ObjectShape shape = ObjectShape::kHalfEllipsoid;
  Eigen::Vector3d size = Eigen::Vector3d::Zero();  // [m]
  double fixed_below_x = 0;        // [m] nodes with x < this are fixed (the restricted side)
  // coarse model (the controller's)
  int coarse_nodes = 0;
  Eigen::Vector3d coarse_stiffness = Eigen::Vector3d::Zero();  // [N/m]
  double coarse_damping = 0;       // [N s/m]
  double coarse_node_mass = 0;     // [kg]; 0 = D^2 / (4 k_max)
  double coarse_rate = 0;          // [Hz]
  double coarse_weight_density = 0;  // [kg/m^3]; 0: the rest shape already carries the weight
  // where the coarse mesh comes from: the shape meshed by Gmsh, or the settled truth
  // scanned by the virtual camera from coarse_scan_views views (sim/scan.h) and meshed (tools/scan.h)
  CoarseSource coarse_source = CoarseSource::kGeometry;
  int coarse_scan_views = 0;
  // /coarse/mesh_file as resolved ("" none): the coarse mesh is read from this file (a
  // scan of the real object, `softservo scan --camera SESSION`) instead of coarse_source
  std::string coarse_mesh_file;
  // truth
  int truth_nodes = 0;
  // the truth's K is that of a reference MSM of kTruthReferenceNodes nodes [N/m],
  // rescaled to the truth's own resolution
  static constexpr int kTruthReferenceNodes = 7103;
  Eigen::Vector3d truth_reference_stiffness = Eigen::Vector3d::Zero();
  double truth_stiffness_scale = 0;      // true K / continuum-equivalent of the coarse K
  double truth_stiffness_variation = 0;  // relative std of a per-spring factor (seeded)
  double truth_damping_per_s = 0;        // [1/s] alpha of D_i = alpha m_i; 0: 2 sqrt(m k_max)
  double truth_damping_scale = 0;
  double truth_density = 0;        // [kg/m^3] physical, for the weight
  double truth_settle_speed = 0;   // [m/s]
  TruthIntegrator truth_integrator = TruthIntegrator::kExplicit;
  int truth_implicit_substeps = 1;       // backward-Euler steps per frame
  double truth_implicit_tolerance = 0;   // CG tolerance (sim::ImplicitTruthOptions)
  // task
  Eigen::Vector2d feature_xy = Eigen::Vector2d::Zero();      // [m] on the top surface
  Eigen::Vector2d manipulated_xy = Eigen::Vector2d::Zero();  // [m]
  // [m] e(0) = x_f - x_des; required (/task/initial_error_mm): NaN until set
  Eigen::Vector3d initial_error = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  // [m] x_f^des, absolute, table frame (/task/desired_mm); empty: from e(0) (run: the
  // settled truth's feature - e(0); rig: the first valid observed feature - e(0)). The
  // two keys as the file gives them: the task's target, one value, is made of them by
  // ScenarioTask (scenario/scenario_file.h; core/task/target.h)
  std::optional<Eigen::Vector3d> desired;
  // Several feature points and tools (/task/features, /task/manipulated;
  // docs/multipoint.md#wiring): point 1 and tool 1 are the fields above (the arrays' first
  // entries replace them); these are points 2..F and tools 2..M (empty: one each).
  struct FeaturePoint {
    Eigen::Vector2d xy = Eigen::Vector2d::Zero();  // [m] on the top surface
    // [m] e_p(0) (control frame, /task/error_frame applied), or the desired point (table frame)
    Eigen::Vector3d initial_error = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
    std::optional<Eigen::Vector3d> desired;
    double weight = 1;  // [-] w_p > 0 (relative, (M6))
  };
  struct Tool {
    Eigen::Vector2d xy = Eigen::Vector2d::Zero();  // [m] on the top surface
    ToolLimits limits;                             // the virtual robot's limits of this tool
    double force_limit = 0;                        // [N] stop (force_limit) above this force on it
  };
  double feature_weight = 1;  // [-] point 1's w_1
  std::vector<FeaturePoint> more_features;
  std::vector<Tool> more_tools;
  // [m] (3 x M) /task/manipulated/k/reach_mm: the targets of every feature are where the
  // settled truth puts it with tool k moved by column k (reachable by construction:
  // AttachSimulatedWorld); empty: none given (each feature's own error or desired point)
  Eigen::Matrix3Xd reach;
  int num_features() const { return 1 + static_cast<int>(more_features.size()); }
  int num_tools() const { return 1 + static_cast<int>(more_tools.size()); }
  // loop
  LoopConfig loop;
  ToolLimits robot;
  // [m] the tool's stick (/robot/stick_radius_mm, stick_length_mm): a rod from the tip
  double stick_radius = 0, stick_length = 0;
  sim::ForceSensor force_sensor;
  Sensing sensing = Sensing::kOracle;
  CameraScenario camera;
  double frame_rate = 0;  // [Hz]
  // The resolved values of the scenario keys that reach the scanned coarse mesh, as JSON
  // text (scenario/scenario_keys.h ScanInputs, set by ParseScenario): the scan's cache key
  // is made of these, not of the fields above, so a scenario changed after parsing must
  // be parsed again (with --set) for its scan to be looked up anew.
  std::string scan_inputs;
};

// The per-image sensor noise of the scenario's camera (/camera/noise/...), without
// frame drops or latency (the caller adds those where frames are delivered in time).
sim::SensorNoise CameraImageNoise(const CameraScenario& cam);

// Top-surface point above (x, y) of the shape at rest [m].
Eigen::Vector3d SurfacePoint(const Scenario& s, const Eigen::Vector2d& xy);

}  // namespace softservo

#include "tools/scenario.h"

#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>

#include "core/loop/camera_sensing.h"
#include "sim/camera_world.h"
#include "sim/virtual_camera.h"
#include "tools/io/gmsh_io.h"
#include "tools/io/json_reader.h"
#include "tools/scan.h"

namespace softservo {
namespace {

Eigen::VectorXd V(std::initializer_list<double> values) {
  Eigen::VectorXd v(values.size());
  int i = 0;
  for (double x : values) v[i++] = x;
  return v;
}

}  // namespace

Scenario ParseScenario(const nlohmann::json& doc, const std::string& file, nlohmann::json* resolved) {
  io::JsonReader r(doc, file);
  Scenario s;
  s.name = r.String("/name", "unnamed");
  r.Ignore("/description");
  r.Ignore("/notes");
  s.seed = static_cast<uint64_t>(r.Integer("/seed", 1, 0, 2147483647));
  // object
  s.shape = r.String("/object/shape", "half-ellipsoid", {"half-ellipsoid", "slab"});
  const Eigen::Vector3d default_size = (s.shape == "slab" ? Eigen::Vector3d(200, 150, 10) : Eigen::Vector3d(100, 70, 60));
  s.size = 1e-3 * r.Vector("/object/size_mm", default_size, 5, 2000, "mm");
  s.fixed_below_x = 1e-3 * r.Number("/object/fixed_below_x_mm", -85, -2000, 2000, "mm");
  // coarse model
  s.coarse_nodes = r.Integer("/coarse/nodes", 7103, 50, 2000000);
  s.coarse_stiffness = r.Vector("/coarse/stiffness_n_per_m", V({30, 10, 30}), 1e-6, 1e9, "N/m");
  s.coarse_damping = r.Number("/coarse/damping_ns_per_m", 0.35, 0, 1e6, "N s/m");
  s.coarse_node_mass = 1e-3 * r.Number("/coarse/node_mass_g", 0, 0, 1e6, "g (0 = D^2/(4 k_max))");
  s.coarse_rate = r.Number("/coarse/rate_hz", 600, 1, 1e6, "Hz");
  s.coarse_weight_density = r.Number("/coarse/weight_density_kg_per_m3", 0, 0, 1e5, "kg/m^3");
  // --- coarse model from the scan (tools/scan.h) ---
  s.coarse_source = r.String("/coarse/source", "geometry", {"geometry", "scan"});
  s.coarse_scan_views = r.Integer("/coarse/scan_views", 4, 1, 64);
  // --- end coarse model from the scan ---
  // truth
  s.truth_nodes = r.Integer("/truth/nodes", 20000, 50, 5000000);
  s.truth_reference_stiffness = r.Vector("/truth/reference_stiffness_n_per_m", V({30, 10, 30}), 1e-6, 1e9, "N/m");
  s.truth_stiffness_scale = r.Number("/truth/stiffness_scale", 1.0, 1e-3, 1e3, "");
  s.truth_stiffness_variation = r.Number("/truth/stiffness_variation", 0.0, 0, 2, "");
  s.truth_damping_per_s = r.Number("/truth/damping_per_s", 10.0, 0, 1e4, "1/s");
  s.truth_damping_scale = r.Number("/truth/damping_scale", 1.0, 1e-3, 1e3, "");
  s.truth_density = r.Number("/truth/density_kg_per_m3", 1000, 0, 1e5, "kg/m^3");
  s.truth_settle_speed = 1e-3 * r.Number("/truth/settle_speed_mm_per_s", 0.2, 1e-6, 1e3, "mm/s");
  // task
  s.feature_xy = 1e-3 * r.Vector("/task/feature_xy_mm", V({-20, 0}), -2000, 2000, "mm").head<2>();
  s.manipulated_xy = 1e-3 * r.Vector("/task/manipulated_xy_mm", V({55, 0}), -2000, 2000, "mm").head<2>();
  s.initial_error = 1e-3 * r.Vector("/task/initial_error_mm", V({0, 0, 0}), -1000, 1000, "mm", true).head<3>();
  // the paper does not say in which frame Table I's errors are; "camera-down" reads them
  // in the frame of a camera above the table looking straight down (x right, y and z
  // opposite to the table's: R = diag(1, -1, -1)), the frame the controller works in
  if (r.String("/task/error_frame", "table", {"table", "camera-down"}) == "camera-down")
    s.initial_error = Eigen::Vector3d(s.initial_error.x(), -s.initial_error.y(), -s.initial_error.z());
  // controller
  LoopConfig& loop = s.loop;
  const std::vector<std::string> controllers = {"pa", "static", "pid", "jacobian"};
  const std::string controller = r.String("/controller/type", "pa", controllers);
  // (an invalid name is already recorded as an error; parse a valid stand-in meanwhile)
  loop.controller = ParseControllerKind(
      std::find(controllers.begin(), controllers.end(), controller) != controllers.end() ? controller : "pa");
  const double gp = r.Number("/controller/gp", 0.7, 0, 100, "1/s");
  loop.pa.gp = loop.pid.gp = loop.jacobian.gp = gp;
  loop.pid.gi = r.Number("/controller/gi", 0.0, 0, 100, "1/s^2");
  loop.pid.gd = r.Number("/controller/gd", 0.0, 0, 100, "");
  loop.pid.integral_limit = 1e-3 * r.Number("/controller/integral_limit_mm_s", 50, 0, 1e6, "mm s");
  const double rank_tol = r.Number("/controller/rank_tol", 1e-3, 0, 1, "");
  loop.pa.rank_tol = loop.jacobian.rank_tol = rank_tol;
  loop.pa.damping = r.Number("/controller/dls_damping", 0.0, 0, 10, "");
  if (loop.pa.damping != 0 && controller != "pa")
    r.Error("/controller/dls_damping", "only the PA controller uses it; expected 0 (or no key) with /controller/type \"" +
                                           controller + "\", got " + nlohmann::json(loop.pa.damping).dump());
  const double v_max = 1e-3 * r.Number("/controller/v_max_mm_per_s", 50, 0, 1e4, "mm/s");
  loop.pa.v_max = loop.pid.v_max = loop.jacobian.v_max = v_max;
  const std::string gamma_mode = r.String("/controller/gamma", "frame", {"frame", "accumulated", "static"});
  loop.gamma_mode = gamma_mode == "frame"         ? LoopConfig::GammaMode::kFrame
                    : gamma_mode == "accumulated" ? LoopConfig::GammaMode::kAccumulated
                                                  : LoopConfig::GammaMode::kStatic;
  loop.pa.feedforward = r.Bool("/controller/feedforward", true);
  loop.static_gamma_every = r.Integer("/controller/static_gamma_every", 1, 1, 100000);
  loop.jacobian.alpha = r.Number("/controller/broyden_alpha", 0.5, 1e-6, 1, "");
  // loop
  s.frame_rate = r.Number("/frame_rate_hz", 30, 1, 1000, "Hz");
  loop.frame_dt = 1.0 / s.frame_rate;
  loop.duration = r.Number("/loop/duration_s", 30, 0.01, 1e5, "s");
  loop.profile = r.String("/loop/profile", "step", {"step", "ramp"}) == "ramp" ? ManipulationProfile::kRamp
                                                                              : ManipulationProfile::kStep;
  loop.correction = r.Bool("/loop/correction", true);
  loop.correction_gain = s.coarse_stiffness * r.Number("/loop/correction_gain_scale", 1.0, 0, 1e3, "");
  loop.band = 1e-3 * r.Number("/loop/band_mm", 1.0, 1e-6, 1e3, "mm");
  loop.hold = r.Number("/loop/hold_s", 1.0, 0, 1e4, "s");
  loop.final_window = r.Number("/loop/final_window_s", 1.0, 0.01, 1e4, "s");
  loop.stop_when_converged = r.Bool("/loop/stop_when_converged", true);
  loop.force_limit = r.Number("/loop/force_limit_n", 40, 0, 1e6, "N");
  loop.divergence_error = 1e-3 * r.Number("/loop/divergence_mm", 150, 0, 1e5, "mm");
  loop.max_invalid_time = r.Number("/loop/max_invalid_s", 1.0, 0, 1e4, "s");
  // robot and sensors
  s.robot.v_max = 1e-3 * r.Number("/robot/v_max_mm_per_s", 50, 0, 1e4, "mm/s");
  s.robot.a_max = 1e-3 * r.Number("/robot/a_max_mm_per_s2", 1000, 0, 1e6, "mm/s^2");
  s.robot.min_tip_z = 1e-3 * r.Number("/robot/min_tip_height_mm", 5, -1e4, 1e4, "mm");
  s.force_sensor.noise_n = r.Number("/sensors/force_noise_n", 0.0, 0, 1e3, "N");
  s.sensing = r.String("/sensing", "oracle", {"oracle", "camera"});
  // camera (read whatever the sensing, so every scenario resolves the same keys)
  CameraScenario& cam = s.camera;
  CameraIntrinsics& in = cam.intrinsics;
  in.width = r.Integer("/camera/width_px", 640, 16, 8192);
  in.height = r.Integer("/camera/height_px", 480, 16, 8192);
  in.fx = r.Number("/camera/fx_px", 615.0, 1, 1e6, "px");
  in.fy = r.Number("/camera/fy_px", 615.0, 1, 1e6, "px");
  in.cx = r.Number("/camera/cx_px", 0.5 * in.width - 0.5, -1e5, 1e5, "px");
  in.cy = r.Number("/camera/cy_px", 0.5 * in.height - 0.5, -1e5, 1e5, "px");
  cam.eye = 1e-3 * r.Vector("/camera/eye_mm", V({0, -250, 450}), -1e5, 1e5, "mm");
  cam.target = 1e-3 * r.Vector("/camera/target_mm", V({0, 0, 20}), -1e5, 1e5, "mm");
  if ((cam.eye - cam.target).norm() < 1e-3) r.Error("/camera/target_mm", "must differ from /camera/eye_mm");
  cam.calibration_rotation_deg = r.Vector("/camera/calibration_error/rotation_deg", V({0, 0, 0}), -30, 30, "deg");
  cam.calibration_translation =
      1e-3 * r.Vector("/camera/calibration_error/translation_mm", V({0, 0, 0}), -200, 200, "mm");
  cam.noise = r.Bool("/camera/noise/enabled", true);
  cam.depth_std_at_half_m = 1e-3 * r.Number("/camera/noise/depth_std_mm_at_0_5m", 1.5, 0, 100, "mm");
  cam.depth_quantisation = 1e-3 * r.Number("/camera/noise/depth_quantisation_mm", 1.0, 0, 100, "mm");
  cam.grazing_deg = r.Number("/camera/noise/grazing_deg", 75, 1, 90, "deg");
  cam.color_std = r.Number("/camera/noise/color_std", 2.0, 0, 25, "8-bit levels");
  cam.drop_probability = r.Number("/camera/noise/drop_probability", 0.0, 0, 0.99, "");
  cam.latency_frames = r.Integer("/camera/noise/latency_frames", 0, 0, 100);
  cam.marker_radius = 1e-3 * r.Number("/camera/marker_radius_mm", 6, 0.5, 100, "mm");
  r.Ignore("/camera/faults");
  if (doc.contains("camera") && doc["camera"].is_object() && doc["camera"].contains("faults")) {
    const nlohmann::json& faults = doc["camera"]["faults"];
    const std::vector<std::string> kinds = {"occlude_marker", "no_object", "nan_depth", "repeat_frame"};
    if (!faults.is_array()) {
      r.Error("/camera/faults", "expected an array of {\"kind\", \"from_s\", \"to_s\"}, got " + faults.dump());
    } else {
      for (size_t k = 0; k < faults.size(); ++k) {
        const std::string at = "/camera/faults/" + std::to_string(k);
        const nlohmann::json& f = faults[k];
        SensingFault fault;
        const bool shape_ok = f.is_object() && f.size() == 3 && f.contains("kind") && f["kind"].is_string() &&
                              f.contains("from_s") && f["from_s"].is_number() && f.contains("to_s") &&
                              f["to_s"].is_number();
        if (!shape_ok) {
          r.Error(at, "expected {\"kind\": string, \"from_s\": number, \"to_s\": number}, got " + f.dump());
          continue;
        }
        fault.kind = f["kind"].get<std::string>();
        fault.from_s = f["from_s"].get<double>();
        fault.to_s = f["to_s"].get<double>();
        if (std::find(kinds.begin(), kinds.end(), fault.kind) == kinds.end())
          r.Error(at + "/kind", "expected one of occlude_marker, no_object, nan_depth, repeat_frame, got \"" +
                                    fault.kind + "\"");
        else if (!(std::isfinite(fault.from_s) && std::isfinite(fault.to_s) && fault.from_s >= 0 &&
                   fault.to_s > fault.from_s))
          r.Error(at, "expected 0 <= from_s < to_s (seconds), got " + f.dump());
        else
          cam.faults.push_back(fault);
      }
    }
  }
  // cross-field checks
  const double substeps = s.coarse_rate / s.frame_rate;
  if (std::abs(substeps - std::round(substeps)) > 1e-9)
    r.Error("/coarse/rate_hz", "expected a multiple of /frame_rate_hz (" + std::to_string(s.frame_rate) + " Hz), got " +
                                   std::to_string(s.coarse_rate));
  if ((s.feature_xy - s.manipulated_xy).norm() < 1e-3)
    r.Error("/task/manipulated_xy_mm", "the manipulated point must differ from the feature point");
  r.Finish();
  if (resolved) *resolved = r.resolved();
  return s;
}

std::vector<std::string> ScenarioKeys() {
  // parse an empty-ish scenario and list what the reader resolved
  nlohmann::json resolved;
  ParseScenario(nlohmann::json{{"task", {{"initial_error_mm", {0, 0, 0}}}}}, "<keys>", &resolved);
  std::vector<std::string> keys;
  std::function<void(const nlohmann::json&, const std::string&)> walk = [&](const nlohmann::json& j, const std::string& p) {
    if (j.is_object()) {
      for (const auto& [k, v] : j.items()) walk(v, p + "/" + k);
    } else {
      keys.push_back(p);
    }
  };
  walk(resolved, "");
  keys.push_back("/description");
  keys.push_back("/notes");
  keys.push_back("/base");
  return keys;
}

sim::SensorNoise CameraImageNoise(const CameraScenario& cam) {
  if (!cam.noise) return sim::SensorNoise::None();
  sim::SensorNoise noise;
  noise.depth_noise_per_m = cam.depth_std_at_half_m / (0.5 * 0.5);  // std = k z^2
  noise.depth_quantum_m = cam.depth_quantisation;
  noise.max_view_angle_deg = cam.grazing_deg;
  noise.color_noise = cam.color_std;
  return noise;
}

Eigen::Vector3d SurfacePoint(const Scenario& s, const Eigen::Vector2d& xy) {
  if (s.shape == "slab") return {xy.x(), xy.y(), s.size.z()};
  const double q = 1.0 - std::pow(xy.x() / s.size.x(), 2) - std::pow(xy.y() / s.size.y(), 2);
  return {xy.x(), xy.y(), s.size.z() * std::sqrt(std::max(0.0, q))};
}

std::string DefaultCacheDir() {
  if (const char* c = std::getenv("SOFTSERVO_CACHE"); c && *c) return c;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/softservo";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/softservo";
  return ".softservo-cache";
}

int AvailableCpus() {
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
  const long n = sysconf(_SC_NPROCESSORS_ONLN);
  return n > 0 ? static_cast<int>(n) : 1;
}

Experiment BuildExperiment(const Scenario& s, const std::string& cache_dir,
                           const std::function<void(const std::string&)>& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  Experiment e;
  io::ShapeSpec spec;
  spec.shape = s.shape;
  spec.size = s.size;
  spec.target_nodes = s.coarse_nodes;
  // --- coarse model from the scan (/coarse/source, tools/scan.h) ---
  if (s.coarse_source == "scan") {
    log("coarse model from the scan of the settled truth (" + std::to_string(s.coarse_nodes) + " nodes, " +
        std::to_string(s.coarse_scan_views) + " views)");
    e.coarse_mesh = ScanCoarseMeshCached(s, cache_dir, log);
  } else {
    log("meshing coarse model (" + std::to_string(s.coarse_nodes) + " nodes)");
    e.coarse_mesh = io::GenerateMeshCached(spec, cache_dir);
  }
  // --- end coarse model from the scan ---
  spec.target_nodes = s.truth_nodes;
  log("meshing truth model (" + std::to_string(s.truth_nodes) + " nodes)");
  e.truth_mesh = io::GenerateMeshCached(spec, cache_dir);
  const double frame_dt = s.loop.frame_dt;
  const double table_clearance = 1e-3;  // [m] surface above this is "seen" (not on the table)

  // coarse model: the controller's, with the paper's numerical mass; no weight by default
  // (its rest shape is the object as seen lying on the table, already carrying its weight)
  MsmParams cp;
  cp.stiffness = s.coarse_stiffness;
  cp.damping = s.coarse_damping;
  cp.node_mass = s.coarse_node_mass;
  cp.weight_density = s.coarse_weight_density;
  cp.dt = 1.0 / s.coarse_rate;
  const Eigen::Vector3d manip_point = SurfacePoint(s, s.manipulated_xy);
  const Eigen::Vector3d feature_point = SurfacePoint(s, s.feature_xy);
  const std::vector<int32_t> coarse_fixed = NodesBelow(e.coarse_mesh.nodes, 0, s.fixed_below_x);
  const int coarse_manip = sim::NearestBoundaryNode(e.coarse_mesh, e.coarse_mesh.nodes, manip_point);
  if (e.coarse_mesh.nodes(0, coarse_manip) < s.fixed_below_x)
    throw std::runtime_error("/task/manipulated_xy_mm: the manipulated point lies in the fixed region");
  e.coarse = std::make_unique<MsmModel>(BuildMsmModel(e.coarse_mesh, cp, coarse_fixed, {coarse_manip}));

  // truth: the continuum equivalent on its own mesh of a reference MSM (the paper's
  // identified K on 7103 nodes; an MSM's effective Young's modulus ~ k / h with
  // h ~ N^-1/3), times the scenario's "true" factor and an optional seeded per-spring
  // variation.
  MsmParams tp;
  // (independent of the coarse model: the object is the same whatever model we use)
  tp.stiffness = s.truth_reference_stiffness *
                 std::cbrt(static_cast<double>(Scenario::kTruthReferenceNodes) / e.truth_mesh.num_nodes()) *
                 s.truth_stiffness_scale;
  // inertia and weight are physical (rho V / N per node)
  tp.node_mass = s.truth_density * e.truth_mesh.volume() / e.truth_mesh.num_nodes();
  // Mass-proportional damping D_i = alpha m_i (README "Model decisions"): every mode decays
  // at alpha / 2 whatever the mesh resolution; alpha = 10 /s critically damps the object's
  // slowest mode (omega_1 ~ 5 rad/s, tests/tools/truth_response_test.cc). alpha = 0: the
  // paper's per-node rule 2 sqrt(m k_max) on the truth's own m and k, which overdamps the
  // slow modes by ~ sqrt(k/m) / omega_1 (~80x at 4000 nodes, ~140x at 20 000): the truth
  // then creeps for tens of seconds after the tool stops.
  tp.damping = (s.truth_damping_per_s > 0 ? s.truth_damping_per_s * tp.node_mass
                                          : 2.0 * std::sqrt(tp.node_mass * tp.stiffness.maxCoeff())) *
               s.truth_damping_scale;
  tp.weight_density = s.truth_density;
  if (s.truth_stiffness_variation > 0) {
    std::mt19937_64 rng(s.seed * 0x9E3779B97F4A7C15ull + 17);
    std::normal_distribution<double> normal(0.0, 1.0);
    tp.spring_stiffness_scale.resize(e.truth_mesh.num_edges());
    for (double& f : tp.spring_stiffness_scale) f = std::exp(s.truth_stiffness_variation * normal(rng));
  }
  const std::vector<int32_t> truth_fixed = NodesBelow(e.truth_mesh.nodes, 0, s.fixed_below_x);
  const int truth_tip = sim::NearestBoundaryNode(e.truth_mesh, e.truth_mesh.nodes, manip_point);
  // its own time step: the largest dt = frame_dt / n within 80 % of its stability limit
  tp.dt = frame_dt;
  const StabilityReport probe = BuildMsmModel(e.truth_mesh, tp, truth_fixed, {}, true).stability;
  const int truth_substeps = std::max(1, static_cast<int>(std::ceil(frame_dt / (0.8 * probe.max_stable_dt))));
  tp.dt = frame_dt / truth_substeps;
  const MsmModel settling = BuildMsmModel(e.truth_mesh, tp, truth_fixed, {});
  e.truth = std::make_unique<MsmModel>(BuildMsmModel(e.truth_mesh, tp, truth_fixed, {truth_tip}));
  log("settling truth under gravity (" + std::to_string(e.truth_mesh.num_nodes()) + " nodes, " +
      std::to_string(truth_substeps) + " substeps per frame)");
  MsmState truth_state = MakeRestState(settling);
  PropagationState settle_scratch(settling);  // the packed path: the StepMsm loop's bits
  const int64_t settle_steps = Settle(settling, truth_state, s.truth_settle_speed, static_cast<int64_t>(60.0 / tp.dt),
                                      settle_scratch, s.loop.threads);
  if (settle_steps < 0)
    throw std::runtime_error("truth model did not settle under gravity within 60 s (" + truth_state.fault.Describe() +
                             "); stiffen it (/truth/stiffness_scale) or lower /truth/density_kg_per_m3");
  truth_state.v.setZero();
  truth_state.t = 0;
  truth_state.step = 0;
  const double height_rest = e.truth_mesh.nodes.row(2).maxCoeff();
  const double height_settled = truth_state.x.row(2).maxCoeff();

  // feature: a point of each surface (the marker on the truth; its image in the model)
  const EmbeddedPoint truth_feature = sim::EmbedOnSurface(e.truth_mesh, e.truth_mesh.nodes, feature_point, table_clearance);
  e.setup.model = e.coarse.get();
  e.setup.state = MakeRestState(*e.coarse);
  e.setup.feature = sim::EmbedOnSurface(e.coarse_mesh, e.coarse_mesh.nodes, feature_point, table_clearance);
  e.setup.desired = truth_feature.Position(truth_state.x) - s.initial_error;
  sim::OracleMap oracle = sim::BuildOracleMap(e.coarse_mesh, e.truth_mesh, e.truth_mesh.nodes, table_clearance);
  const size_t observed = oracle.coarse_nodes.size();
  e.world = std::make_unique<sim::SimWorld>(*e.truth, truth_state, truth_feature, std::move(oracle), s.robot,
                                            s.force_sensor, s.seed);

  // camera sensing (IV-B): the virtual camera renders the truth from the true pose;
  // perception and the correction use the calibrated pose X_bc_est = X_bc E
  nlohmann::json camera_info = nullptr;
  if (s.sensing == "camera") {
    const CameraScenario& cam = s.camera;
    const Eigen::Isometry3d X_bc = sim::CameraLookAt(cam.eye, cam.target);
    const Eigen::Vector3d r = cam.calibration_rotation_deg * (M_PI / 180.0);
    Eigen::Isometry3d E = Eigen::Isometry3d::Identity();
    E.linear() = (Eigen::AngleAxisd(r.x(), Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(r.y(), Eigen::Vector3d::UnitY()) *
                  Eigen::AngleAxisd(r.z(), Eigen::Vector3d::UnitZ()))
                     .toRotationMatrix();
    E.translation() = cam.calibration_translation;
    const Eigen::Isometry3d X_bc_est = X_bc * E;
    const Eigen::Isometry3d world_to_control = X_bc_est * X_bc.inverse();
    sim::SensorNoise noise = CameraImageNoise(cam);
    noise.drop_probability = cam.drop_probability;
    noise.latency_frames = cam.latency_frames;
    e.camera_truth_mesh = std::make_unique<TetMesh>(e.truth_mesh);
    sim::CameraSceneStyle style;
    auto virtual_camera = std::make_unique<sim::VirtualCamera>(
        cam.intrinsics, X_bc, noise, s.seed * 0x9E3779B97F4A7C15ull + 101, *e.camera_truth_mesh, truth_state.x,
        truth_feature.Position(truth_state.x), cam.marker_radius, style);
    PerceptionConfig pc;
    pc.voxel_leaf_m = 0.003;  // ~5k object points: the correction's ICP and matching stay cheap
    // the half ball covers ~40k pixels at 0.5 m; a few hundred points above the table are
    // the far table's depth-noise tail (std ~3 mm at 0.7 m), not an object
    pc.object_min_points = 1000;
    auto sensing = std::make_unique<CameraSensing>(cam.intrinsics, X_bc_est, pc, style.stick_radius_m);
    std::vector<sim::SensingFaultWindow> faults;
    for (const SensingFault& f : cam.faults) {
      using K = sim::SensingFaultWindow::Kind;
      const K kind = f.kind == "occlude_marker" ? K::kOccludeMarker
                     : f.kind == "no_object"    ? K::kNoObject
                     : f.kind == "nan_depth"    ? K::kNanDepth
                                                : K::kRepeatFrame;
      faults.push_back({kind, f.from_s, f.to_s});
    }
    // the stick comes down to the tip from the robot, which stands beyond the object on
    // the +x side, away from the camera (y < 0): leaning toward the camera, the stick
    // crossed the object in the image and hid the marker on L-F
    const Eigen::Vector3d stick_direction = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();
    e.world->SetCamera(std::make_unique<sim::SimCamera>(std::move(virtual_camera), std::move(sensing), truth_feature,
                                                        world_to_control, stick_direction, std::move(faults)));
    e.setup.correspond = MakeCameraCorrection(e.coarse_mesh, X_bc_est, cam.intrinsics, CorrectionParams{});
    // the desired point is where the camera should see the feature: mapped like it
    e.setup.desired = world_to_control * e.setup.desired;
    const Eigen::Vector3d eye_est = X_bc_est.translation();
    camera_info = {{"eye_mm", {1e3 * cam.eye.x(), 1e3 * cam.eye.y(), 1e3 * cam.eye.z()}},
                   {"calibrated_eye_mm", {1e3 * eye_est.x(), 1e3 * eye_est.y(), 1e3 * eye_est.z()}},
                   {"distance_to_feature_mm", 1e3 * (cam.eye - feature_point).norm()}};
  }

  auto stability = [](const StabilityReport& r) {
    return nlohmann::json{{"ok", r.ok},
                          {"per_node_margin", r.worst_margin},
                          {"per_node_ok", r.per_node_ok},
                          {"spectral_margin", r.spectral_margin},
                          {"spectral_ok", r.spectral_ok},
                          {"max_stable_dt_s", r.max_stable_dt},
                          {"paper_k_limit_n_per_m", r.paper_k_limit},
                          {"paper_criterion_ok", r.paper_criterion_ok}};
  };
  e.info = {
      {"coarse",
       {{"nodes", e.coarse_mesh.num_nodes()},
        {"tets", e.coarse_mesh.num_tets()},
        {"springs", e.coarse_mesh.num_edges()},
        {"node_mass_g", 1e3 * e.coarse->mass[0]},
        {"damping_ns_per_m", e.coarse->damping[0]},
        {"dt_s", e.coarse->dt},
        {"fixed_nodes", e.coarse->fixed.size()},
        {"observed_surface_nodes", observed},
        {"manipulated_node", coarse_manip},
        {"stability", stability(e.coarse->stability)}}},
      {"truth",
       {{"nodes", e.truth_mesh.num_nodes()},
        {"tets", e.truth_mesh.num_tets()},
        {"springs", e.truth_mesh.num_edges()},
        {"stiffness_n_per_m", {tp.stiffness[0], tp.stiffness[1], tp.stiffness[2]}},
        {"node_mass_g", 1e3 * tp.node_mass},
        {"damping_ns_per_m", tp.damping},
        {"dt_s", tp.dt},
        {"substeps_per_frame", truth_substeps},
        {"fixed_nodes", e.truth->fixed.size()},
        {"settle_steps", settle_steps},
        {"sag_mm", 1e3 * (height_rest - height_settled)},
        {"sag_percent", 100.0 * (height_rest - height_settled) / height_rest},
        {"stability", stability(e.truth->stability)}}},
      {"camera", camera_info},
      {"feature_distance_mm", 1e3 * (manip_point - feature_point).norm()},
      {"initial_error_mm", 1e3 * s.initial_error.norm()}};
  return e;
}

}  // namespace softservo

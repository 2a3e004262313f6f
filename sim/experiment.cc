#include "sim/experiment.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>

#include "core/correction/correction.h"
#include "core/loop/camera_sensing.h"
#include "core/model/embedding.h"
#include "core/task/task_info.h"
#include "sim/camera_world.h"
#include "sim/virtual_camera.h"

namespace softservo {
namespace {

// The truth's parameters but its time step: the continuum equivalent on its own mesh of a
// reference MSM (the paper's identified K on 7103 nodes; an MSM's effective Young's
// modulus ~ k / h with h ~ N^-1/3), times the scenario's "true" factor and an optional
// seeded per-spring variation; independent of the coarse model (the object is the same
// whatever model we use).
MsmParams TruthParams(const Scenario& s, const TetMesh& truth_mesh) {
  MsmParams tp;
  tp.stiffness = s.truth_reference_stiffness *
                 std::cbrt(static_cast<double>(Scenario::kTruthReferenceNodes) / truth_mesh.num_nodes()) *
                 s.truth_stiffness_scale;
  // inertia and weight are physical (rho V / N per node)
  tp.node_mass = s.truth_density * truth_mesh.volume() / truth_mesh.num_nodes();
  // Mass-proportional damping D_i = alpha m_i (docs/findings.md#f9): every mode decays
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
    tp.spring_stiffness_scale.resize(truth_mesh.num_edges());
    for (double& f : tp.spring_stiffness_scale) f = std::exp(s.truth_stiffness_variation * normal(rng));
  }
  return tp;
}

// The eye-to-hand calibration error E: rotation about the camera's own axes, then
// translation in them.
Eigen::Isometry3d CalibrationError(const CameraScenario& cam) {
  const Eigen::Vector3d r = cam.calibration_rotation_deg * (M_PI / 180.0);
  Eigen::Isometry3d E = Eigen::Isometry3d::Identity();
  E.linear() = (Eigen::AngleAxisd(r.x(), Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(r.y(), Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(r.z(), Eigen::Vector3d::UnitZ()))
                   .toRotationMatrix();
  E.translation() = cam.calibration_translation;
  return E;
}

// Camera sensing (IV-B): the world's virtual camera on the truth; the correction on the
// coarse model through the calibrated pose; `desired` [m], the table frame's, mapped
// like the feature (where the camera should see it). Returns what the run's info says
// about the camera.
nlohmann::json AttachCamera(const Scenario& s, SimulatedRun& e, Eigen::Vector3d& desired) {
  const CameraScenario& cam = s.camera;
  e.camera_truth_mesh = std::make_unique<TetMesh>(e.truth.mesh);
  std::unique_ptr<sim::SimCamera> camera = MakeSimCamera(s, e.truth, *e.camera_truth_mesh);
  const Eigen::Isometry3d X_bc_est = camera->sensing().X_bc_est();
  const Eigen::Isometry3d X_bc = camera->camera().pose();
  desired = camera->world_to_control() * desired;
  e.world->SetCamera(std::move(camera));
  e.coarse.setup.correspond = MakeCameraCorrection(e.coarse.mesh, X_bc_est, cam.intrinsics, CorrectionParams{});
  const Eigen::Vector3d eye = X_bc.translation(), eye_est = X_bc_est.translation();
  return {{"eye_mm", {1e3 * eye.x(), 1e3 * eye.y(), 1e3 * eye.z()}},
          {"calibrated_eye_mm", {1e3 * eye_est.x(), 1e3 * eye_est.y(), 1e3 * eye_est.z()}},
          {"calibration_file", cam.calibration_file},
          {"pose_source", cam.calibrated_pose ? "calibration_file" : "eye_mm, target_mm"},
          {"distance_to_feature_mm", 1e3 * (eye - FeaturePoint(s)).norm()}};
}

// Oracle sensing of what the camera would see (sensing = oracle_visible): each frame, the
// oracle's coarse nodes placed at their targets on the truth are kept where the camera
// correction's visibility test (VisibleSurfaceNodes with CorrectionParams' tolerance,
// raster and facing test) finds them visible from the camera's true pose. The stick's
// occlusion is not modelled. Returns the run's info about it.
nlohmann::json AttachOracleVisibility(const Scenario& s, SimulatedRun& e) {
  auto mesh = std::make_shared<const TetMesh>(e.coarse.mesh);  // e (and its mesh) may move
  const Eigen::Isometry3d X_bc = SimCameraPose(s.camera);
  const CameraIntrinsics K = s.camera.intrinsics;
  const CorrectionParams cp;
  e.world->SetOracleFilter([mesh, X_bc, K, cp, shape = mesh->nodes](Observation& obs) mutable {
    for (size_t k = 0; k < obs.observed_nodes.size(); ++k) shape.col(obs.observed_nodes[k]) = obs.targets.col(k);
    const std::vector<int32_t> visible =
        VisibleSurfaceNodes(*mesh, shape, X_bc, K, cp.depth_tolerance, cp.downsample, cp.min_facing_cos);
    size_t kept = 0;
    for (size_t k = 0; k < obs.observed_nodes.size(); ++k) {
      if (!std::binary_search(visible.begin(), visible.end(), obs.observed_nodes[k])) continue;
      obs.observed_nodes[kept] = obs.observed_nodes[k];
      obs.targets.col(kept++) = obs.targets.col(k);
    }
    obs.observed_nodes.resize(kept);
    obs.targets.conservativeResize(3, static_cast<Eigen::Index>(kept));
  });
  return {{"visibility", "VisibleSurfaceNodes from the camera's true pose"},
          {"eye_mm", {1e3 * X_bc.translation().x(), 1e3 * X_bc.translation().y(), 1e3 * X_bc.translation().z()}}};
}

// Several points and tools (docs/multipoint.md#wiring): points 2..F's targets resolved on
// the truth's settled features (as point 1's), the world reading them, tools 2..M's
// limits; the loop's per-tool force limits and speed limits. Returns what the run's info
// says of them (null with one point and one tool).
nlohmann::json AttachMorePoints(const Scenario& s, SimulatedRun& e) {
  if (s.num_features() == 1 && s.num_tools() == 1) return nullptr;
  std::vector<TaskTarget>& targets = e.coarse.setup.more_targets;
  nlohmann::json points = nlohmann::json::array();
  auto mm = [](const Eigen::Vector3d& v) { return nlohmann::json{1e3 * v.x(), 1e3 * v.y(), 1e3 * v.z()}; };
  points.push_back({{"weight", s.feature_weight}, {"rest_mm", mm(FeaturePoint(s))}});
  for (size_t p = 0; p < targets.size(); ++p) {
    const Eigen::Vector3d settled = e.truth.more_features[p].Position(e.truth.state.x);
    const Eigen::Vector3d desired = ResolveTarget(targets[p], settled).point;
    targets[p] = FixedDesired{desired};
    points.push_back({{"weight", s.more_features[p].weight}, {"rest_mm", mm(SurfacePoint(s, s.more_features[p].xy))},
                      {"desired_mm", mm(desired)}});
  }
  e.world->SetMoreFeatures(e.truth.more_features);
  std::vector<ToolLimits> limits;
  nlohmann::json tools = nlohmann::json::array();
  tools.push_back({{"rest_mm", mm(ManipulatedPoint(s))}, {"coarse_node", e.coarse.manipulated_node},
                   {"force_limit_n", s.loop.force_limit}});
  for (size_t k = 0; k < s.more_tools.size(); ++k) {
    limits.push_back(s.more_tools[k].limits);
    tools.push_back({{"rest_mm", mm(SurfacePoint(s, s.more_tools[k].xy))},
                     {"coarse_node", e.coarse.more_manipulated_nodes[k]},
                     {"force_limit_n", s.more_tools[k].force_limit}});
  }
  e.world->SetMoreTools(limits);
  return {{"features", s.num_features()}, {"tools", s.num_tools()},
          {"stop_rule", s.num_features() > s.num_tools() ? "weighted residual" : "worst point"},
          {"points", points}, {"manipulated", tools}};
}

// /task/manipulated's reach_mm: every feature where the settled truth puts it with each tool
// moved by its column of s.reach (3 x M) over 1 s at constant speed and the object settled
// again (tools held): targets every tool motion reaches, by construction. Returns the
// features' positions (3 x F: point 1, then 2..F) [m], table frame.
Eigen::Matrix3Xd ReachedFeatures(const Scenario& s, const SettledTruth& truth) {
  const MsmModel& model = *truth.model;
  if (s.reach.cols() != static_cast<Eigen::Index>(model.manipulated.size()))
    throw std::invalid_argument("reach_mm: expected one displacement per tool");
  MsmState state = truth.state;
  PropagationState scratch(model, s.loop.threads);
  FrameSpec frame;
  frame.substeps = truth.substeps;
  frame.profile = ManipulationProfile::kRamp;
  frame.threads = s.loop.threads;
  const int frames = std::max(1, static_cast<int>(std::lround(1.0 / s.loop.frame_dt)));
  const Eigen::Matrix3Xd step = s.reach / frames;
  for (int b = 0; b < frames; ++b)
    if (!AdvanceFrame(model, state, step, frame, scratch))
      throw std::runtime_error("reach_mm: the truth faulted moving the tools (" + state.fault.Describe() + ")");
  if (Settle(model, state, s.truth_settle_speed, static_cast<int64_t>(60.0 / model.dt), scratch, s.loop.threads) < 0)
    throw std::runtime_error("reach_mm: the truth did not settle with the tools moved (" + state.fault.Describe() + ")");
  Eigen::Matrix3Xd x(3, 1 + static_cast<Eigen::Index>(truth.more_features.size()));
  x.col(0) = truth.feature.Position(state.x);
  for (size_t p = 0; p < truth.more_features.size(); ++p) x.col(static_cast<Eigen::Index>(p + 1)) = truth.more_features[p].Position(state.x);
  return x;
}

}  // namespace

Eigen::Vector3d ManipulatedPoint(const Scenario& s) { return SurfacePoint(s, s.manipulated_xy); }
Eigen::Vector3d FeaturePoint(const Scenario& s) { return SurfacePoint(s, s.feature_xy); }

// (b): the truth, its dt the largest frame_dt / n within 80 % of its stability limit,
// settled under gravity from rest.
SettledTruth SettleTruth(const Scenario& s, TetMesh mesh, const ExperimentLog& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  SettledTruth t;
  t.mesh = std::move(mesh);
  t.params = TruthParams(s, t.mesh);
  MsmParams& tp = t.params;
  const double frame_dt = s.loop.frame_dt;
  const std::vector<int32_t> truth_fixed = NodesBelow(t.mesh.nodes, 0, s.fixed_below_x);
  const int truth_tip = NearestBoundaryNode(t.mesh, t.mesh.nodes, ManipulatedPoint(s));
  std::vector<int32_t> truth_tips{truth_tip};  // tool 1, then tools 2..M (/task/manipulated)
  for (size_t k = 0; k < s.more_tools.size(); ++k) {
    const int tip = NearestBoundaryNode(t.mesh, t.mesh.nodes, SurfacePoint(s, s.more_tools[k].xy));
    if (std::find(truth_tips.begin(), truth_tips.end(), tip) != truth_tips.end())
      throw std::runtime_error("/task/manipulated/" + std::to_string(k + 1) + ": the tool's nearest truth node " +
                               std::to_string(tip) + " is another tool's; expected tools on distinct nodes");
    truth_tips.push_back(tip);
  }
  tp.dt = frame_dt;
  const StabilityReport probe = BuildMsmModel(t.mesh, tp, truth_fixed, {}, true).stability;
  t.substeps = std::max(1, static_cast<int>(std::ceil(frame_dt / (0.8 * probe.max_stable_dt))));
  tp.dt = frame_dt / t.substeps;
  const MsmModel settling = BuildMsmModel(t.mesh, tp, truth_fixed, {});
  t.model = std::make_unique<MsmModel>(BuildMsmModel(t.mesh, tp, truth_fixed, truth_tips));
  log("settling truth under gravity (" + std::to_string(t.mesh.num_nodes()) + " nodes, " +
      std::to_string(t.substeps) + " substeps per frame)");
  t.state = MakeRestState(settling);
  PropagationState settle_scratch(settling);  // the packed path: the StepMsm loop's bits
  t.settle_steps = Settle(settling, t.state, s.truth_settle_speed, static_cast<int64_t>(60.0 / tp.dt), settle_scratch,
                          s.loop.threads);
  if (t.settle_steps < 0)
    throw std::runtime_error("truth model did not settle under gravity within 60 s (" + t.state.fault.Describe() +
                             "); stiffen it (/truth/stiffness_scale) or lower /truth/density_kg_per_m3");
  t.state.v.setZero();
  t.state.t = 0;
  t.state.step = 0;
  t.height_rest = t.mesh.nodes.row(2).maxCoeff();
  t.height_settled = t.state.x.row(2).maxCoeff();
  // the feature: the marker, a point of the truth's surface
  t.feature = EmbedOnSurface(t.mesh, t.mesh.nodes, FeaturePoint(s), kTableClearance);
  for (const Scenario::FeaturePoint& f : s.more_features)
    t.more_features.push_back(EmbedOnSurface(t.mesh, t.mesh.nodes, SurfacePoint(s, f.xy), kTableClearance));
  t.info = {{"nodes", t.mesh.num_nodes()},
            {"tets", t.mesh.num_tets()},
            {"springs", t.mesh.num_edges()},
            {"stiffness_n_per_m", {tp.stiffness[0], tp.stiffness[1], tp.stiffness[2]}},
            {"node_mass_g", 1e3 * tp.node_mass},
            {"damping_ns_per_m", tp.damping},
            {"dt_s", tp.dt},
            {"substeps_per_frame", t.substeps},  // explicit (the settling's, and the run's if explicit)
            {"integrator", NameOf(kTruthIntegratorNames, s.truth_integrator)},
            {"implicit_substeps_per_frame", s.truth_implicit_substeps},
            {"fixed_nodes", t.model->fixed.size()},
            {"settle_steps", t.settle_steps},
            {"sag_mm", 1e3 * (t.height_rest - t.height_settled)},
            {"sag_percent", 100.0 * (t.height_rest - t.height_settled) / t.height_rest},
            {"stability", StabilityInfo(t.model->stability)}};
  return t;
}

Eigen::Isometry3d SimCameraPose(const CameraScenario& cam) {
  return cam.calibrated_pose ? *cam.calibrated_pose : sim::CameraLookAt(cam.eye, cam.target);
}

std::unique_ptr<sim::SimCamera> MakeSimCamera(const Scenario& s, const SettledTruth& truth, const TetMesh& mesh) {
  const CameraScenario& cam = s.camera;
  const Eigen::Isometry3d X_bc = SimCameraPose(cam);
  const Eigen::Isometry3d X_bc_est = X_bc * CalibrationError(cam);
  const Eigen::Isometry3d world_to_control = X_bc_est * X_bc.inverse();
  sim::SensorNoise noise = CameraImageNoise(cam);
  noise.drop_probability = cam.drop_probability;
  noise.latency_frames = cam.latency_frames;
  sim::CameraSceneStyle style;
  style.stick_radius_m = s.stick_radius;
  style.stick_length_m = s.stick_length;
  auto virtual_camera = std::make_unique<sim::VirtualCamera>(
      cam.intrinsics, X_bc, noise, s.seed * 0x9E3779B97F4A7C15ull + 101, mesh, truth.state.x,
      truth.feature.Position(truth.state.x), cam.marker_radius, style);
  const StickGeometry stick{.radius = s.stick_radius, .length = s.stick_length};
  const PerceptionConfig perception = CameraPerception(cam.crop_min, cam.crop_max, stick, cam.marker_radius);
  auto sensing = std::make_unique<CameraSensing>(cam.intrinsics, X_bc_est, perception, stick.radius);
  // the stick comes down to the tip from the robot, which stands beyond the object on
  // the +x side, away from the camera (y < 0): leaning toward the camera, the stick
  // crossed the object in the image and hid the marker on L-F
  const Eigen::Vector3d stick_direction = Eigen::Vector3d(0.2, 0.4, 1.0).normalized();
  return std::make_unique<sim::SimCamera>(std::move(virtual_camera), std::move(sensing), truth.feature,
                                          world_to_control, stick_direction, cam.faults);
}

SimulatedRun AttachSimulatedWorld(const Scenario& s, CoarseTask coarse, SettledTruth truth) {
  SimulatedRun e;
  e.coarse = std::move(coarse);
  e.truth = std::move(truth);
  // the run's desired point: the task's target on the truth's settled feature (table
  // frame); with the camera, mapped like the feature (AttachCamera)
  Eigen::Vector3d desired = ResolveTarget(e.coarse.setup.target, e.truth.feature.Position(e.truth.state.x)).point;
  if (s.reach.cols() > 0) {  // the targets from the truth moved by reach_mm (ReachedFeatures)
    const Eigen::Matrix3Xd reached = ReachedFeatures(s, e.truth);
    desired = reached.col(0);
    for (size_t p = 0; p < e.coarse.setup.more_targets.size(); ++p)
      e.coarse.setup.more_targets[p] = FixedDesired{reached.col(static_cast<Eigen::Index>(p + 1))};
  }
  sim::OracleMap oracle = sim::BuildOracleMap(e.coarse.mesh, e.truth.mesh, e.truth.mesh.nodes, kTableClearance);
  const size_t observed = oracle.coarse_nodes.size();
  e.world = std::make_unique<sim::SimWorld>(*e.truth.model, e.truth.state, e.truth.feature, std::move(oracle), s.robot,
                                            s.force_sensor, s.seed);
  if (s.truth_integrator == TruthIntegrator::kImplicit)
    e.world->SetImplicitTruth({.substeps = s.truth_implicit_substeps, .tolerance = s.truth_implicit_tolerance});
  nlohmann::json camera = nullptr;
  if (s.sensing == Sensing::kCamera) camera = AttachCamera(s, e, desired);
  if (s.sensing == Sensing::kOracleVisible) camera = AttachOracleVisibility(s, e);
  e.coarse.setup.target = FixedDesired{desired};
  nlohmann::json multipoint = AttachMorePoints(s, e);
  nlohmann::json coarse_info = CoarseTaskInfo(e.coarse);
  coarse_info["observed_surface_nodes"] = observed;
  e.info = {{"coarse", coarse_info},
            {"truth", e.truth.info},
            {"camera", camera},
            {"feature_distance_mm", 1e3 * (ManipulatedPoint(s) - FeaturePoint(s)).norm()},
            {"initial_error_mm", 1e3 * s.initial_error.norm()}};
  if (!multipoint.is_null()) e.info["multipoint"] = multipoint;
  return e;
}

}  // namespace softservo

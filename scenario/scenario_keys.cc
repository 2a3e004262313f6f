#include "scenario/scenario_keys.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

#include "core/loop/closed_loop.h"
#include "core/perception/rgbd.h"
#include "sim/scenario.h"
#include "sim/world.h"
#include "io/eigen_json.h"
#include "io/gmsh_io.h"

namespace softservo {
namespace {

using nlohmann::json;
using K = KeyType;

// Defaults that are also a core struct's (same quantity, same unit) are taken from it.
const LoopConfig kLoop{};
const CameraIntrinsics kIntrinsics{};

// A number as the docs print it: integers below 1e7 in full, others in the shortest
// form that reads back exactly, exponents plain (1e9, 1e-6).
std::string NumberText(double v) {
  char buf[64];
  if (std::abs(v) < 1e7 && v == std::floor(v)) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
  }
  for (int digits = 1; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  std::string text = buf;
  const size_t e = text.find('e');
  if (e == std::string::npos) return text;
  std::string exponent = text.substr(e + 1);
  const bool negative = exponent[0] == '-';
  exponent.erase(0, exponent.find_first_not_of("+-0"));
  return text.substr(0, e) + "e" + (negative ? "-" : "") + exponent;
}

std::string ValueText(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number()) return NumberText(v.get<double>());
  std::string out = "[";
  for (size_t i = 0; i < v.size(); ++i) out += (i ? ", " : "") + ValueText(v[i]);
  return out + "]";
}

std::string TypeText(const ScenarioKey& k) {
  switch (k.type) {
    case K::kString: {
      if (k.choices.empty()) return "string";
      std::string out;
      for (const auto& c : k.choices) out += (out.empty() ? "" : " \\| ") + ("`\"" + c + "\"`");
      return out;
    }
    case K::kInteger: return "integer";
    case K::kNumber: return "number";
    case K::kBool: return "bool";
    case K::kVector: return std::string("[").append(std::to_string(k.size)).append("] numbers");
    case K::kAny: return "any";
    case K::kFaults: return "array";
    case K::kObjects: return "array of objects";
  }
  return "";
}

std::string DefaultText(const ScenarioKey& k) {
  if (k.required) return "**required**";
  if (k.default_value.is_null()) return k.default_note.empty() ? "—" : k.default_note;
  std::string text = ValueText(k.default_value);
  if (!k.default_note.empty()) text.append(" ").append(k.default_note);
  return text;
}

// The meaning; a faults key's names its kinds (its choices).
std::string DocText(const ScenarioKey& k) {
  std::string text = k.doc;
  if (k.type != K::kFaults) return text;
  text += "; kind ";
  for (size_t i = 0; i < k.choices.size(); ++i)
    text.append(i == 0 ? "" : i + 1 == k.choices.size() ? " or " : ", ").append("`" + k.choices[i] + "`");
  return text;
}

std::string RangeText(const ScenarioKey& k) {
  if (k.type != K::kInteger && k.type != K::kNumber && k.type != K::kVector) return "";
  return std::string("[").append(NumberText(k.lo)).append(", ").append(NumberText(k.hi)).append("]").append(
      k.type == K::kVector ? " each" : "");
}

// Every key, in the order of docs/scenario.md: the data the parser, `--set`, the scan's
// cache key and the docs read (namespace-scope: its defaults read constexpr tables and
// this file's kLoop / kIntrinsics, initialised above).
const ScenarioKey kScenarioKeys[] = {
    {.pointer = "/name", .type = K::kString, .default_value = "unnamed", .doc = "run name, used in summaries and plots",
     .reaches_scan = false},
    {.pointer = "/description", .type = K::kAny, .doc = "free text, copied to `config.json`", .reaches_scan = false},
    {.pointer = "/notes", .type = K::kAny, .doc = "free-form, copied to `config.json`", .reaches_scan = false},
    {.pointer = "/base", .type = K::kString, .doc = "scenario to merge over (see above)", .reaches_scan = false},
    {.pointer = "/seed", .type = K::kInteger, .default_value = 1, .lo = 0, .hi = 2147483647,
     .doc = "seed of every random choice of the run (truth stiffness variation, sensor noise)"},
    // object
    {.pointer = "/object/shape", .type = K::kString, .default_value = ObjectShapeName(ObjectShape::kHalfEllipsoid),
     .choices = NamesOf(kObjectShapeNames), .doc = "object geometry, meshed with Gmsh"},
    {.pointer = "/object/size_mm", .type = K::kVector, .unit = "mm",
     .default_value = io::JsonArray(io::DefaultShapeSizeMm(ObjectShapeName(ObjectShape::kHalfEllipsoid))), .lo = 5, .hi = 2000, .size = 3,
     .default_note = std::string("(slab: ").append(ValueText(io::JsonArray(io::DefaultShapeSizeMm("slab")))).append(")"),
     .doc = "half-ellipsoid semi-axes (flat face on the table), or slab extents"},
    {.pointer = "/object/fixed_below_x_mm", .type = K::kNumber, .unit = "mm", .default_value = -85, .lo = -2000,
     .hi = 2000, .doc = "nodes with x below this are fixed: the \"restricted side\" of the paper"},
    // coarse model
    {.pointer = "/coarse/nodes", .type = K::kInteger, .default_value = io::ShapeSpec{}.target_nodes, .lo = 50, .hi = 2000000,
     .doc = "node count of the controller's model (the paper: 7103 or 2059)"},
    {.pointer = "/coarse/stiffness_n_per_m", .type = K::kVector, .unit = "N/m", .default_value = {30, 10, 30},
     .lo = 1e-6, .hi = 1e9, .size = 3, .doc = "K = diag(kx, ky, kz) of every spring (paper IV-C)",
     .reaches_scan = false},
    {.pointer = "/coarse/damping_ns_per_m", .type = K::kNumber, .unit = "N s/m", .default_value = 0.35, .lo = 1e-6,
     .hi = 1e6, .doc = "D_v (paper IV-C)", .reaches_scan = false},
    {.pointer = "/coarse/node_mass_g", .type = K::kNumber, .unit = "g (0 = D^2/(4 k_max))", .default_value = 0,
     .lo = 0, .hi = 1e6,
     .doc = "inertial mass m_1 per node; 0 = D_v²/(4 k_max), the paper's rule D_v = 2√(m_1 k_max) (1.02 g)",
     .reaches_scan = false},
    {.pointer = "/coarse/rate_hz", .type = K::kNumber, .unit = "Hz", .default_value = 600, .lo = 1, .hi = 1e6,
     .doc = "model rate 1/dt; must be a multiple of `/frame_rate_hz`", .reaches_scan = false},
    {.pointer = "/coarse/weight_density_kg_per_m3", .type = K::kNumber, .unit = "kg/m^3", .default_value = 0,
     .lo = 0, .hi = 1e5,
     .doc = "weight of the coarse model; 0 = none (its rest shape is the object as seen on the table, already "
            "carrying its weight)", .reaches_scan = false},
    {.pointer = "/coarse/source", .type = K::kString, .default_value = CoarseSourceName(CoarseSource::kGeometry),
     .choices = NamesOf(kCoarseSourceNames),
     .doc = "where the coarse mesh comes from. geometry: `/object/shape` meshed by Gmsh at `/coarse/nodes`. scan: "
            "the paper's IV-B — the truth is settled on the table, the virtual RGB-D camera (`/camera/*` pose, "
            "intrinsics and noise) views it from `/coarse/scan_views` poses (the scenario's camera and the others "
            "around the object at the same distance and elevation, stick hidden), perception keeps the object's "
            "points, they are merged into a height field over the table, closed by the table plane and filled "
            "with Gmsh tetrahedra at `/coarse/nodes` (`softservo scan` runs the same and prints the volumes). The "
            "scanned mesh is cached in the mesh cache under a hash of everything that shapes it (object, truth, "
            "seed, camera, views, node count)", .reaches_scan = false},
    {.pointer = "/coarse/scan_views", .type = K::kInteger, .default_value = 4, .lo = 1, .hi = 64,
     .doc = "with `source = scan`: number of camera poses of the scan"},
    {.pointer = "/coarse/mesh_file", .type = K::kString, .default_value = "",
     .doc = "a coarse mesh file (Gmsh MSH, e.g. `softservo scan --camera SESSION` of the real object); a relative "
            "path is relative to the folder of the scenario file that holds it, or with `--set` to the working "
            "directory (config.json holds the absolute path): the coarse model is built on its tetrahedra as they are "
            "(`/coarse/nodes` and `/coarse/source` unused); \"\": the mesh comes from `/coarse/source`",
     .reaches_scan = false},
    // truth
    {.pointer = "/truth/nodes", .type = K::kInteger, .default_value = 20000, .lo = 50, .hi = 5000000,
     .doc = "node count of the finer \"truth\" MSM (its own Gmsh mesh)"},
    {.pointer = "/truth/reference_stiffness_n_per_m", .type = K::kVector, .unit = "N/m",
     .default_value = {30, 10, 30}, .lo = 1e-6, .hi = 1e9, .size = 3,
     .doc = "the object's stiffness, as the K of a 7103-node MSM (the paper's identified model); the truth uses "
            "K_ref (7103/N_t)^(1/3) on its own mesh, whatever the coarse model is"},
    {.pointer = "/truth/stiffness_scale", .type = K::kNumber, .default_value = 1.0, .lo = 1e-3, .hi = 1e3,
     .doc = "factor on that K (a \"true\" object stiffer or softer than identified)"},
    {.pointer = "/truth/stiffness_variation", .type = K::kNumber, .default_value = 0.0, .lo = 0, .hi = 2,
     .doc = "relative std of a seeded log-normal per-spring stiffness factor (non-uniform object)"},
    {.pointer = "/truth/damping_per_s", .type = K::kNumber, .unit = "1/s", .default_value = 10.0, .lo = 0,
     .hi = 1e4,
     .doc = "truth damping D = α m_t per node (mass-proportional: every mode decays at α/2; 10 /s critically "
            "damps the object's slowest mode); 0: the paper's rule D = 2√(m_t k_t,max), which makes the truth "
            "creep ([findings F9](findings.md#f9))"},
    {.pointer = "/truth/damping_scale", .type = K::kNumber, .default_value = 1.0, .lo = 1e-3, .hi = 1e3,
     .doc = "multiplies the truth's D (either rule)"},
    {.pointer = "/truth/density_kg_per_m3", .type = K::kNumber, .unit = "kg/m^3", .default_value = 1000, .lo = 1,
     .hi = 1e5, .doc = "physical density: the truth's inertia and weight"},
    {.pointer = "/truth/settle_speed_mm_per_s", .type = K::kNumber, .unit = "mm/s", .default_value = 0.2,
     .lo = 1e-6, .hi = 1e3, .doc = "the truth is settled under gravity until every node is slower than this"},
    {.pointer = "/truth/integrator", .type = K::kString, .default_value = NameOf(kTruthIntegratorNames, TruthIntegrator::kExplicit),
     .choices = NamesOf(kTruthIntegratorNames),
     .doc = "how the truth is advanced over a frame: explicit (semi-implicit Euler substeps held to its stability "
            "limit, the reference) or implicit (backward Euler, /truth/implicit_substeps steps a frame, "
            "warm-started CG; [findings](findings.md#truth)); the settling under gravity is explicit either way",
     .reaches_scan = false},
    {.pointer = "/truth/implicit_substeps", .type = K::kInteger, .default_value = 1, .lo = 1, .hi = 1000,
     .doc = "with `integrator = implicit`: backward-Euler steps per frame", .reaches_scan = false},
    {.pointer = "/truth/implicit_tolerance", .type = K::kNumber, .default_value = 1e-4, .lo = 1e-14, .hi = 1,
     .doc = "with `integrator = implicit`: CG stops at |residual| <= this x (|weight| + |rhs|) (forces)",
     .reaches_scan = false},
    // task
    {.pointer = "/task/feature_xy_mm", .type = K::kVector, .unit = "mm", .default_value = {-20, 0}, .lo = -2000,
     .hi = 2000, .size = 2, .doc = "the feature point: the top-surface point above (x, y)"},
    {.pointer = "/task/manipulated_xy_mm", .type = K::kVector, .unit = "mm", .default_value = {55, 0},
     .lo = -2000, .hi = 2000, .size = 2,
     .doc = "the manipulated point (the stick tip): the surface node nearest the top point above (x, y)"},
    {.pointer = "/task/initial_error_mm", .type = K::kVector, .unit = "mm", .lo = -1000, .hi = 1000, .size = 3,
     .required = true,
     .doc = "e(0) = x_f − x_f^des at the feature point (Table I's \"initial error\"), in `/task/error_frame`",
     .reaches_scan = false},
    {.pointer = "/task/desired_mm", .type = K::kVector, .unit = "mm", .lo = -2000, .hi = 2000, .size = 3,
     .optional = true, .default_note = "x_f − e(0)",
     .doc = "the desired point x_f^des itself, in the table frame (z up; e(0) then sets no desired point): above "
            "the table (z > 0) and within `/loop/divergence_mm` of the feature's rest position; without it the "
            "desired point is the feature − e(0): the settled truth's feature in `run`, the first valid observed "
            "one in `rig` (`rig --desired-mm X Y Z` sets this key)", .reaches_scan = false},
    {.pointer = "/task/error_frame", .type = K::kString, .default_value = "table",
     .choices = {"table", "camera-down"},
     .doc = "frame of the initial error: the table's (z up), or a camera above the table looking down (R = "
            "diag(1, −1, −1)); the paper does not say which", .reaches_scan = false},
    {.pointer = "/task/features", .type = K::kObjects, .optional = true,
     .default_note = "one: the keys above",
     .doc = "several feature points (docs/multipoint.md): one object per point, `{\"xy_mm\": [x, y], "
            "\"initial_error_mm\": [3] or \"desired_mm\": [3], \"weight\": w}` with the ranges and frames of "
            "`/task/feature_xy_mm`, `/task/initial_error_mm` (in `/task/error_frame`), `/task/desired_mm`; weight "
            "w > 0 (default 1) is relative (the heaviest counts 1). The first entry is point 1: the fields it gives "
            "replace those keys; later entries need `xy_mm` and one of the two errors. 1 to 8 points; with more "
            "than one: PA only, oracle sensing (`oracle`, `oracle_visible`)", .reaches_scan = false},
    {.pointer = "/task/manipulated", .type = K::kObjects, .optional = true,
     .default_note = "one: the keys above",
     .doc = "several manipulated points (tools), one object per tool, `{\"xy_mm\", \"v_max_mm_per_s\", "
            "\"a_max_mm_per_s2\", \"min_tip_height_mm\", \"workspace_min_mm\", \"workspace_max_mm\", "
            "\"force_limit_n\", \"reach_mm\"}`, each field with the range of `/task/manipulated_xy_mm`, "
            "`/robot/*`, `/loop/force_limit_n` and their values as default; the first entry is tool 1 (the fields it "
            "gives replace those keys), later entries need `xy_mm`. `reach_mm` [3] (±100 mm; a tool without it: 0): "
            "when any tool gives it, every feature's target is where the settled truth puts that feature with each "
            "tool moved by its `reach_mm` (reachable by construction; the features' own errors are then unused). "
            "1 to 8 tools, each on its own node away from every feature; with more than one: PA only, oracle "
            "sensing, explicit truth, not on `rig` (one arm)",
     .reaches_scan = false},
    // controller
    {.pointer = "/controller/type", .type = K::kString, .default_value = ControllerName(kLoop.controller),
     .choices = NamesOf(kControllerNames),
     .doc = "law (9), law (6), the PID of Wada/Shibata, the Broyden Jacobian baseline", .reaches_scan = false},
    {.pointer = "/controller/gp", .type = K::kNumber, .unit = "1/s", .default_value = kLoop.pa.gp, .lo = 0,
     .hi = 100, .doc = "G_p (all controllers)", .reaches_scan = false},
    {.pointer = "/controller/gi", .type = K::kNumber, .unit = "1/s^2", .default_value = kLoop.pid.gi, .lo = 0,
     .hi = 100, .doc = "PID integral gain", .reaches_scan = false},
    {.pointer = "/controller/gd", .type = K::kNumber, .default_value = kLoop.pid.gd, .lo = 0, .hi = 100,
     .doc = "PID derivative gain", .reaches_scan = false},
    {.pointer = "/controller/integral_limit_mm_s", .type = K::kNumber, .unit = "mm s", .default_value = 50,
     .lo = 0, .hi = 1e6, .doc = "PID anti-windup clamp of ∫e per axis", .reaches_scan = false},
    {.pointer = "/controller/rank_tol", .type = K::kNumber, .default_value = kLoop.pa.rank_tol, .lo = 0, .hi = 1,
     .doc = "relative singular-value cut of the pseudo-inverses", .reaches_scan = false},
    {.pointer = "/controller/dls_damping", .type = K::kNumber, .default_value = kLoop.pa.damping, .lo = 0,
     .hi = 10,
     .doc = "PA only: λ/σ_max of a damped least-squares inverse γ_f^# = V diag(σ/(σ²+λ²)) Uᵀ in place of the "
            "paper's γ_f^+ (0: the paper's law); a non-zero value with another controller is an error",
     .reaches_scan = false},
    {.pointer = "/controller/v_max_mm_per_s", .type = K::kNumber, .unit = "mm/s", .default_value = 50, .lo = 0,
     .hi = 1e4, .doc = "controller velocity saturation", .reaches_scan = false},
    {.pointer = "/controller/gamma", .type = K::kString,
     .default_value = NameOf(kGammaModeNames, kLoop.gamma_mode), .choices = NamesOf(kGammaModeNames),
     .doc = "PA's γ_f: the paper's one-frame γ (Appendix), the same recursion never reset, or γ^∞ of III-A "
            "(warm-started CG)", .reaches_scan = false},
    {.pointer = "/controller/law", .type = K::kString, .default_value = PaLawName(kLoop.pa.law),
     .choices = NamesOf(kPaLawNames),
     .doc = "PA's form of law (9): the paper's, −γ_f^+ (G_p e + ^ind r_f/Δt); or the law consistent with "
            "γ^∞ (needs `gamma = static`): no one-frame drift term, the command in flight counted with a command "
            "delay, and an inverse damped where σ_min is below γ^∞'s own estimated error (docs/findings.md#law)",
     .reaches_scan = false},
    {.pointer = "/controller/saturation", .type = K::kString,
     .default_value = PaSaturationName(kLoop.pa.saturation),
     .choices = NamesOf(kPaSaturationNames),
     .doc = "PA's saturation at v_max: the whole command scaled by its norm (direction kept), or selectively "
            "damped least squares (Buss & Kim): each singular direction's part clamped at its own limit, then "
            "the sum by its norm (docs/findings.md#selective-saturation); \"selective\" with another controller "
            "is an error", .reaches_scan = false},
    {.pointer = "/controller/feedforward", .type = K::kBool, .default_value = kLoop.pa.feedforward,
     .doc = "PA: include the drift term ^ind r_f/Δt of (9); false keeps the feedback term only (an ablation)",
     .reaches_scan = false},
    {.pointer = "/controller/static_gamma_every", .type = K::kInteger, .default_value = kLoop.static_gamma_every,
     .lo = 1, .hi = 100000, .doc = "with `gamma = static`, re-solve γ^∞ every this many frames", .reaches_scan = false},
    {.pointer = "/controller/static_gamma_iterations_per_frame", .type = K::kInteger,
     .default_value = kLoop.static_gamma_cg.iterations_per_frame, .lo = 0, .hi = 100000,
     .doc = "PA with `gamma = static`: spread each γ^∞ solve over frames, this many CG iterations a frame, "
            "its γ^∞ used from the frame it ends (0: solved whole in its frame)", .reaches_scan = false},
    {.pointer = "/controller/broyden_alpha", .type = K::kNumber, .default_value = kLoop.jacobian.alpha, .lo = 1e-6,
     .hi = 1, .doc = "Broyden update step of the Jacobian baseline", .reaches_scan = false},
    // loop
    {.pointer = "/frame_rate_hz", .type = K::kNumber, .unit = "Hz", .default_value = 30, .lo = 1, .hi = 1000,
     .doc = "camera and control rate 1/Δt"},
    {.pointer = "/loop/duration_s", .type = K::kNumber, .unit = "s", .default_value = kLoop.duration, .lo = 0.01,
     .hi = 1e5, .doc = "time limit", .reaches_scan = false},
    {.pointer = "/loop/profile", .type = K::kString,
     .default_value = NameOf(kManipulationProfileNames, kLoop.profile), .choices = NamesOf(kManipulationProfileNames),
     .doc = "how Δ_m enters the coarse model over a frame: at once (the paper's γ_m = I) or at constant speed",
     .reaches_scan = false},
    {.pointer = "/loop/command_perturbation", .type = K::kNumber, .default_value = kLoop.command_perturbation,
     .lo = -1e-3, .hi = 1e-3,
     .doc = "every command scaled by 1 + this before it is executed: a chaos probe (does the outcome survive a "
            "1e-12 change? docs/findings.md#law-ablation); 0 changes nothing", .reaches_scan = false},
    {.pointer = "/loop/command_delay_frames", .type = K::kInteger, .default_value = kLoop.command_delay_frames,
     .lo = 0, .hi = 1,
     .doc = "frames between the image a command comes from and the frame the tool executes it over: 0, at once "
            "(the paper's loop); 1, over the next frame (frame 0 executes zero), as on a rig, where the "
            "controller's frame and the camera's delivery put the command about a frame after its image; with "
            "1 and two threads the truth's advance and the next render run beside the controller",
     .reaches_scan = false},
    {.pointer = "/loop/correction", .type = K::kBool, .default_value = kLoop.correction,
     .doc = "apply the correction forces f_c of IV-B", .reaches_scan = false},
    {.pointer = "/loop/correction_gain_scale", .type = K::kNumber, .default_value = 1.0, .lo = 0, .hi = 1e3,
     .default_note = "(paper scenarios: 0.3)", .doc = "K_c = this × the coarse K in f_c = K_c (p̂ − x_s)",
     .reaches_scan = false},
    {.pointer = "/loop/band_mm", .type = K::kNumber, .unit = "mm", .default_value = 1.0, .lo = 1e-6, .hi = 1e3,
     .doc = "convergence band", .reaches_scan = false},
    {.pointer = "/loop/hold_s", .type = K::kNumber, .unit = "s", .default_value = kLoop.hold, .lo = 0, .hi = 1e4,
     .doc = "time inside the band that counts as converged (`time_to_1mm_s`); a frame without a valid observation (dropped, marker unseen) neither extends nor breaks it", .reaches_scan = false},
    {.pointer = "/loop/final_window_s", .type = K::kNumber, .unit = "s", .default_value = kLoop.final_window,
     .lo = 0.01, .hi = 1e4, .doc = "`final_error_mm` = mean \\|e\\| over the last this-many seconds",
     .reaches_scan = false},
    {.pointer = "/loop/stop_when_converged", .type = K::kBool, .default_value = kLoop.stop_when_converged,
     .doc = "stop once converged for hold + final window", .reaches_scan = false},
    {.pointer = "/loop/force_limit_n", .type = K::kNumber, .unit = "N", .default_value = kLoop.force_limit, .lo = 0,
     .hi = 1e6, .doc = "stop with `force_limit` above this tool force", .reaches_scan = false},
    {.pointer = "/loop/divergence_mm", .type = K::kNumber, .unit = "mm", .default_value = 150, .lo = 0, .hi = 1e5,
     .doc = "stop with `diverged` when \\|e\\| exceeds this", .reaches_scan = false},
    {.pointer = "/loop/max_invalid_s", .type = K::kNumber, .unit = "s", .default_value = kLoop.max_invalid_time,
     .lo = 0, .hi = 1e4, .doc = "stop with `sensing_lost` after this long without a valid observation",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/enabled", .type = K::kBool, .default_value = kLoop.feature_model.enabled,
     .doc = "camera sensing: on a frame whose marker is hidden or lost (perception's rules: no component of "
            "`marker_min_area_px`, area below half the tracked one, a jump), carry the feature on the corrected "
            "coarse model's feature node, from where the marker last put it (`feature_source` = model in the "
            "time series); false: such a frame is invalid (docs/findings.md#hidden-marker)", .reaches_scan = false},
    {.pointer = "/loop/feature_model/carry", .type = K::kString,
     .default_value = NameOf(kFeatureModelCarryNames, kLoop.feature_model.carry),
     .choices = NamesOf(kFeatureModelCarryNames),
     .doc = "how the carried feature moves from where the marker last put it: `static`, by the model's static "
            "response, Σ γ^∞_f Δ_m over the frames since (what the law predicts); `model`, with the corrected "
            "coarse model's feature node (its dynamics lag the object's: docs/findings.md#hidden-marker)",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/radius_mm", .type = K::kNumber, .unit = "mm",
     .default_value = 1e3 * kLoop.feature_model.radius, .lo = 0.1, .hi = 1e3,
     .doc = "the feature's neighbourhood on the model whose correction residual decides whether it is trusted",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/min_nodes", .type = K::kInteger, .default_value = kLoop.feature_model.min_nodes,
     .lo = 1, .hi = 100000, .doc = "observed (corrected) nodes needed in that neighbourhood, else the frame is invalid",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/max_residual_mm", .type = K::kNumber, .unit = "mm",
     .default_value = 1e3 * kLoop.feature_model.max_residual, .lo = 0, .hi = 1e3,
     .doc = "RMS gap \\|p̂ − x\\| between those nodes and their observed points above which the model is not "
            "trusted: the frame is invalid (no command; `sensing_lost` after `/loop/max_invalid_s`); above the "
            "largest gap measured while the marker is seen (9.5 mm, docs/findings.md#hidden-marker)",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/handback_step_mm", .type = K::kNumber, .unit = "mm",
     .default_value = 1e3 * kLoop.feature_model.handback_step, .lo = 1e-6, .hi = 1e3,
     .doc = "when the marker is seen again, the loop's feature moves from the carried one to the marker's by at "
            "most this much a frame beyond the marker's own motion (below the marker's noise floor)",
     .reaches_scan = false},
    {.pointer = "/loop/feature_model/max_path_mm", .type = K::kNumber, .unit = "mm",
     .default_value = 1e3 * kLoop.feature_model.max_path, .lo = 0, .hi = 1e4,
     .doc = "the tool's path since the marker was last seen beyond which the carried feature is not trusted "
            "(invalid frames: no command, `sensing_lost` after `/loop/max_invalid_s`); the carry's error grows "
            "with it (docs/findings.md#hidden-marker); 0: no limit", .reaches_scan = false},
    {.pointer = "/loop/feature_model/clean_area_ratio", .type = K::kNumber,
     .default_value = kLoop.feature_model.clean_area_ratio, .lo = 0, .hi = 1,
     .doc = "the carry starts from the last marker frame whose marker area is at least this times the largest seen "
            "in the run (a marker partly covered by the stick has a biased centre)", .reaches_scan = false},
    {.pointer = "/loop/stall_time_s", .type = K::kNumber, .unit = "s", .default_value = kLoop.stall.time, .lo = 0,
     .hi = 1e5,
     .doc = "stop with `stalled` when \\|e\\| has stayed above twice the band and not fallen by 10 % for this "
            "long; the reason names the causes (tool on the floor or held at a limit, command saturated along "
            "γ_f's weak direction); 0: never", .reaches_scan = false},
    // robot and sensors
    {.pointer = "/robot/v_max_mm_per_s", .type = K::kNumber, .unit = "mm/s", .default_value = 50, .lo = 0,
     .hi = 1e4, .doc = "tool speed limit of the virtual robot", .reaches_scan = false},
    {.pointer = "/robot/a_max_mm_per_s2", .type = K::kNumber, .unit = "mm/s^2", .default_value = 1000, .lo = 0,
     .hi = 1e6, .doc = "tool acceleration limit", .reaches_scan = false},
    {.pointer = "/robot/min_tip_height_mm", .type = K::kNumber, .unit = "mm", .default_value = 5, .lo = -1e4,
     .hi = 1e4,
     .doc = "workspace floor: the tool tip never goes below this height above the table (a stick cannot pass "
            "through it); a very negative value turns it off", .reaches_scan = false},
    {.pointer = "/robot/workspace_min_mm", .type = K::kVector, .unit = "mm", .default_value = {-1e4, -1e4, -1e4},
     .lo = -1e5, .hi = 1e5, .size = 3,
     .doc = "workspace box, lower corner (x, y, z; table frame): the tool tip stays inside the box (the virtual "
            "robot stops at its faces, `plan` keeps the tool in it, `rig` takes it as its safety box); the default "
            "(±10 m) leaves the tool unbounded", .reaches_scan = false},
    {.pointer = "/robot/workspace_max_mm", .type = K::kVector, .unit = "mm", .default_value = {1e4, 1e4, 1e4},
     .lo = -1e5, .hi = 1e5, .size = 3, .doc = "workspace box, upper corner", .reaches_scan = false},
    {.pointer = "/robot/stick_radius_mm", .type = K::kNumber, .unit = "mm", .default_value = 4, .lo = 0.5,
     .hi = 50,
     .doc = "the tool's stick, a rod ending at the manipulated point: its radius (the virtual camera draws it; "
            "perception removes the points within it + 3 mm of the stick's axis, from the arm's kinematics)",
     .reaches_scan = false},
    {.pointer = "/robot/stick_length_mm", .type = K::kNumber, .unit = "mm", .default_value = 250, .lo = 10,
     .hi = 2000,
     .doc = "the stick's length from its tip to the flange (the virtual camera draws it, the simulated arms "
            "hold it; a real arm's is the calibration's `X_e_tip`); perception removes the stick's points up to "
            "this + 250 mm above the tip (the flange and the force sensor above it)", .reaches_scan = false},
    {.pointer = "/sensors/force_noise_n", .type = K::kNumber, .unit = "N", .default_value = sim::ForceSensor{}.noise_n,
     .lo = 0, .hi = 1e3, .doc = "white noise per axis on the force sensor", .reaches_scan = false},
    {.pointer = "/sensing", .type = K::kString, .default_value = SensingName(Sensing::kOracle),
     .choices = NamesOf(kSensingNames),
     .doc = "oracle: feature and surface read from the truth (noise-free), every coarse surface node above the "
            "table corrected through its material correspondence; camera: the virtual RGB-D camera renders the "
            "truth, perception measures the marker and the object's cloud, the correction matches the model to "
            "it; oracle_visible: the oracle, correcting only the surface nodes the camera (/camera/eye_mm, "
            "target_mm) would see (the camera correction's visibility test on the truth's shape)",
     .reaches_scan = false},
    // camera
    {.pointer = "/camera/width_px", .type = K::kInteger, .default_value = kIntrinsics.width, .lo = 16, .hi = 8192,
     .doc = "image width (colour and depth aligned, one pinhole model)"},
    {.pointer = "/camera/height_px", .type = K::kInteger, .default_value = kIntrinsics.height, .lo = 16,
     .hi = 8192, .doc = "image height"},
    {.pointer = "/camera/fx_px", .type = K::kNumber, .unit = "px", .default_value = kIntrinsics.fx, .lo = 1,
     .hi = 1e6, .doc = "focal length along x (D435 colour stream at 640×480)"},
    {.pointer = "/camera/fy_px", .type = K::kNumber, .unit = "px", .default_value = kIntrinsics.fy, .lo = 1,
     .hi = 1e6, .doc = "focal length along y"},
    {.pointer = "/camera/cx_px", .type = K::kNumber, .unit = "px", .lo = -1e5, .hi = 1e5,
     .default_note = "(w−1)/2",
     .doc = "principal point, x (pixel-centre convention, docs in core/perception/rgbd.h)"},
    {.pointer = "/camera/cy_px", .type = K::kNumber, .unit = "px", .lo = -1e5, .hi = 1e5,
     .default_note = "(h−1)/2", .doc = "principal point, y"},
    {.pointer = "/camera/eye_mm", .type = K::kVector, .unit = "mm", .default_value = {0, -250, 450}, .lo = -1e5,
     .hi = 1e5, .size = 3, .doc = "true optical centre, world frame (table top z = 0)"},
    {.pointer = "/camera/target_mm", .type = K::kVector, .unit = "mm", .default_value = {0, 0, 20}, .lo = -1e5,
     .hi = 1e5, .size = 3,
     .doc = "a point on the optical axis (look-at; image \"up\" is world +y as far as possible)"},
    {.pointer = "/camera/calibration_error/rotation_deg", .type = K::kVector, .unit = "deg",
     .default_value = {0, 0, 0}, .lo = -30, .hi = 30, .size = 3,
     .doc = "eye-to-hand calibration error: rotation about the camera's x, y, z axes of the pose perception "
            "believes", .reaches_scan = false},
    {.pointer = "/camera/calibration_error/translation_mm", .type = K::kVector, .unit = "mm",
     .default_value = {0, 0, 0}, .lo = -200, .hi = 200, .size = 3, .doc = "... and its translation, in the camera frame",
     .reaches_scan = false},
    {.pointer = "/camera/calibration_file", .type = K::kString, .default_value = "",
     .doc = "eye-to-hand calibration file (`softservo calibrate`), a relative path resolved as "
            "`/coarse/mesh_file`'s: the virtual camera renders from its camera pose (X_b_table⁻¹ X_bc: the "
            "prediction of a rig run sees from where the lab's camera is) in place of `/camera/eye_mm` → "
            "`/camera/target_mm`, and perception uses that pose (times `/camera/calibration_error`); \"\": "
            "none", .reaches_scan = false},
    {.pointer = "/camera/noise/enabled", .type = K::kBool, .default_value = true,
     .doc = "false: perfect depth and colour"},
    {.pointer = "/camera/noise/depth_std_mm_at_0_5m", .type = K::kNumber, .unit = "mm", .default_value = 1.5,
     .lo = 0, .hi = 100, .doc = "depth noise std at z = 0.5 m; std = this × (z / 0.5 m)²"},
    {.pointer = "/camera/noise/depth_quantisation_mm", .type = K::kNumber, .unit = "mm", .default_value = 1.0,
     .lo = 0, .hi = 100, .doc = "depth step (the 16-bit image is in mm)"},
    {.pointer = "/camera/noise/grazing_deg", .type = K::kNumber, .unit = "deg", .default_value = 75, .lo = 1,
     .hi = 90, .doc = "no depth where the angle between the surface normal and the view ray exceeds this"},
    {.pointer = "/camera/noise/color_std", .type = K::kNumber, .unit = "8-bit levels", .default_value = 2.0,
     .lo = 0, .hi = 25, .doc = "colour noise std per channel"},
    {.pointer = "/camera/noise/drop_probability", .type = K::kNumber, .default_value = 0.0, .lo = 0, .hi = 0.99,
     .doc = "probability per frame that the previous frame is delivered again (same index: stale, no command)",
     .reaches_scan = false},
    {.pointer = "/camera/noise/latency_frames", .type = K::kInteger, .default_value = 0, .lo = 0, .hi = 100,
     .doc = "delay between acquisition and delivery, in frames", .reaches_scan = false},
    {.pointer = "/camera/crop_min_mm", .type = K::kVector, .unit = "mm", .default_value = {-1e4, -1e4, -1e4},
     .lo = -1e5, .hi = 1e5, .size = 3,
     .doc = "crop box, lower corner (x, y, z; table frame, as the object's geometry and the workspace box): "
            "perception keeps as the object's only the points above the table inside the box, before the "
            "segmentation (what the lab knows is not the object — the wrist, the force sensor, a cable — left out "
            "by place; the table plane is still fitted on the whole image); the default (±10 m) crops nothing",
     .reaches_scan = false},
    {.pointer = "/camera/crop_max_mm", .type = K::kVector, .unit = "mm", .default_value = {1e4, 1e4, 1e4},
     .lo = -1e5, .hi = 1e5, .size = 3, .doc = "crop box, upper corner", .reaches_scan = false},
    {.pointer = "/camera/marker_radius_mm", .type = K::kNumber, .unit = "mm", .default_value = 6, .lo = 0.5,
     .hi = 100, .doc = "radius of the green marker disc at the feature point"},
    {.pointer = "/camera/faults", .type = K::kFaults,
     .choices = NamesOf(sim::kSensingFaultKindNames), .default_note = "[]",
     .doc = "simulated sensing faults, each `{\"kind\", \"from_s\", \"to_s\"}`", .reaches_scan = false},
};

constexpr const char* kBeginMarker =
    "<!-- scenario keys: generated from scenario/scenario_keys.cc by `softservo scenario-keys --docs docs/scenario.md`; "
    "do not edit by hand -->\n";
constexpr const char* kEndMarker = "<!-- end of scenario keys -->\n";

}  // namespace

std::span<const ScenarioKey> ScenarioKeyTable() { return kScenarioKeys; }

const ScenarioKey& FindScenarioKey(const std::string& pointer) {
  for (const auto& k : ScenarioKeyTable())
    if (pointer == k.pointer) return k;
  throw std::out_of_range("not a scenario key: " + pointer);
}

nlohmann::json ScanInputs(const nlohmann::json& resolved) {
  json inputs = json::object();
  for (const ScenarioKey& k : ScenarioKeyTable()) {
    if (!k.reaches_scan) continue;
    const json::json_pointer at(k.pointer);
    inputs[k.pointer] = resolved.contains(at) ? resolved.at(at) : json(nullptr);
  }
  return inputs;
}

Eigen::Vector3d SlabSizeMm() { return io::DefaultShapeSizeMm("slab"); }

std::string ScenarioKeysMarkdown() {
  std::string md = "| key | type | unit | default | range | meaning |\n|---|---|---|---|---|---|\n";
  for (const auto& k : ScenarioKeyTable())
    md += std::string("| `") + k.pointer + "` | " + TypeText(k) + " | " + (*k.unit ? k.unit : "–") + " | " +
          DefaultText(k) + " | " + RangeText(k) + " | " + DocText(k) + " |\n";
  return md;
}

std::string WithScenarioKeysTable(const std::string& text) {
  const size_t begin = text.find(kBeginMarker), end = text.find(kEndMarker);
  if (begin == std::string::npos || end == std::string::npos || end < begin)
    throw std::runtime_error("the scenario-keys markers are missing (expected " + std::string(kBeginMarker) +
                             "... " + kEndMarker + ")");
  const size_t from = begin + std::string(kBeginMarker).size();
  return text.substr(0, from) + ScenarioKeysMarkdown() + text.substr(end);
}

}  // namespace softservo

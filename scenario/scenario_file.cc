#include "scenario/scenario_file.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "io/calibration_file.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "scenario/scenario_keys.h"
#include "sim/experiment.h"

namespace softservo {
namespace {

// Reads scenario keys with the key table's default, range, unit and choices.
class KeyReader {
 public:
  explicit KeyReader(io::JsonReader& r) : r_(r) {}

  double Number(const char* p) { return Number(p, Key(p).default_value.get<double>()); }
  // a key whose default is computed from others (the table has none)
  double Number(const char* p, double fallback) {
    const ScenarioKey& k = Key(p);
    return r_.Number(p, fallback, k.lo, k.hi, k.unit);
  }
  int Integer(const char* p) {
    const ScenarioKey& k = Key(p);
    return r_.Integer(p, k.default_value.get<int>(), static_cast<int>(k.lo), static_cast<int>(k.hi));
  }
  bool Bool(const char* p) { return r_.Bool(p, Key(p).default_value.get<bool>()); }
  std::string String(const char* p) {
    const ScenarioKey& k = Key(p);
    return r_.String(p, k.default_value.get<std::string>(), k.choices);
  }
  // The key's value as the enum its name table names (the key's choices come from the
  // same table; an invalid name, already recorded as an error, stands in as the default
  // meanwhile).
  template <class Enum, size_t N>
  Enum Choice(const char* p, const EnumName<Enum> (&names)[N]) {
    return Named(p, String(p), names);
  }
  // `value`, already read from key p, the same way.
  template <class Enum, size_t N>
  static Enum Named(const char* p, const std::string& value, const EnumName<Enum> (&names)[N]) {
    return ValueNamed(names, value).value_or(*ValueNamed(names, Key(p).default_value.get<std::string>()));
  }
  Eigen::VectorXd Vector(const char* p) {
    const ScenarioKey& k = Key(p);
    return Vector(p, k.required ? Eigen::VectorXd::Zero(k.size) : Values(k.default_value));
  }
  Eigen::VectorXd Vector(const char* p, const Eigen::VectorXd& fallback) {
    const ScenarioKey& k = Key(p);
    return r_.Vector(p, fallback, k.lo, k.hi, k.unit, k.required);
  }
  io::JsonReader& json() { return r_; }

 private:
  static const ScenarioKey& Key(const char* p) { return FindScenarioKey(p); }
  static Eigen::VectorXd Values(const nlohmann::json& a) {
    Eigen::VectorXd v(a.size());
    for (size_t i = 0; i < a.size(); ++i) v[static_cast<Eigen::Index>(i)] = a[i].get<double>();
    return v;
  }
  io::JsonReader& r_;
};

void ReadObject(KeyReader& k, Scenario& s) {
  s.name = k.String("/name");
  k.json().Ignore("/description");
  k.json().Ignore("/notes");
  s.seed = static_cast<uint64_t>(k.Integer("/seed"));
  s.shape = k.Choice("/object/shape", kObjectShapeNames);
  s.size = 1e-3 * (s.shape == ObjectShape::kSlab ? k.Vector("/object/size_mm", SlabSizeMm())
                                                 : k.Vector("/object/size_mm"));
  s.fixed_below_x = 1e-3 * k.Number("/object/fixed_below_x_mm");
}

// A file key's path: a relative one from a scenario file is relative to that file's
// folder (the file of a "base" chain that holds it), one from --set to the working
// directory, as any path typed on a command line; empty when the key is. The resolved
// scenario (config.json) holds the absolute path, so that it names the same file from
// anywhere.
std::string ScenarioRelativePath(KeyReader& k, const char* pointer, std::string* typed = nullptr) {
  const std::string name = k.String(pointer);
  if (typed) *typed = name;
  if (name.empty()) return name;
  std::filesystem::path path(name);
  if (path.is_relative()) path = std::filesystem::path(k.json().FolderOf(pointer)) / path;
  std::error_code ec;
  const std::filesystem::path absolute = std::filesystem::absolute(path, ec);
  const std::string resolved = (ec ? path : absolute).lexically_normal().string();
  k.json().SetResolved(pointer, resolved);
  return resolved;
}

// /coarse/mesh_file: resolved by ScenarioRelativePath (read when the experiment is
// built).
void ReadCoarseMeshFile(KeyReader& k, Scenario& s) {
  std::string typed;
  s.coarse_mesh_file = ScenarioRelativePath(k, "/coarse/mesh_file", &typed);
  if (s.coarse_mesh_file.empty()) return;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(s.coarse_mesh_file, ec))
    k.json().Error("/coarse/mesh_file", "expected a mesh file, got '" + typed + "' (" + s.coarse_mesh_file +
                                            ": no such file; a path given with --set is relative to the working "
                                            "directory, one in a scenario file to that file's folder)");
}

void ReadModels(KeyReader& k, Scenario& s) {
  s.coarse_nodes = k.Integer("/coarse/nodes");
  s.coarse_stiffness = k.Vector("/coarse/stiffness_n_per_m");
  s.coarse_damping = k.Number("/coarse/damping_ns_per_m");
  s.coarse_node_mass = 1e-3 * k.Number("/coarse/node_mass_g");
  s.coarse_rate = k.Number("/coarse/rate_hz");
  s.coarse_weight_density = k.Number("/coarse/weight_density_kg_per_m3");
  s.coarse_source = k.Choice("/coarse/source", kCoarseSourceNames);  // tools/scan.h
  s.coarse_scan_views = k.Integer("/coarse/scan_views");
  ReadCoarseMeshFile(k, s);
  s.truth_nodes = k.Integer("/truth/nodes");
  s.truth_reference_stiffness = k.Vector("/truth/reference_stiffness_n_per_m");
  s.truth_stiffness_scale = k.Number("/truth/stiffness_scale");
  s.truth_stiffness_variation = k.Number("/truth/stiffness_variation");
  s.truth_damping_per_s = k.Number("/truth/damping_per_s");
  s.truth_damping_scale = k.Number("/truth/damping_scale");
  s.truth_density = k.Number("/truth/density_kg_per_m3");
  s.truth_settle_speed = 1e-3 * k.Number("/truth/settle_speed_mm_per_s");
  s.truth_integrator = k.Choice("/truth/integrator", kTruthIntegratorNames);
  s.truth_implicit_substeps = k.Integer("/truth/implicit_substeps");
  s.truth_implicit_tolerance = k.Number("/truth/implicit_tolerance");
}

void ReadTask(KeyReader& k, Scenario& s) {
  s.feature_xy = 1e-3 * k.Vector("/task/feature_xy_mm").head<2>();
  s.manipulated_xy = 1e-3 * k.Vector("/task/manipulated_xy_mm").head<2>();
  s.initial_error = 1e-3 * k.Vector("/task/initial_error_mm").head<3>();
  // the paper does not say in which frame Table I's errors are; "camera-down" reads them
  // in the frame of a camera above the table looking straight down (x right, y and z
  // opposite to the table's: R = diag(1, -1, -1)), the frame the controller works in
  if (k.String("/task/error_frame") == "camera-down")
    s.initial_error = Eigen::Vector3d(s.initial_error.x(), -s.initial_error.y(), -s.initial_error.z());
  // an absolute desired point (no default: read only when given)
  if (k.json().Has("/task/desired_mm"))
    s.desired = Eigen::Vector3d(1e-3 * k.Vector("/task/desired_mm", Eigen::VectorXd::Zero(3)).head<3>());
}

void ReadController(KeyReader& k, LoopConfig& loop) {
  const std::string controller = k.String("/controller/type");
  loop.controller = KeyReader::Named("/controller/type", controller, kControllerNames);
  // (by the name as given: an unknown one, already an error, is not PA's)
  const bool pa = controller == ControllerName(ControllerKind::kPa);
  const double gp = k.Number("/controller/gp");
  loop.pa.gp = loop.pid.gp = loop.jacobian.gp = gp;
  loop.pid.gi = k.Number("/controller/gi");
  loop.pid.gd = k.Number("/controller/gd");
  loop.pid.integral_limit = 1e-3 * k.Number("/controller/integral_limit_mm_s");
  const double rank_tol = k.Number("/controller/rank_tol");
  loop.pa.rank_tol = loop.jacobian.rank_tol = rank_tol;
  loop.pa.damping = k.Number("/controller/dls_damping");
  if (loop.pa.damping != 0 && !pa)
    k.json().Error("/controller/dls_damping", "only the PA controller uses it; expected 0 (or no key) with "
                                              "/controller/type \"" + controller + "\", got " +
                                                  nlohmann::json(loop.pa.damping).dump());
  const double v_max = 1e-3 * k.Number("/controller/v_max_mm_per_s");
  loop.pa.v_max = loop.pid.v_max = loop.jacobian.v_max = v_max;
  loop.gamma_mode = k.Choice("/controller/gamma", kGammaModeNames);
  loop.pa.feedforward = k.Bool("/controller/feedforward");
  loop.pa.law = k.Choice("/controller/law", kPaLawNames);
  if (loop.pa.law == PaLaw::kQuasiStatic && pa && loop.gamma_mode != LoopConfig::GammaMode::kStatic)
    k.json().Error("/controller/law", "\"quasi-static\" is the law consistent with γ^∞: it needs /controller/gamma "
                                      "\"static\", got \"" + std::string(NameOf(kGammaModeNames, loop.gamma_mode)) + "\"");
  loop.pa.saturation = k.Choice("/controller/saturation", kPaSaturationNames);
  if (loop.pa.saturation != PaSaturation::kNorm && !pa)
    k.json().Error("/controller/saturation", "only the PA controller uses it; expected \"norm\" (or no key) with "
                                             "/controller/type \"" + controller + "\", got \"" +
                                                 PaSaturationName(loop.pa.saturation) + "\"");
  loop.static_gamma_every = k.Integer("/controller/static_gamma_every");
  loop.static_gamma_cg.iterations_per_frame = k.Integer("/controller/static_gamma_iterations_per_frame");
  loop.jacobian.alpha = k.Number("/controller/broyden_alpha");
}

void ReadLoop(KeyReader& k, Scenario& s) {
  LoopConfig& loop = s.loop;
  s.frame_rate = k.Number("/frame_rate_hz");
  loop.frame_dt = 1.0 / s.frame_rate;
  loop.duration = k.Number("/loop/duration_s");
  loop.command_delay_frames = k.Integer("/loop/command_delay_frames");
  loop.command_perturbation = k.Number("/loop/command_perturbation");
  loop.profile = k.Choice("/loop/profile", kManipulationProfileNames);
  loop.correction = k.Bool("/loop/correction");
  loop.correction_gain = s.coarse_stiffness * k.Number("/loop/correction_gain_scale");
  loop.band = 1e-3 * k.Number("/loop/band_mm");
  loop.hold = k.Number("/loop/hold_s");
  loop.final_window = k.Number("/loop/final_window_s");
  loop.stop_when_converged = k.Bool("/loop/stop_when_converged");
  loop.force_limit = k.Number("/loop/force_limit_n");
  loop.divergence_error = 1e-3 * k.Number("/loop/divergence_mm");
  loop.max_invalid_time = k.Number("/loop/max_invalid_s");
  loop.feature_model.enabled = k.Bool("/loop/feature_model/enabled");
  loop.feature_model.carry = k.Choice("/loop/feature_model/carry", kFeatureModelCarryNames);
  loop.feature_model.radius = 1e-3 * k.Number("/loop/feature_model/radius_mm");
  loop.feature_model.min_nodes = k.Integer("/loop/feature_model/min_nodes");
  loop.feature_model.max_residual = 1e-3 * k.Number("/loop/feature_model/max_residual_mm");
  loop.feature_model.handback_step = 1e-3 * k.Number("/loop/feature_model/handback_step_mm");
  loop.feature_model.max_path = 1e-3 * k.Number("/loop/feature_model/max_path_mm");
  loop.feature_model.clean_area_ratio = k.Number("/loop/feature_model/clean_area_ratio");
  loop.stall.time = k.Number("/loop/stall_time_s");
  s.robot.v_max = 1e-3 * k.Number("/robot/v_max_mm_per_s");
  s.robot.a_max = 1e-3 * k.Number("/robot/a_max_mm_per_s2");
  s.robot.min_tip_z = 1e-3 * k.Number("/robot/min_tip_height_mm");
  s.robot.box_min = 1e-3 * k.Vector("/robot/workspace_min_mm").head<3>();
  s.robot.box_max = 1e-3 * k.Vector("/robot/workspace_max_mm").head<3>();
  s.stick_radius = 1e-3 * k.Number("/robot/stick_radius_mm");
  s.stick_length = 1e-3 * k.Number("/robot/stick_length_mm");
  s.force_sensor.noise_n = k.Number("/sensors/force_noise_n");
  s.sensing = k.Choice("/sensing", kSensingNames);
}

// ---- /task/features, /task/manipulated (docs/multipoint.md#wiring) -------------------

constexpr int kMaxPoints = 8;  // F and M at most

// An array of objects at `pointer` (nullptr when absent or not one: an error recorded);
// marks it known (its entries' keys are checked here) and checks each entry's keys.
const nlohmann::json* ObjectArray(io::JsonReader& r, const nlohmann::json& doc, const char* pointer,
                                  const std::vector<std::string>& fields) {
  const nlohmann::json::json_pointer at(pointer);
  if (!doc.is_object() || !doc.contains(at)) return nullptr;
  r.Ignore(pointer);
  const nlohmann::json& a = doc.at(at);
  std::string expected = "{";
  for (const auto& f : fields) expected += (expected.size() > 1 ? ", \"" : "\"") + f + "\"";
  expected += "}";
  if (!a.is_array() || a.empty() || a.size() > kMaxPoints) {
    r.Error(pointer, "expected an array of 1 to " + std::to_string(kMaxPoints) + " objects " + expected + ", got " +
                         a.dump().substr(0, 80));
    return nullptr;
  }
  bool ok = true;
  for (size_t i = 0; i < a.size(); ++i) {
    const std::string entry = std::string(pointer) + "/" + std::to_string(i);
    if (!a[i].is_object()) {
      r.Error(entry, "expected an object " + expected + ", got " + a[i].dump().substr(0, 80));
      ok = false;
      continue;
    }
    for (const auto& [key, value] : a[i].items())
      if (std::find(fields.begin(), fields.end(), key) == fields.end()) {
        r.Error(entry + "/" + key, "unknown key (expected one of " + expected + ")");
        ok = false;
      }
  }
  return ok ? &a : nullptr;
}

// A field of an entry read with the range and unit of the single key it stands for.
Eigen::VectorXd EntryVector(io::JsonReader& r, const std::string& at, const char* like, const Eigen::VectorXd& fallback,
                            bool required = false) {
  const ScenarioKey& k = FindScenarioKey(like);
  return r.Vector(at, fallback, k.lo, k.hi, k.unit, required);
}
double EntryNumber(io::JsonReader& r, const std::string& at, const char* like, double fallback) {
  const ScenarioKey& k = FindScenarioKey(like);
  return r.Number(at, fallback, k.lo, k.hi, k.unit);
}

nlohmann::json Json(const Eigen::VectorXd& v) {
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

// A single key's resolved value (already read) as numbers, in the file's units.
Eigen::VectorXd ResolvedVector(const io::JsonReader& r, const char* pointer) {
  const nlohmann::json& a = r.resolved().at(nlohmann::json::json_pointer(pointer));
  Eigen::VectorXd v(a.size());
  for (size_t i = 0; i < a.size(); ++i) v[static_cast<Eigen::Index>(i)] = a[i].get<double>();
  return v;
}
double ResolvedNumber(const io::JsonReader& r, const char* pointer) {
  return r.resolved().at(nlohmann::json::json_pointer(pointer)).get<double>();
}

// /task/features: point 1's fields replace the /task keys (resolved as used: the scan's
// cache key reads /task/feature_xy_mm); points 2..F into more_features.
void ReadFeatures(io::JsonReader& r, const nlohmann::json& doc, Scenario& s, bool camera_down) {
  const char* p = "/task/features";
  const nlohmann::json* a = ObjectArray(r, doc, p, {"xy_mm", "initial_error_mm", "desired_mm", "weight"});
  if (!a) return;
  auto error_in_control = [camera_down](const Eigen::Vector3d& e) {
    return camera_down ? Eigen::Vector3d(e.x(), -e.y(), -e.z()) : e;
  };
  const Eigen::VectorXd xy_1 = ResolvedVector(r, "/task/feature_xy_mm");
  nlohmann::json resolved = nlohmann::json::array();
  for (size_t i = 0; i < a->size(); ++i) {
    const std::string at = std::string(p) + "/" + std::to_string(i);
    const nlohmann::json& e = (*a)[i];
    const bool first = i == 0;
    Scenario::FeaturePoint f;
    const Eigen::VectorXd xy_mm = EntryVector(r, at + "/xy_mm", "/task/feature_xy_mm", xy_1, !first);
    f.xy = 1e-3 * xy_mm.head<2>();
    nlohmann::json entry = {{"xy_mm", Json(xy_mm)}};
    const bool has_error = e.contains("initial_error_mm"), has_desired = e.contains("desired_mm");
    if (has_error && has_desired)
      r.Error(at, "expected one of \"initial_error_mm\" and \"desired_mm\", got both");
    // (neither: MultipointChecks, once /task/manipulated's reach_mm is known)
    if (has_error) {
      const Eigen::VectorXd mm = EntryVector(r, at + "/initial_error_mm", "/task/initial_error_mm", Eigen::VectorXd::Zero(3));
      f.initial_error = error_in_control(1e-3 * mm.head<3>());
      entry["initial_error_mm"] = Json(mm);
      if (first) r.SetResolved("/task/initial_error_mm", Json(mm));
    }
    if (has_desired) {
      const Eigen::VectorXd mm = EntryVector(r, at + "/desired_mm", "/task/desired_mm", Eigen::VectorXd::Zero(3));
      f.desired = Eigen::Vector3d(1e-3 * mm.head<3>());
      entry["desired_mm"] = Json(mm);
      if (first) r.SetResolved("/task/desired_mm", Json(mm));
    }
    f.weight = 1;
    if (e.contains("weight")) {
      f.weight = r.Number(at + "/weight", 1.0, 0, 1e6, "");
      if (!(f.weight > 0)) r.Error(at + "/weight", "expected a weight > 0, got " + nlohmann::json(f.weight).dump());
    }
    entry["weight"] = f.weight;
    if (first) {
      s.feature_xy = f.xy;
      r.SetResolved("/task/feature_xy_mm", Json(xy_mm));
      if (has_error) {
        s.initial_error = f.initial_error;
        s.desired.reset();
      }
      if (has_desired) s.desired = f.desired;
      s.feature_weight = f.weight;
    } else {
      s.more_features.push_back(f);
    }
    resolved.push_back(entry);
  }
  r.SetResolved(p, resolved);
}

// /task/manipulated: tool 1's fields replace /task/manipulated_xy_mm, /robot/* and
// /loop/force_limit_n (resolved as used); tools 2..M into more_tools (their defaults:
// those keys' values).
void ReadTools(io::JsonReader& r, const nlohmann::json& doc, Scenario& s) {
  const char* p = "/task/manipulated";
  const nlohmann::json* a = ObjectArray(r, doc, p,
                                        {"xy_mm", "v_max_mm_per_s", "a_max_mm_per_s2", "min_tip_height_mm",
                                         "workspace_min_mm", "workspace_max_mm", "force_limit_n", "reach_mm"});
  if (!a) return;
  bool any_reach = false;
  for (const auto& e : *a) any_reach = any_reach || e.contains("reach_mm");
  if (any_reach) s.reach.setZero(3, static_cast<Eigen::Index>(a->size()));
  // the single keys (tool 1's and every tool's default), in the file's units
  const char* vectors[] = {"/task/manipulated_xy_mm", "/robot/workspace_min_mm", "/robot/workspace_max_mm"};
  const char* numbers[] = {"/robot/v_max_mm_per_s", "/robot/a_max_mm_per_s2", "/robot/min_tip_height_mm",
                           "/loop/force_limit_n"};
  const char* vector_fields[] = {"xy_mm", "workspace_min_mm", "workspace_max_mm"};
  const char* number_fields[] = {"v_max_mm_per_s", "a_max_mm_per_s2", "min_tip_height_mm", "force_limit_n"};
  Eigen::VectorXd vector_default[3];
  double number_default[4];
  for (int j = 0; j < 3; ++j) vector_default[j] = ResolvedVector(r, vectors[j]);
  for (int j = 0; j < 4; ++j) number_default[j] = ResolvedNumber(r, numbers[j]);
  nlohmann::json resolved = nlohmann::json::array();
  for (size_t i = 0; i < a->size(); ++i) {
    const std::string at = std::string(p) + "/" + std::to_string(i);
    const bool first = i == 0;
    Eigen::VectorXd v[3];
    double n[4];
    nlohmann::json entry = nlohmann::json::object();
    for (int j = 0; j < 3; ++j) {
      v[j] = EntryVector(r, at + "/" + vector_fields[j], vectors[j], vector_default[j], j == 0 && !first);
      entry[vector_fields[j]] = Json(v[j]);
      if (first) r.SetResolved(vectors[j], Json(v[j]));
    }
    for (int j = 0; j < 4; ++j) {
      n[j] = EntryNumber(r, at + "/" + number_fields[j], numbers[j], number_default[j]);
      entry[number_fields[j]] = n[j];
      if (first) r.SetResolved(numbers[j], n[j]);
    }
    Scenario::Tool t;
    t.xy = 1e-3 * v[0].head<2>();
    t.limits.box_min = 1e-3 * v[1].head<3>();
    t.limits.box_max = 1e-3 * v[2].head<3>();
    t.limits.v_max = 1e-3 * n[0];
    t.limits.a_max = 1e-3 * n[1];
    t.limits.min_tip_z = 1e-3 * n[2];
    t.force_limit = n[3];
    if (any_reach) {
      const Eigen::VectorXd mm = r.Vector(at + "/reach_mm", Eigen::VectorXd::Zero(3), -100, 100, "mm");
      s.reach.col(static_cast<Eigen::Index>(i)) = 1e-3 * mm.head<3>();
      entry["reach_mm"] = Json(mm);
    }
    if (first) {
      s.manipulated_xy = t.xy;
      s.robot = t.limits;
      s.loop.force_limit = t.force_limit;
    } else {
      s.more_tools.push_back(t);
    }
    resolved.push_back(entry);
  }
  r.SetResolved(p, resolved);
}

// What several points or tools need: PA (norm saturation), oracle sensing, the explicit
// truth; the tools apart from each other and from every feature.
void MultipointChecks(io::JsonReader& r, Scenario& s) {
  const int F = s.num_features(), M = s.num_tools();
  for (size_t p = 0; p < s.more_features.size(); ++p)
    if (s.reach.cols() == 0 && !s.more_features[p].desired && !s.more_features[p].initial_error.allFinite())
      r.Error("/task/features/" + std::to_string(p + 1), "expected one of \"initial_error_mm\" (e(0), in "
              "/task/error_frame) and \"desired_mm\" (or /task/manipulated's reach_mm), got neither");
  if (F == 1 && M == 1) return;
  // the loop's per-tool limits: tools 2..M's force limits; each tool's speed limit of the
  // stacked law's common saturation (M12), the lower of the law's and the tool's (<= 0: none)
  auto lower = [](double a, double b) { return a > 0 && b > 0 ? std::min(a, b) : std::max(a, b); };
  s.loop.more_force_limits.clear();
  s.loop.tool_v_max.resize(M);
  s.loop.tool_v_max[0] = lower(s.loop.pa.v_max, s.robot.v_max);
  for (int k = 1; k < M; ++k) {
    s.loop.more_force_limits.push_back(s.more_tools[k - 1].force_limit);
    s.loop.tool_v_max[k] = lower(s.loop.pa.v_max, s.more_tools[k - 1].limits.v_max);
  }
  const std::string counts = "with " + std::to_string(F) + " feature point(s) (/task/features) and " +
                             std::to_string(M) + " tool(s) (/task/manipulated)";
  if (s.loop.controller != ControllerKind::kPa)
    r.Error("/controller/type", std::string("\"") + ControllerName(s.loop.controller) + "\" drives one tool from one "
            "feature point; " + counts + " expected \"pa\" (the stacked laws of docs/multipoint.md), got \"" +
            ControllerName(s.loop.controller) + "\"");
  if (s.loop.pa.saturation != PaSaturation::kNorm)
    r.Error("/controller/saturation", "the selective saturation is not generalised to several points; " + counts +
                                          " expected \"norm\", got \"" + PaSaturationName(s.loop.pa.saturation) + "\"");
  if (s.sensing == Sensing::kCamera)
    r.Error("/sensing", "the camera tracks one marker; " + counts + " expected \"oracle\" or \"oracle_visible\", got "
                        "\"camera\"");
  if (M > 1 && s.truth_integrator != TruthIntegrator::kExplicit)
    r.Error("/truth/integrator", "the implicit truth moves one tool; " + counts + " expected \"explicit\", got \"" +
                                     std::string(NameOf(kTruthIntegratorNames, s.truth_integrator)) + "\"");
  std::vector<Eigen::Vector2d> tools{s.manipulated_xy}, features{s.feature_xy};
  for (const auto& t : s.more_tools) tools.push_back(t.xy);
  for (const auto& f : s.more_features) features.push_back(f.xy);
  for (int k = 0; k < M; ++k) {
    const std::string at = "/task/manipulated/" + std::to_string(k) + "/xy_mm";
    for (int j = 0; j < k; ++j)
      if ((tools[k] - tools[j]).norm() < 1e-3)
        r.Error(at, "expected a tool at least 1 mm from tool " + std::to_string(j + 1) + ", got it at the same place");
    for (int p = 0; p < F; ++p)
      if ((tools[k] - features[p]).norm() < 1e-3)
        r.Error(at, "expected a tool at least 1 mm from feature point " + std::to_string(p + 1) +
                        ", got it at the same place");
  }
}

// /camera/calibration_file: the file is read here (sim/ reads no files), its path
// resolved by ScenarioRelativePath.
void ReadCalibrationFile(KeyReader& k, CameraScenario& cam) {
  cam.calibration_file = ScenarioRelativePath(k, "/camera/calibration_file");
  if (cam.calibration_file.empty()) return;
  try {
    cam.calibrated_pose = io::ReadCalibrationFile(cam.calibration_file).CameraInTable();
  } catch (const std::exception& e) {
    k.json().Error("/camera/calibration_file", e.what());
  }
}

// The camera (read whatever the sensing, so every scenario resolves the same keys).
void ReadCamera(KeyReader& k, CameraScenario& cam) {
  CameraIntrinsics& in = cam.intrinsics;
  in.width = k.Integer("/camera/width_px");
  in.height = k.Integer("/camera/height_px");
  in.fx = k.Number("/camera/fx_px");
  in.fy = k.Number("/camera/fy_px");
  in.cx = k.Number("/camera/cx_px", 0.5 * in.width - 0.5);
  in.cy = k.Number("/camera/cy_px", 0.5 * in.height - 0.5);
  cam.eye = 1e-3 * k.Vector("/camera/eye_mm");
  cam.target = 1e-3 * k.Vector("/camera/target_mm");
  if ((cam.eye - cam.target).norm() < 1e-3) k.json().Error("/camera/target_mm", "must differ from /camera/eye_mm");
  cam.calibration_rotation_deg = k.Vector("/camera/calibration_error/rotation_deg");
  cam.calibration_translation = 1e-3 * k.Vector("/camera/calibration_error/translation_mm");
  ReadCalibrationFile(k, cam);
  cam.noise = k.Bool("/camera/noise/enabled");
  cam.depth_std_at_half_m = 1e-3 * k.Number("/camera/noise/depth_std_mm_at_0_5m");
  cam.depth_quantisation = 1e-3 * k.Number("/camera/noise/depth_quantisation_mm");
  cam.grazing_deg = k.Number("/camera/noise/grazing_deg");
  cam.color_std = k.Number("/camera/noise/color_std");
  cam.drop_probability = k.Number("/camera/noise/drop_probability");
  cam.latency_frames = k.Integer("/camera/noise/latency_frames");
  cam.marker_radius = 1e-3 * k.Number("/camera/marker_radius_mm");
  cam.crop_min = 1e-3 * k.Vector("/camera/crop_min_mm").head<3>();
  cam.crop_max = 1e-3 * k.Vector("/camera/crop_max_mm").head<3>();
}

// /camera/faults: an array of {"kind", "from_s", "to_s"} windows.
void ReadFaults(KeyReader& k, const nlohmann::json& doc, CameraScenario& cam) {
  io::JsonReader& r = k.json();
  r.Ignore("/camera/faults");
  if (!doc.contains("camera") || !doc["camera"].is_object() || !doc["camera"].contains("faults")) return;
  const nlohmann::json& faults = doc["camera"]["faults"];
  if (!faults.is_array()) {
    r.Error("/camera/faults", "expected an array of {\"kind\", \"from_s\", \"to_s\"}, got " + faults.dump());
    return;
  }
  for (size_t i = 0; i < faults.size(); ++i) {
    const std::string at = "/camera/faults/" + std::to_string(i);
    const nlohmann::json& f = faults[i];
    const bool shape_ok = f.is_object() && f.size() == 3 && f.contains("kind") && f["kind"].is_string() &&
                          f.contains("from_s") && f["from_s"].is_number() && f.contains("to_s") && f["to_s"].is_number();
    if (!shape_ok) {
      r.Error(at, "expected {\"kind\": string, \"from_s\": number, \"to_s\": number}, got " + f.dump());
      continue;
    }
    const std::string kind = f["kind"].get<std::string>();
    const double from_s = f["from_s"].get<double>(), to_s = f["to_s"].get<double>();
    const auto named = ValueNamed(sim::kSensingFaultKindNames, kind);
    if (!named)
      r.Error(at + "/kind", "expected one of " + NameList(sim::kSensingFaultKindNames) + ", got \"" + kind + "\"");
    else if (!(std::isfinite(from_s) && std::isfinite(to_s) && from_s >= 0 && to_s > from_s))
      r.Error(at, "expected 0 <= from_s < to_s (seconds), got " + f.dump());
    else
      cam.faults.push_back({*named, from_s, to_s});
  }
}

void CrossChecks(io::JsonReader& r, const Scenario& s) {
  const double substeps = s.coarse_rate / s.frame_rate;
  if (std::abs(substeps - std::round(substeps)) > 1e-9)
    r.Error("/coarse/rate_hz", "expected a multiple of /frame_rate_hz (" + std::to_string(s.frame_rate) + " Hz), got " +
                                   std::to_string(s.coarse_rate));
  if ((s.feature_xy - s.manipulated_xy).norm() < 1e-3)
    r.Error("/task/manipulated_xy_mm", "the manipulated point must differ from the feature point");
  // a box [min, max] (m) given by two keys (mm): min below max on every axis
  auto check_box = [&r](const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const char* lo_key, const char* hi_key) {
    for (int i = 0; i < 3; ++i)
      if (!(lo[i] < hi[i])) {
        char buf[200];
        std::snprintf(buf, sizeof buf, "expected below %s on every axis, got %g >= %g mm on %c", hi_key, 1e3 * lo[i],
                      1e3 * hi[i], "xyz"[i]);
        r.Error(lo_key, buf);
      }
  };
  check_box(s.robot.box_min, s.robot.box_max, "/robot/workspace_min_mm", "/robot/workspace_max_mm");
  check_box(s.camera.crop_min, s.camera.crop_max, "/camera/crop_min_mm", "/camera/crop_max_mm");
}

// Where a task's point is: "" on the object's top and outside the fixed region, else why not.
std::string PointProblem(const Scenario& s, const Eigen::Vector2d& xy) {
  char buf[200];
  const Eigen::Vector3d top = SurfacePoint(s, xy);
  const bool on = s.shape == ObjectShape::kSlab ? std::abs(xy.x()) < 0.5 * s.size.x() && std::abs(xy.y()) < 0.5 * s.size.y()
                                                : top.z() >= 1e-3;  // (the dome at least 1 mm above the table)
  if (!on) {
    std::snprintf(buf, sizeof buf, "expected a point on the object's top (%s %g x %g x %g mm), got (%g, %g) mm: off it",
                  ObjectShapeName(s.shape), 1e3 * s.size.x(), 1e3 * s.size.y(), 1e3 * s.size.z(), 1e3 * xy.x(),
                  1e3 * xy.y());
    return buf;
  }
  if (xy.x() <= s.fixed_below_x) {
    std::snprintf(buf, sizeof buf, "expected a point outside the fixed region (x > /object/fixed_below_x_mm = %g mm), got x = %g mm",
                  1e3 * s.fixed_below_x, 1e3 * xy.x());
    return buf;
  }
  return "";
}

// /task/desired_mm: above the table, and near enough the feature that the first frame's
// error is not already past /loop/divergence_mm (the run would stop `diverged` at once).
void DesiredPointChecks(io::JsonReader& r, const Scenario& s) {
  const Eigen::Vector3d& d = *s.desired;
  const Eigen::Vector3d feature = SurfacePoint(s, s.feature_xy);
  char buf[300];
  if (d.z() <= 0) {
    std::snprintf(buf, sizeof buf, "expected a desired point above the table (z > 0 mm, table frame), got (%.4g, %.4g, "
                  "%.4g) mm", 1e3 * d.x(), 1e3 * d.y(), 1e3 * d.z());
    r.Error("/task/desired_mm", buf);
  }
  const double distance = (d - feature).norm();
  if (distance >= s.loop.divergence_error) {
    std::snprintf(buf, sizeof buf, "expected a desired point within /loop/divergence_mm = %.4g mm of the feature's rest "
                  "position (%.4g, %.4g, %.4g) mm, got (%.4g, %.4g, %.4g) mm, %.4g mm from it (the run would stop "
                  "`diverged` at once)", 1e3 * s.loop.divergence_error, 1e3 * feature.x(), 1e3 * feature.y(),
                  1e3 * feature.z(), 1e3 * d.x(), 1e3 * d.y(), 1e3 * d.z(), 1e3 * distance);
    r.Error("/task/desired_mm", buf);
  }
}

// Physical sense, where the values are read (the model builder checks again): the
// points on the object, the desired point above the table and within reach.
// Points 2..F and tools 2..M: on the object, each tool's start in its box, each desired
// point above the table and within /loop/divergence_mm of its feature.
void MorePointChecks(io::JsonReader& r, const Scenario& s) {
  char buf[300];
  for (size_t i = 0; i < s.more_features.size(); ++i) {
    const Scenario::FeaturePoint& f = s.more_features[i];
    const std::string at = "/task/features/" + std::to_string(i + 1);
    if (const std::string p = PointProblem(s, f.xy); !p.empty()) r.Error(at + "/xy_mm", p);
    if (s.reach.cols() > 0) continue;  // (the targets come from the truth: AttachSimulatedWorld)
    const Eigen::Vector3d x_f = SurfacePoint(s, f.xy);
    const Eigen::Vector3d d = f.desired ? *f.desired : Eigen::Vector3d(x_f - f.initial_error);
    if (d.z() <= 0) {
      std::snprintf(buf, sizeof buf, "expected a desired point above the table (z > 0 mm, table frame), got z = %.4g mm", 1e3 * d.z());
      r.Error(at + (f.desired ? "/desired_mm" : "/initial_error_mm"), buf);
    }
    if ((d - x_f).norm() >= s.loop.divergence_error) {
      std::snprintf(buf, sizeof buf, "expected a desired point within /loop/divergence_mm = %.4g mm of the feature's rest "
                    "position, got %.4g mm from it (the run would stop `diverged` at once)", 1e3 * s.loop.divergence_error,
                    1e3 * (d - x_f).norm());
      r.Error(at + (f.desired ? "/desired_mm" : "/initial_error_mm"), buf);
    }
  }
  for (size_t i = 0; i < s.more_tools.size(); ++i) {
    const Scenario::Tool& t = s.more_tools[i];
    const std::string at = "/task/manipulated/" + std::to_string(i + 1);
    if (const std::string p = PointProblem(s, t.xy); !p.empty()) r.Error(at + "/xy_mm", p);
    const Eigen::Vector3d tip = SurfacePoint(s, t.xy);
    if ((tip.array() < t.limits.box_min.array()).any() || (tip.array() > t.limits.box_max.array()).any()) {
      std::snprintf(buf, sizeof buf, "expected the tool's start (%.4g, %.4g, %.4g) mm inside its workspace box, got it outside",
                    1e3 * tip.x(), 1e3 * tip.y(), 1e3 * tip.z());
      r.Error(at + "/workspace_min_mm", buf);
    }
    for (int c = 0; c < 3; ++c)
      if (!(t.limits.box_min[c] < t.limits.box_max[c]))
        r.Error(at + "/workspace_min_mm", std::string("expected below workspace_max_mm on every axis, got not on ") + "xyz"[c]);
  }
}

void PhysicalChecks(io::JsonReader& r, const Scenario& s) {
  MorePointChecks(r, s);
  if (const std::string p = PointProblem(s, s.feature_xy); !p.empty()) r.Error("/task/feature_xy_mm", p);
  if (const std::string p = PointProblem(s, s.manipulated_xy); !p.empty()) r.Error("/task/manipulated_xy_mm", p);
  const Eigen::Vector3d tool = SurfacePoint(s, s.manipulated_xy);
  if ((tool.array() < s.robot.box_min.array()).any() || (tool.array() > s.robot.box_max.array()).any()) {
    char buf[260];
    std::snprintf(buf, sizeof buf, "expected the tool's start (%.4g, %.4g, %.4g) mm inside the box [%.4g, %.4g] x [%.4g, %.4g] x "
                  "[%.4g, %.4g] mm, got it outside",
                  1e3 * tool.x(), 1e3 * tool.y(), 1e3 * tool.z(), 1e3 * s.robot.box_min.x(), 1e3 * s.robot.box_max.x(),
                  1e3 * s.robot.box_min.y(), 1e3 * s.robot.box_max.y(), 1e3 * s.robot.box_min.z(), 1e3 * s.robot.box_max.z());
    r.Error("/robot/workspace_min_mm", buf);
  }
  if (s.desired) return DesiredPointChecks(r, s);
  // the desired point, from the feature's rest position (the settled one is a little lower)
  const double desired_z = SurfacePoint(s, s.feature_xy).z() - s.initial_error.z();
  char buf[260];
  if (desired_z <= 0) {
    std::snprintf(buf, sizeof buf,
                  "expected a desired point x_f - e(0) above the table (z > 0; the feature is at z = %.4g mm, so e_z < %.4g "
                  "mm in the table frame), got e_z = %.4g mm: the desired point %.4g mm below the table top",
                  1e3 * (desired_z + s.initial_error.z()), 1e3 * (desired_z + s.initial_error.z()), 1e3 * s.initial_error.z(),
                  -1e3 * desired_z);
    r.Error("/task/initial_error_mm", buf);
  }
}

}  // namespace

Scenario ParseScenario(const nlohmann::json& doc, const std::string& file, nlohmann::json* resolved,
                       const io::JsonOrigins* origins) {
  io::JsonReader r(doc, file);
  r.SetOrigins(origins);
  KeyReader k(r);
  Scenario s;
  ReadObject(k, s);
  ReadModels(k, s);
  ReadTask(k, s);
  ReadController(k, s.loop);
  ReadLoop(k, s);
  ReadFeatures(r, doc, s, r.resolved().value(nlohmann::json::json_pointer("/task/error_frame"), "") == "camera-down");
  ReadTools(r, doc, s);
  ReadCamera(k, s.camera);
  ReadFaults(k, doc, s.camera);
  CrossChecks(r, s);
  MultipointChecks(r, s);
  if (r.ErrorCount() == 0) PhysicalChecks(r, s);  // (on values that are each valid)
  s.scan_inputs = ScanInputs(r.resolved()).dump();
  r.Finish();
  if (resolved) *resolved = r.resolved();
  return s;
}

Scenario LoadScenario(const std::string& path, const std::vector<std::string>& overrides, nlohmann::json* resolved,
                      const std::function<void(io::LoadedJson&)>& adjust) {
  io::LoadedJson loaded = io::LoadJsonChain(path);
  io::ApplyOverrides(loaded, overrides);
  if (adjust) adjust(loaded);
  return ParseScenario(loaded.doc, path, resolved, &loaded.origins);
}

std::vector<std::string> ScenarioKeys() {
  std::vector<std::string> keys;
  for (const ScenarioKey& key : ScenarioKeyTable()) keys.push_back(key.pointer);
  return keys;
}

CoarseTaskSpec ScenarioTask(const Scenario& s) {
  CoarseTaskSpec t;
  t.params.stiffness = s.coarse_stiffness;
  t.params.damping = s.coarse_damping;
  t.params.node_mass = s.coarse_node_mass;
  t.params.weight_density = s.coarse_weight_density;
  t.params.dt = 1.0 / s.coarse_rate;
  t.fixed_below_x = s.fixed_below_x;
  t.manipulated_point = ManipulatedPoint(s);
  t.feature_point = FeaturePoint(s);
  if (s.desired) t.target = FixedDesired{*s.desired};
  else t.target = DesiredFromFirstObservation{s.initial_error};
  for (const Scenario::FeaturePoint& f : s.more_features) {
    t.more_feature_points.push_back(SurfacePoint(s, f.xy));
    if (f.desired) t.more_targets.push_back(FixedDesired{*f.desired});
    else t.more_targets.push_back(DesiredFromFirstObservation{f.initial_error});
  }
  for (const Scenario::Tool& tool : s.more_tools) t.more_manipulated_points.push_back(SurfacePoint(s, tool.xy));
  if (s.num_features() > 1) {
    t.feature_weights.resize(s.num_features());
    t.feature_weights[0] = s.feature_weight;
    for (size_t p = 0; p < s.more_features.size(); ++p) t.feature_weights[static_cast<Eigen::Index>(p + 1)] = s.more_features[p].weight;
  }
  t.stick = {.radius = s.stick_radius, .length = s.stick_length};
  t.perception = CameraPerception(s.camera.crop_min, s.camera.crop_max, t.stick, s.camera.marker_radius);
  return t;
}

}  // namespace softservo

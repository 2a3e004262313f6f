#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "sim/camera_world.h"
#include "sim/experiment.h"
#include "sim/virtual_camera.h"
#include "io/calibration_file.h"
#include "io/digest.h"
#include "io/eigen_json.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "scenario/scenario_keys.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

std::string ErrorsOf(const nlohmann::json& doc) {
  try {
    ParseScenario(doc, "bad.json", nullptr);
  } catch (const io::ScenarioError& e) {
    return e.what();
  }
  return "";
}

TEST(Scenario, EveryClassOfBadInputIsNamedWithItsPathAllAtOnce) {
  const nlohmann::json doc = nlohmann::json::parse(R"({
    "objcet": {},
    "coarse": {"nodes": "many", "stiffness_n_per_m": [30, 10], "damping_ns_per_m": -1, "rate_hz": 601},
    "truth": {"density_kg_per_m3": 1e9},
    "controller": {"type": "magic", "gp": 0.7, "gain": 3},
    "object": {"size_mm": [0.1, 0.07, 0.06]}
  })");
  const std::string text = ErrorsOf(doc);
  EXPECT_THAT(text, HasSubstr("bad.json: /objcet: unknown key"));
  EXPECT_THAT(text, HasSubstr("bad.json: /controller/gain: unknown key"));
  EXPECT_THAT(text, HasSubstr("bad.json: /coarse/nodes: expected an integer, got string \"many\""));
  EXPECT_THAT(text, HasSubstr("bad.json: /coarse/stiffness_n_per_m: expected an array of 3 numbers [N/m]"));
  EXPECT_THAT(text, HasSubstr("bad.json: /coarse/damping_ns_per_m: expected a value in [1e-06, 1e+06] N s/m, got -1"));
  EXPECT_THAT(text, HasSubstr("bad.json: /truth/density_kg_per_m3: expected a value in [1, 100000] kg/m^3, got 1e+09"));
  EXPECT_THAT(text, HasSubstr("bad.json: /controller/type: expected one of \"pa\", \"static\", \"pid\", \"jacobian\", got \"magic\""));
  EXPECT_THAT(text, HasSubstr("bad.json: /task/initial_error_mm: required key missing"));
  // a unit mistake: metres given where millimetres are expected
  EXPECT_THAT(text, HasSubstr("bad.json: /object/size_mm/0: expected a value in [5, 2000] mm, got 0.1"));
  EXPECT_THAT(text, HasSubstr("bad.json: /coarse/rate_hz: expected a multiple of /frame_rate_hz"));
}

TEST(Scenario, BadCameraKeysAreRejected) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"sensing", "camera"},
                        {"camera",
                         {{"eye_mm", {0, 0, 20}},
                          {"noise", {{"drop_probability", 1.5}, {"grazing", 70}}},
                          {"faults", {{{"kind", "blind"}, {"from_s", 1}, {"to_s", 2}},
                                      {{"kind", "nan_depth"}, {"from_s", 3}, {"to_s", 2}},
                                      {{"kind", "nan_depth"}}}}}}};
  const std::string text = ErrorsOf(doc);
  EXPECT_THAT(text, HasSubstr("/camera/target_mm: must differ from /camera/eye_mm"));
  EXPECT_THAT(text, HasSubstr("/camera/noise/drop_probability: expected a value in [0, 0.99], got 1.5"));
  EXPECT_THAT(text, HasSubstr("/camera/noise/grazing: unknown key"));
  EXPECT_THAT(text, HasSubstr("/camera/faults/0/kind: expected one of occlude_marker, no_object, nan_depth, "
                              "repeat_frame, got \"blind\""));
  EXPECT_THAT(text, HasSubstr("/camera/faults/1: expected 0 <= from_s < to_s"));
  EXPECT_THAT(text, HasSubstr("/camera/faults/2: expected {\"kind\": string"));
}

// The damped inverse is PA's: with another controller it would be silently ignored.
TEST(Scenario, DampedInverseOnlyWithPa) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"controller", {{"type", "pid"}, {"dls_damping", 0.1}}}};
  EXPECT_EQ(ErrorsOf(doc), "bad.json: /controller/dls_damping: only the PA controller uses it; expected 0 "
                           "(or no key) with /controller/type \"pid\", got 0.1");
  doc["controller"]["dls_damping"] = 1e-7;
  EXPECT_THAT(ErrorsOf(doc), ::testing::EndsWith("got 1e-07"));
  doc["controller"]["type"] = "pa";
  EXPECT_EQ(ErrorsOf(doc), "");
}

// The quasi-static law needs gamma^inf (docs/findings.md#law); the paper's law takes any
// gamma; an unknown law is named with its choices.
TEST(Scenario, QuasiStaticLawOnlyWithStaticGamma) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"controller", {{"type", "pa"}, {"law", "quasi-static"}, {"gamma", "frame"}}}};
  EXPECT_EQ(ErrorsOf(doc), "bad.json: /controller/law: \"quasi-static\" is the law consistent with γ^∞: it needs "
                           "/controller/gamma \"static\", got \"frame\"");
  doc["controller"]["gamma"] = "static";
  EXPECT_EQ(ErrorsOf(doc), "");
  doc["controller"]["law"] = "paper";
  doc["controller"]["gamma"] = "frame";
  EXPECT_EQ(ErrorsOf(doc), "");
  doc["controller"]["law"] = "consistent";
  EXPECT_EQ(ErrorsOf(doc), "bad.json: /controller/law: expected one of \"paper\", \"quasi-static\", got \"consistent\"");
}

TEST(Scenario, SelectiveSaturationOnlyWithPa) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"controller", {{"type", "pid"}, {"saturation", "selective"}}}};
  EXPECT_EQ(ErrorsOf(doc), "bad.json: /controller/saturation: only the PA controller uses it; expected \"norm\" (or "
                           "no key) with /controller/type \"pid\", got \"selective\"");
  doc["controller"]["type"] = "pa";
  EXPECT_EQ(ErrorsOf(doc), "");
  EXPECT_EQ(ParseScenario(doc, "bad.json", nullptr).loop.pa.saturation, PaSaturation::kSelective);
  doc["controller"]["saturation"] = "sdls";
  EXPECT_EQ(ErrorsOf(doc), "bad.json: /controller/saturation: expected one of \"norm\", \"selective\", got \"sdls\"");
}

TEST(Scenario, NonFiniteIsRejected) {
  nlohmann::json doc;
  // nlohmann cannot hold NaN from text; overrides can: "--set /loop/duration_s=NaN" is a string
  doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}};
  io::ApplyOverrides(doc, {"/loop/duration_s=NaN"});
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("/loop/duration_s: expected a number [s], got string \"NaN\""));
  doc["loop"]["duration_s"] = std::numeric_limits<double>::infinity();
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("/loop/duration_s: expected a finite number"));
}

TEST(Scenario, OverridesAndBaseMerge) {
  const std::string dir = ::testing::TempDir();
  std::ofstream(dir + "/b.json") << R"({"seed": 7, "coarse": {"nodes": 2059}, "task": {"initial_error_mm": [1, 2, 3]}})";
  std::ofstream(dir + "/c.json") << R"({"base": "b.json", "coarse": {"rate_hz": 1200}})";
  nlohmann::json doc = io::LoadJsonWithBase(dir + "/c.json");
  io::ApplyOverrides(doc, {"/controller/type=pid", "/seed=9"});
  nlohmann::json resolved;
  const Scenario s = ParseScenario(doc, "c.json", &resolved);
  EXPECT_EQ(s.coarse_nodes, 2059);
  EXPECT_EQ(s.coarse_rate, 1200);
  EXPECT_EQ(s.seed, 9u);
  EXPECT_EQ(s.loop.controller, ControllerKind::kPid);
  EXPECT_EQ(resolved["controller"]["gp"], 0.7);  // defaults are resolved
  EXPECT_THROW(io::ApplyOverrides(doc, {"controller/type=pid"}), io::ScenarioError);
}

// A file key's relative path: from a scenario file, relative to the folder of the file
// that holds it (a base in another folder: the base's); from --set, relative to the
// working directory, as the README's `run SCENARIO --set /coarse/mesh_file=coarse.msh`
// types it; config.json holds the absolute path.
TEST(ScenarioPaths, FromAFileRelativeToThatFileFromSetToTheWorkingDirectory) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::absolute(fs::path(::testing::TempDir()) / "scenario_paths");
  fs::remove_all(dir);
  for (const char* d : {"scn", "base", "cwd"}) fs::create_directories(dir / d);
  const std::string calibration =
      R"({"format": "softservo-calibration", "version": 1, "X_bc": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]})";
  for (const char* d : {"base", "cwd"}) std::ofstream(dir / d / "calib.json") << calibration;
  for (const char* d : {"scn", "cwd"}) std::ofstream(dir / d / "coarse.msh") << "";
  std::ofstream(dir / "base" / "b.json")
      << R"({"task": {"initial_error_mm": [1, 2, 3]}, "camera": {"calibration_file": "calib.json"}})";
  std::ofstream(dir / "scn" / "s.json") << R"({"base": "../base/b.json", "coarse": {"mesh_file": "coarse.msh"}})";
  const fs::path cwd = fs::current_path();
  fs::current_path(dir / "cwd");
  nlohmann::json resolved;
  const Scenario from_files = LoadScenario("../scn/s.json", {}, &resolved);
  EXPECT_EQ(from_files.coarse_mesh_file, (dir / "scn" / "coarse.msh").string());
  EXPECT_EQ(from_files.camera.calibration_file, (dir / "base" / "calib.json").string());
  EXPECT_EQ(resolved["coarse"]["mesh_file"], (dir / "scn" / "coarse.msh").string());
  const Scenario from_set =
      LoadScenario("../scn/s.json", {"/coarse/mesh_file=coarse.msh", "/camera/calibration_file=calib.json"}, &resolved);
  EXPECT_EQ(from_set.coarse_mesh_file, (dir / "cwd" / "coarse.msh").string());
  EXPECT_EQ(from_set.camera.calibration_file, (dir / "cwd" / "calib.json").string());
  EXPECT_EQ(resolved["camera"]["calibration_file"], (dir / "cwd" / "calib.json").string());
  // a --set path that is not in the working directory is refused, naming both paths
  try {
    LoadScenario("../scn/s.json", {"/coarse/mesh_file=nope.msh"}, nullptr);
    ADD_FAILURE() << "a missing mesh file was accepted";
  } catch (const io::ScenarioError& e) {
    EXPECT_THAT(e.what(), HasSubstr("--set /coarse/mesh_file=nope.msh: /coarse/mesh_file: expected a mesh file, got "
                                    "'nope.msh' (" + (dir / "cwd" / "nope.msh").string() + ": no such file"));
  }
  fs::current_path(cwd);
  fs::remove_all(dir);
}

// LoadScenario, every command's loader: a bad value names the file and key, a base as
// "B (base of F)", a --set the --set, and a command's own setting (the `adjust` hook,
// after the overrides) the origin the command records for it.
TEST(LoadScenario, EveryMessageNamesWhereTheValueCameFrom) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::absolute(fs::path(::testing::TempDir()) / "load_scenario");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string base = (dir / "base.json").string(), child = (dir / "child.json").string();
  std::ofstream(base) << R"({"task": {"initial_error_mm": [1, 2, 3]}, "loop": {"duration_s": -1}})";
  std::ofstream(child) << R"({"base": "base.json", "seed": 2})";
  auto message = [&](const std::vector<std::string>& sets, const std::function<void(io::LoadedJson&)>& adjust) {
    try {
      LoadScenario(child, sets, nullptr, adjust);
    } catch (const io::ScenarioError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_THAT(message({}, {}), HasSubstr(base + " (base of " + child + "): /loop/duration_s: "));
  EXPECT_THAT(message({"/loop/duration_s=-2"}, {}), HasSubstr("--set /loop/duration_s=-2: /loop/duration_s: "));
  const std::string adjusted = message({"/loop/duration_s=5"}, [](io::LoadedJson& loaded) {
    loaded.doc["controller"]["gp"] = -1;
    loaded.origins.Record(-1, "/controller/gp", "--gain -1");
  });
  EXPECT_THAT(adjusted, HasSubstr("--gain -1: /controller/gp: "));
  EXPECT_THAT(adjusted, Not(HasSubstr("/loop/duration_s")));  // the --set came first, the adjustment after
  fs::remove_all(dir);
}

// /task/desired_mm: an absolute desired point, refused when not finite, below the table
// or farther from the feature than /loop/divergence_mm, each naming the key.
TEST(Scenario, DesiredPointKey) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}, {"desired_mm", {-20, 5, 40}}}}};
  const Scenario s = ParseScenario(doc, "d.json", nullptr);
  ASSERT_TRUE(s.desired.has_value());
  EXPECT_EQ(*s.desired, Eigen::Vector3d(-0.020, 0.005, 0.040));
  EXPECT_FALSE(ParseScenario(nlohmann::json{{"task", {{"initial_error_mm", {1, 2, 3}}}}}, "e.json", nullptr).desired);
  doc["task"]["desired_mm"] = {-20, 5, std::numeric_limits<double>::quiet_NaN()};
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("bad.json: /task/desired_mm/2: expected a value in [-2000, 2000] mm, got nan"));
  doc["task"]["desired_mm"] = {-20, 5, -1};
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("bad.json: /task/desired_mm: expected a desired point above the table (z > 0 mm"));
  doc["task"]["desired_mm"] = {500, 5, 40};
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("bad.json: /task/desired_mm: expected a desired point within /loop/divergence_mm "
                                       "= 150 mm of the feature's rest position"));
  doc["task"]["desired_mm"] = {1, 2};
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("bad.json: /task/desired_mm: expected an array of 3 numbers [mm]"));
}

// The stick's geometry and the crop box: their defaults are what the virtual camera and
// perception used before they were keys (4 mm, 0.25 m, removal to 0.5 m above the tip,
// no crop); an inverted box is refused naming both keys; the box reaches perception in
// metres.
TEST(Scenario, StickAndCropKeys) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}};
  const Scenario d = ParseScenario(doc, "d.json", nullptr);
  EXPECT_EQ(d.stick_radius, 0.004);
  EXPECT_EQ(d.stick_length, 0.25);
  EXPECT_EQ(d.stick_radius, sim::CameraSceneStyle{}.stick_radius_m);
  EXPECT_EQ(d.stick_length, sim::CameraSceneStyle{}.stick_length_m);
  const PerceptionConfig dc = ScenarioTask(d).perception;
  EXPECT_EQ(dc.stick_length_m, 0.5);
  EXPECT_EQ(dc.crop_min_m, Eigen::Vector3d::Constant(-10.0));
  EXPECT_EQ(dc.crop_max_m, Eigen::Vector3d::Constant(10.0));
  doc["robot"] = {{"stick_radius_mm", 6}, {"stick_length_mm", 180}};
  doc["camera"] = {{"crop_min_mm", {-80, -60, 2}}, {"crop_max_mm", {90, 60, 120}}};
  const Scenario s = ParseScenario(doc, "s.json", nullptr);
  EXPECT_DOUBLE_EQ(s.stick_radius, 0.006);
  EXPECT_DOUBLE_EQ(s.stick_length, 0.18);
  const PerceptionConfig c = ScenarioTask(s).perception;
  EXPECT_EQ(c.stick_length_m, s.stick_length + 0.25);
  EXPECT_TRUE(c.crop_min_m.isApprox(Eigen::Vector3d(-0.08, -0.06, 0.002), 1e-15)) << c.crop_min_m.transpose();
  EXPECT_TRUE(c.crop_max_m.isApprox(Eigen::Vector3d(0.09, 0.06, 0.12), 1e-15)) << c.crop_max_m.transpose();
  doc["camera"]["crop_min_mm"] = {100, -60, 2};
  doc["robot"]["stick_radius_mm"] = 0.1;
  const std::string text = ErrorsOf(doc);
  EXPECT_THAT(text, HasSubstr("bad.json: /camera/crop_min_mm: expected below /camera/crop_max_mm on every axis, got "
                              "100 >= 90 mm on x"));
  EXPECT_THAT(text, HasSubstr("bad.json: /robot/stick_radius_mm: expected a value in [0.5, 50] mm, got 0.1"));
}

TEST(ScenarioDocs, EveryKeyIsDocumented) {
  std::ifstream in(std::string(SOFTSERVO_SOURCE_DIR) + "/docs/scenario.md");
  ASSERT_TRUE(in) << "docs/scenario.md missing";
  std::stringstream text;
  text << in.rdbuf();
  for (const std::string& key : ScenarioKeys()) EXPECT_THAT(text.str(), HasSubstr("`" + key + "`")) << key;
}

TEST(ScenarioDocs, KeyTableIsTheGeneratedOne) {
  std::ifstream in(std::string(SOFTSERVO_SOURCE_DIR) + "/docs/scenario.md");
  ASSERT_TRUE(in) << "docs/scenario.md missing";
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(), WithScenarioKeysTable(text.str()))
      << "docs/scenario.md's key table is not scenario/scenario_keys.cc's: run softservo scenario-keys --docs docs/scenario.md";
}

TEST(ScenarioKeys, TheTableIsWhatTheParserReads) {
  // every key the parser resolves is in the table, and every table key with a value is resolved
  nlohmann::json resolved;
  ParseScenario(nlohmann::json{{"task", {{"initial_error_mm", {0, 0, 0}}}}}, "<keys>", &resolved);
  std::set<std::string> leaves;
  std::function<void(const nlohmann::json&, const std::string&)> walk = [&](const nlohmann::json& j,
                                                                            const std::string& p) {
    if (!j.is_object()) return void(leaves.insert(p));
    for (const auto& [k, v] : j.items()) walk(v, p + "/" + k);
  };
  walk(resolved, "");
  for (const std::string& p : leaves) EXPECT_NO_THROW(FindScenarioKey(p)) << p;
  for (const ScenarioKey& k : ScenarioKeyTable()) {
    const bool free_form = k.type == KeyType::kAny || k.type == KeyType::kFaults || std::string(k.pointer) == "/base";
    EXPECT_EQ(leaves.count(k.pointer), free_form || k.optional ? 0u : 1u) << k.pointer;
    if (!k.default_value.is_null()) {
      EXPECT_EQ(resolved[nlohmann::json::json_pointer(k.pointer)], k.default_value) << k.pointer;
    }
  }
  EXPECT_THROW(FindScenarioKey("/controler/gp"), std::out_of_range);
}

TEST(ScenarioKeys, EnumsAfterParsing) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"object", {{"shape", "slab"}}},
                        {"coarse", {{"source", "scan"}}},
                        {"sensing", "camera"},
                        {"camera", {{"faults", {{{"kind", "nan_depth"}, {"from_s", 1}, {"to_s", 2}}}}}}};
  const Scenario s = ParseScenario(doc, "enums.json", nullptr);
  EXPECT_EQ(s.shape, ObjectShape::kSlab);
  EXPECT_EQ(s.coarse_source, CoarseSource::kScan);
  EXPECT_EQ(s.sensing, Sensing::kCamera);
  ASSERT_EQ(s.camera.faults.size(), 1u);
  EXPECT_EQ(s.camera.faults[0].kind, sim::SensingFaultWindow::Kind::kNanDepth);
  EXPECT_STREQ(ObjectShapeName(s.shape), "slab");
  EXPECT_STREQ(CoarseSourceName(s.coarse_source), "scan");
  EXPECT_STREQ(SensingName(s.sensing), "camera");
  EXPECT_DOUBLE_EQ(s.size.x(), 0.2);  // the slab's default size
  EXPECT_DOUBLE_EQ(s.initial_error.z(), 0.003);
}

// Every enum-valued key: its choices are the enum's name table, and each name parses to
// the value the table gives it (no key's choices matched to the enum by position).
template <class Enum, size_t N, class Field>
void ExpectEveryNameParses(const char* pointer, const EnumName<Enum> (&names)[N], Field field) {
  EXPECT_EQ(FindScenarioKey(pointer).choices, NamesOf(names)) << pointer;
  for (const auto& [value, name] : names) {
    nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}, {"controller", {{"gamma", "static"}}}};
    doc[nlohmann::json::json_pointer(pointer)] = name;
    EXPECT_EQ(field(ParseScenario(doc, "enums.json", nullptr)), value) << pointer << " = " << name;
  }
}

TEST(ScenarioKeys, EveryEnumNameParsesToItsValue) {
  ExpectEveryNameParses("/object/shape", kObjectShapeNames, [](const Scenario& s) { return s.shape; });
  ExpectEveryNameParses("/coarse/source", kCoarseSourceNames, [](const Scenario& s) { return s.coarse_source; });
  ExpectEveryNameParses("/truth/integrator", kTruthIntegratorNames, [](const Scenario& s) { return s.truth_integrator; });
  ExpectEveryNameParses("/controller/type", kControllerNames, [](const Scenario& s) { return s.loop.controller; });
  ExpectEveryNameParses("/controller/law", kPaLawNames, [](const Scenario& s) { return s.loop.pa.law; });
  ExpectEveryNameParses("/loop/profile", kManipulationProfileNames, [](const Scenario& s) { return s.loop.profile; });
  ExpectEveryNameParses("/sensing", kSensingNames, [](const Scenario& s) { return s.sensing; });
  ExpectEveryNameParses("/loop/feature_model/carry", kFeatureModelCarryNames,
                        [](const Scenario& s) { return s.loop.feature_model.carry; });
  EXPECT_EQ(FindScenarioKey("/controller/gamma").choices, NamesOf(kGammaModeNames));
  for (const auto& [value, name] : kGammaModeNames) {
    const nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}, {"controller", {{"gamma", name}}}};
    EXPECT_EQ(ParseScenario(doc, "enums.json", nullptr).loop.gamma_mode, value) << name;
  }
  EXPECT_EQ(FindScenarioKey("/controller/saturation").choices, NamesOf(kPaSaturationNames));
  for (const auto& [value, name] : kPaSaturationNames) {
    const nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}, {"controller", {{"saturation", name}}}};
    EXPECT_EQ(ParseScenario(doc, "enums.json", nullptr).loop.pa.saturation, value) << name;
  }
  EXPECT_EQ(FindScenarioKey("/camera/faults").choices, NamesOf(sim::kSensingFaultKindNames));
  for (const auto& [value, name] : sim::kSensingFaultKindNames) {
    const nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                                {"camera", {{"faults", {{{"kind", name}, {"from_s", 1}, {"to_s", 2}}}}}}};
    const Scenario s = ParseScenario(doc, "enums.json", nullptr);
    ASSERT_EQ(s.camera.faults.size(), 1u);
    EXPECT_EQ(s.camera.faults[0].kind, value) << name;
  }
}

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(io::Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(io::Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

Scenario SmallScenario(const std::string& gamma = "frame", const std::string& sensing = "oracle") {
  nlohmann::json doc = {{"sensing", sensing},
                        {"coarse", {{"nodes", 2059}}},
                        {"truth", {{"nodes", 4000}, {"stiffness_variation", 0.1}}},
                        {"task", {{"initial_error_mm", {15, 10, -5}}, {"feature_xy_mm", {10, 0}}, {"manipulated_xy_mm", {40, 0}}}},
                        {"controller", {{"gamma", gamma}}},
                        {"loop", {{"duration_s", 1.0}}}};
  return ParseScenario(doc, "small", nullptr);
}

// The prediction of a rig run renders from where the lab's calibration puts the camera:
// with /camera/calibration_file the virtual camera sits at the file's X_b_table^-1 X_bc
// (not at /camera/eye_mm looking at /camera/target_mm) and perception uses that pose too;
// without one, the look-at pose.
TEST(Experiment, VirtualCameraSitsWhereTheCalibrationFileSays) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::absolute(fs::path(::testing::TempDir()) / "camera_from_calibration");
  fs::create_directories(dir);
  Eigen::Isometry3d X_b_table = Eigen::Isometry3d::Identity();
  X_b_table.linear() = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X_b_table.translation() = Eigen::Vector3d(0.4, 0.1, -0.02);
  const Eigen::Isometry3d X_tc = sim::CameraLookAt({0.12, -0.3, 0.5}, {0.01, 0.0, 0.02});  // the lab's camera
  const std::string path = (dir / "calib.json").string();
  nlohmann::json calib = io::CalibrationDocument(X_b_table * X_tc);
  calib["X_b_table"] = io::PoseRows(X_b_table);
  std::ofstream(path) << calib.dump(2);
  const Eigen::Isometry3d expected = io::ReadCalibrationFile(path).CameraInTable();
  ASSERT_LT((expected.matrix() - X_tc.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  const nlohmann::json doc = {{"sensing", "camera"},
                              {"coarse", {{"nodes", 2059}}},
                              {"truth", {{"nodes", 2059}}},
                              {"camera", {{"calibration_file", path}}},
                              {"task", {{"initial_error_mm", {15, 10, -5}}}},
                              {"loop", {{"duration_s", 0.1}}}};
  const Scenario s = ParseScenario(doc, "small", nullptr);
  ASSERT_TRUE(s.camera.calibrated_pose.has_value());
  EXPECT_TRUE(SimCameraPose(s.camera).isApprox(expected, 0)) << SimCameraPose(s.camera).matrix();
  const SimulatedRun e = BuildSimulatedRun(s, ::testing::TempDir() + "/cache");
  const std::unique_ptr<sim::SimCamera> camera = MakeSimCamera(s, e.truth, e.truth.mesh);
  EXPECT_EQ(camera->camera().pose().matrix(), expected.matrix());     // the render's pose
  EXPECT_EQ(camera->sensing().X_bc_est().matrix(), expected.matrix());  // perception's
  EXPECT_EQ(e.info["camera"]["pose_source"], "calibration_file");
  for (int c = 0; c < 3; ++c) EXPECT_EQ(e.info["camera"]["eye_mm"][c].get<double>(), 1e3 * expected.translation()[c]);
  // no file: the look from /camera/eye_mm at /camera/target_mm
  Scenario plain = s;
  plain.camera.calibrated_pose.reset();
  plain.camera.calibration_file.clear();
  EXPECT_EQ(SimCameraPose(plain.camera).matrix(), sim::CameraLookAt(s.camera.eye, s.camera.target).matrix());
  EXPECT_EQ(MakeSimCamera(plain, e.truth, e.truth.mesh)->camera().pose().matrix(),
            sim::CameraLookAt(s.camera.eye, s.camera.target).matrix());
}

TEST(Experiment, TruthSettlesUnderGravityWithLessThanFivePercentSag) {
  Scenario s = SmallScenario();
  s.truth_nodes = 7103;  // the paper's resolution; the default truth (20000) is finer still
  const SimulatedRun e = BuildSimulatedRun(s, ::testing::TempDir() + "/cache");
  const double sag = e.info["truth"]["sag_percent"];
  EXPECT_GT(sag, 0.1) << "gravity must act on the truth";
  EXPECT_LT(sag, 5.0);
  EXPECT_TRUE(e.coarse.model->stability.ok);
  EXPECT_TRUE(e.truth.model->stability.ok);
  // the truth is finer than the coarse model and has its own mesh
  EXPECT_GT(e.truth.mesh.num_nodes(), e.coarse.mesh.num_nodes());
}

// SHA-256 of the run's bytes: the truth's final state (t, x, v) and every frame's t, e and
// |F| as the doubles' bytes (not std::hash<double>, whose value the standard leaves to
// the library).
// sensing = oracle_visible: the oracle's correspondences, only on the coarse surface
// nodes the camera sees. With the default camera (at y = -250 mm, 450 mm up, looking at
// the ball) the top and the camera's side are kept (78 % of the oracle's nodes), the far
// side's lower belt is not;
// the kept targets are the oracle's own.
TEST(Experiment, OracleVisibleCorrectsOnlyWhatTheCameraWouldSee) {
  SimulatedRun all = BuildSimulatedRun(SmallScenario("frame", "oracle"), ::testing::TempDir() + "/cache");
  SimulatedRun seen = BuildSimulatedRun(SmallScenario("frame", "oracle_visible"), ::testing::TempDir() + "/cache");
  EXPECT_STREQ(SensingName(SmallScenario("frame", "oracle_visible").sensing), "oracle_visible");
  const Observation a = all.world->Sense(), v = seen.world->Sense();
  ASSERT_TRUE(v.valid);
  EXPECT_EQ(v.feature, a.feature);
  const size_t n_all = a.observed_nodes.size(), n_seen = v.observed_nodes.size();
  EXPECT_GT(n_seen, n_all / 4) << n_seen << " of " << n_all;
  EXPECT_LT(n_seen, 0.85 * n_all) << n_seen << " of " << n_all;  // 554 of 710 when written
  ASSERT_EQ(v.targets.cols(), static_cast<Eigen::Index>(n_seen));
  std::map<int32_t, Eigen::Vector3d> oracle;
  for (size_t k = 0; k < n_all; ++k) oracle[a.observed_nodes[k]] = a.targets.col(k);
  for (size_t k = 0; k < n_seen; ++k) {
    ASSERT_TRUE(oracle.count(v.observed_nodes[k])) << "node " << v.observed_nodes[k] << " is not the oracle's";
    EXPECT_EQ(v.targets.col(k), oracle[v.observed_nodes[k]]);
  }
  const std::set<int32_t> kept(v.observed_nodes.begin(), v.observed_nodes.end());
  const Eigen::Matrix3Xd& x = seen.coarse.mesh.nodes;
  int top = a.observed_nodes[0], far_low = 0, far_low_kept = 0;
  for (int32_t i : a.observed_nodes) {
    if (x(2, i) > x(2, top)) top = i;
    if (x(1, i) > 0.03 && x(2, i) < 0.02) {  // the far side's lower belt, facing away from the camera
      ++far_low;
      far_low_kept += kept.count(i);
    }
  }
  EXPECT_TRUE(kept.count(top)) << "the top is in view";
  EXPECT_GT(far_low, 10);
  EXPECT_EQ(far_low_kept, 0);
  EXPECT_EQ(seen.info["camera"]["visibility"], "VisibleSurfaceNodes from the camera's true pose");
}

std::string RunAndHash(int threads = 1, const std::string& gamma = "frame", const std::string& sensing = "oracle",
                       int command_delay_frames = 0) {
  SimulatedRun e = BuildSimulatedRun(SmallScenario(gamma, sensing), ::testing::TempDir() + "/cache");
  LoopConfig cfg = SmallScenario(gamma, sensing).loop;
  cfg.threads = threads;
  cfg.command_delay_frames = command_delay_frames;
  const LoopResult r = RunClosedLoop(cfg, e.coarse.setup, *e.world);
  std::string bytes;
  auto add = [&bytes](const double* p, size_t n) { bytes.append(reinterpret_cast<const char*>(p), n * sizeof(double)); };
  const MsmState& truth = e.world->truth_state();
  add(&truth.t, 1);
  add(truth.x.data(), truth.x.size());
  add(truth.v.data(), truth.v.size());
  for (const FrameRecord& f : r.frames) {
    add(&f.t, 1);
    add(f.error.data(), 3);
    add(&f.force_n, 1);
  }
  return io::Sha256Hex(bytes);
}

TEST(Determinism, SameScenarioSameSeedGivesIdenticalRunsAlsoInParallel) {
  const std::string first = RunAndHash();
  EXPECT_EQ(RunAndHash(), first);
  std::string a, b;
  std::thread t1([&] { a = RunAndHash(); });
  std::thread t2([&] { b = RunAndHash(); });
  t1.join();
  t2.join();
  EXPECT_EQ(a, first);
  EXPECT_EQ(b, first);
}

// --threads 2 (the truth's and the coarse model's two-part advance, gamma^inf's lane
// pass and columns, the correction's queries through the camera) changes no bit of a run.
TEST(Determinism, ThreadCountDoesNotChangeARun) {
  for (const std::string gamma : {"frame", "static"}) {
    const std::string one = RunAndHash(1, gamma);
    EXPECT_EQ(RunAndHash(2, gamma), one) << gamma;
  }
  const std::string visible = RunAndHash(1, "static", "oracle_visible");
  EXPECT_EQ(RunAndHash(2, "static", "oracle_visible"), visible) << "oracle_visible";
  EXPECT_NE(visible, RunAndHash(1, "static", "oracle")) << "fewer corrected nodes, another run";
  const std::string camera = RunAndHash(1, "static", "camera");
  EXPECT_EQ(RunAndHash(2, "static", "camera"), camera) << "camera";
}

// A command delay of one frame on two threads runs the truth's advance and the next
// frame's sensing beside the controller's stages; on one thread the same stages run one
// after the other, the reference: the same bits, with the oracle and through the camera.
TEST(Determinism, TheTruthBesideTheControllerChangesNoBit) {
  for (const std::string sensing : {"oracle", "camera"}) {
    const std::string one = RunAndHash(1, "static", sensing, 1);
    EXPECT_EQ(RunAndHash(2, "static", sensing, 1), one) << sensing;
    EXPECT_NE(one, RunAndHash(1, "static", sensing, 0)) << sensing << ": the delay moves the run";
  }
  const std::string frame = RunAndHash(1, "frame", "oracle", 1);
  EXPECT_EQ(RunAndHash(2, "frame", "oracle", 1), frame) << "gamma = frame";
}

// Golden regression: the hash of a fixed small closed-loop run (truth state + |e| per
// frame). Change kGolden only on purpose, when the physics or the loop changes; the
// new value is printed on mismatch.
TEST(Regression, GoldenRunHash) {
  // (until 2026-12: a 64-bit FNV mix of HashState and std::hash<double> of |e|,
  // 0x760d1078c1a520c3 for this run: the same run, hashed by its bytes now)
  const std::string kGolden = "d2ed7b37825ad67d2dd22f3a9b720619939531da98c4ccd0802f5b47f8c593e8";
  const std::string h = RunAndHash();
  EXPECT_EQ(h, kGolden) << "new golden hash: \"" << h << "\"";
}

}  // namespace
}  // namespace softservo

#include "tools/sweep/spec.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/json_reader.h"
#include "scenario/scenario_file.h"

namespace softservo {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Not;
using json = nlohmann::json;

const std::string kBase = R"({"name": "b", "task": {"initial_error_mm": [1, 2, 3]}, "coarse": {"nodes": 600}})";

// Writes base.json and sweep.json into a fresh folder; returns the sweep's path.
std::string Write(const std::string& test, const std::string& sweep, const std::string& base = kBase) {
  const std::string dir = ::testing::TempDir() + "/sweep_spec_" + test;
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/base.json") << base;
  std::ofstream(dir + "/sweep.json") << sweep;
  return dir + "/sweep.json";
}

std::string ErrorsOf(const std::string& path) {
  try {
    LoadSweep(path);
  } catch (const io::ScenarioError& e) {
    return e.what();
  }
  return "";
}

std::string Overrides(const SweepRun& run) {
  std::string out;
  for (const SweepSet& s : run.sets) out += (out.empty() ? "" : " ") + s.pointer + "=" + s.value.dump();
  return out;
}

TEST(SweepSpec, AxesAreACartesianProductFirstAxisOutermostSeedsInnermost) {
  const std::string path = Write("product", R"({
    "base": "base.json",
    "axes": [
      {"name": "controller", "path": "/controller/type", "values": ["pa", "pid"]},
      {"name": "gain", "path": "/controller/gp", "values": [0.5, 1], "labels": ["low", "high"]}
    ],
    "seeds": [3, 4]
  })");
  const Sweep s = LoadSweep(path);
  ASSERT_EQ(s.runs.size(), 8u);
  std::vector<std::string> ids;
  for (const auto& r : s.runs) ids.push_back(r.run_id);
  EXPECT_THAT(ids, ElementsAre("pa_low_s3", "pa_low_s4", "pa_high_s3", "pa_high_s4", "pid_low_s3", "pid_low_s4",
                               "pid_high_s3", "pid_high_s4"));
  EXPECT_THAT(s.label_names, ElementsAre("controller", "gain"));
  const SweepRun& r = s.runs[5];
  EXPECT_EQ(r.index, 5);
  EXPECT_EQ(Label(r, "controller"), "pid");
  EXPECT_EQ(Label(r, "gain"), "low");
  EXPECT_EQ(r.seed, 4);
  // the run is named after its id; then the axes in order, the seed last
  EXPECT_EQ(Overrides(r), "/name=\"pid_low_s4\" /controller/type=\"pid\" /controller/gp=0.5 /seed=4");
  EXPECT_EQ(r.config_sha256.size(), 64u);
  EXPECT_NE(r.config_sha256, s.runs[4].config_sha256);
  EXPECT_TRUE(std::filesystem::path(s.base).is_absolute());
}

TEST(SweepSpec, CommandLineOverridesWinOverTheFile) {
  const std::string path = Write("cli", R"({
    "base": "base.json",
    "axes": [{"name": "gain", "path": "/controller/gp", "values": [0.5, 1], "labels": ["low", "high"]}]
  })");
  const Sweep s = LoadSweep(path, {"/coarse/nodes=700", "/controller/gp=0.9", "/controller/type=pid"});
  ASSERT_EQ(s.runs.size(), 2u);
  EXPECT_EQ(Overrides(s.runs[1]), "/name=\"high\" /coarse/nodes=700 /controller/gp=0.9 /controller/type=\"pid\"");
  EXPECT_EQ(Overrides(s.runs[0]), "/name=\"low\" /coarse/nodes=700 /controller/gp=0.9 /controller/type=\"pid\"");
  try {
    LoadSweep(path, {"coarse/nodes=7"});
    ADD_FAILURE() << "a bad --set was accepted";
  } catch (const io::ScenarioError& e) {
    EXPECT_THAT(e.what(), HasSubstr("--set coarse/nodes=7: expected /json/pointer=value"));
  }
  try {
    LoadSweep(path, {"/coarse/nodes=many"});
    ADD_FAILURE() << "a bad --set value was accepted";
  } catch (const io::ScenarioError& e) {
    EXPECT_THAT(e.what(), HasSubstr(path + ": --set /coarse/nodes=many: /coarse/nodes: expected an integer, got string "
                                           "\"many\" [all 2 runs]"));
  }
}

TEST(SweepSpec, BlockValuesNestedAxesVariantsAndExplicitRuns) {
  const std::string path = Write("blocks", R"({
    "base": "base.json",
    "set": {"/loop/duration_s": 2, "/task/feature_xy_mm": [0, 0]},
    "axes": [
      {"name": "case", "values": [
        {"label": "A", "set": {"/task/feature_xy_mm": [10, 0], "/task/initial_error_mm": [5, 0, 0]},
         "axes": [{"name": "manip", "path": "/task/manipulated_xy_mm", "values": [[40, 0], [36, 15]], "labels": ["m1", "m2"]}]},
        {"label": "B w/ space", "set": {"/task/initial_error_mm": [9, 0, 0]}}
      ]}
    ],
    "variants": [{"name": "v1"}, {"name": "slow", "set": {"/controller/gp": 0.1}}],
    "runs": [{"name": "extra", "set": {"/controller/type": "pid"}, "labels": {"case": "X"}}]
  })");
  const Sweep s = LoadSweep(path);
  std::vector<std::string> ids;
  for (const auto& r : s.runs) ids.push_back(r.run_id);
  // B has no manip axis; an id keeps [A-Za-z0-9.+-] of each label
  EXPECT_THAT(ids, ElementsAre("A_m1_v1", "A_m1_slow", "A_m2_v1", "A_m2_slow", "B-w--space_v1", "B-w--space_slow", "extra"));
  EXPECT_THAT(s.label_names, ElementsAre("case", "manip", "variant", "run"));
  // the sweep's "set" is a default: an axis setting the same key replaces it
  EXPECT_EQ(Overrides(s.runs[3]),
            "/name=\"A_m2_slow\" /loop/duration_s=2 /task/feature_xy_mm=[10,0] /task/initial_error_mm=[5,0,0] "
            "/task/manipulated_xy_mm=[36,15] /controller/gp=0.1");
  EXPECT_EQ(Overrides(s.runs[4]), "/name=\"B-w--space_v1\" /loop/duration_s=2 /task/feature_xy_mm=[0,0] /task/initial_error_mm=[9,0,0]");
  EXPECT_EQ(Label(s.runs[4], "manip"), "");
  EXPECT_EQ(Label(s.runs[6], "case"), "X");
  EXPECT_EQ(Label(s.runs[6], "run"), "extra");
  // run.json
  const auto j = RunJson(s.runs[2]);
  EXPECT_EQ(j["run_id"], "A_m2_v1");
  EXPECT_EQ(j["labels"].dump(), R"({"case":"A","manip":"m2","variant":"v1"})");
  EXPECT_EQ(j["overrides"]["/task/manipulated_xy_mm"].dump(), "[36,15]");
  EXPECT_EQ(j["seed"], 1);
  // sweep.json reads back the same runs
  const Sweep back = SweepFromJson(nlohmann::ordered_json::parse(SweepJson(s).dump()));
  ASSERT_EQ(back.runs.size(), s.runs.size());
  for (size_t i = 0; i < s.runs.size(); ++i) {
    EXPECT_EQ(back.runs[i].run_id, s.runs[i].run_id);
    EXPECT_EQ(Overrides(back.runs[i]), Overrides(s.runs[i]));
    EXPECT_EQ(back.runs[i].labels, s.runs[i].labels);
    EXPECT_EQ(back.runs[i].config_sha256, s.runs[i].config_sha256);
  }
}

TEST(SweepSpec, StructureErrorsNameTheFileAndPointerAllAtOnce) {
  const std::string path = Write("structure", R"({
    "base": "base.json",
    "axis": [],
    "axes": [
      {"name": "seed", "path": "/seed", "values": [1]},
      {"name": "c", "path": "controller/type", "values": ["pa"], "lables": ["x"]},
      {"name": "d", "values": [{"label": "x", "set": {"/a": 1}}, {"label": "x", "sett": {}}, 3]},
      {"name": "e", "path": "/controller/gp", "values": [], "labels": ["a"]}
    ],
    "seeds": [1, 1, -2, "3"]
  })");
  const std::string text = ErrorsOf(path);
  EXPECT_THAT(text, HasSubstr(path + ": /axis: unknown key (expected one of \"name\""));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/0/name: \"seed\" is reserved"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/1/path: expected a scenario JSON pointer such as \"/controller/type\", got \"controller/type\""));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/1/lables: unknown key"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/2/values/1/label: label \"x\" appears twice in this axis"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/2/values/1/sett: unknown key"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/2/values/2: expected a value {\"label\""));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/3/values: expected a non-empty array, got array []"));
  EXPECT_THAT(text, HasSubstr(path + ": /seeds/1: seed 1 appears twice"));
  EXPECT_THAT(text, HasSubstr(path + ": /seeds/2: expected an integer in [0, 2147483647], got number -2"));
  EXPECT_THAT(text, HasSubstr(path + ": /seeds/3: expected an integer in [0, 2147483647], got string \"3\""));
}

TEST(SweepSpec, EveryRunIsValidatedAndErrorsPointWhereTheSweepSetTheKey) {
  const std::string path = Write("runs", R"({
    "base": "base.json",
    "axes": [
      {"name": "controller", "values": [
        {"label": "pa", "set": {"/controller/type": "pa", "/controller/gp": -1}},
        {"label": "pid", "set": {"/controller/type": "pid", "/controler/gi": 0.1}}]},
      {"name": "n", "path": "/coarse/nodes", "values": [600, "many"]}
    ]
  })");
  const std::string text = ErrorsOf(path);
  EXPECT_THAT(text, HasSubstr(path + ": /axes/0/values/0/set: /controller/gp: expected a value in [0, 100] 1/s, got -1 "
                                     "[runs pa_600, pa_many]"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/0/values/1/set: /controler/gi: (scenario key /controler) unknown key"));
  EXPECT_THAT(text, HasSubstr(path + ": /axes/1/values/1: /coarse/nodes: expected an integer, got string \"many\" "
                                     "[runs pa_many, pid_many]"));
}

TEST(SweepSpec, BaseErrorsConflictsAndDuplicateIds) {
  EXPECT_THAT(ErrorsOf(Write("nobase", R"({"seeds": [1]})")), HasSubstr("sweep.json: /base: required key missing"));
  const std::string missing = Write("missingbase", R"({"base": "nope.json"})");
  EXPECT_THAT(ErrorsOf(missing), HasSubstr("sweep.json: /base: "));
  EXPECT_THAT(ErrorsOf(missing), HasSubstr("nope.json: cannot open: No such file"));
  // an error of the base scenario itself concerns every run
  const std::string bad_base = ErrorsOf(Write("badbase", R"({"base": "base.json", "seeds": [1, 2]})", R"({"task": {}})"));
  EXPECT_THAT(bad_base, HasSubstr("sweep.json: /base: "));
  EXPECT_THAT(bad_base, HasSubstr("sweep_spec_badbase/base.json: /task/initial_error_mm: required key missing (expected "
                                  "an array of 3 numbers [mm]) [all 2 runs]"));
  const std::string conflict = Write("conflict", R"({
    "base": "base.json",
    "axes": [{"name": "a", "path": "/task", "values": [{"initial_error_mm": [1, 1, 1]}], "labels": ["x"]},
             {"name": "b", "path": "/task/initial_error_mm", "values": [[2, 2, 2]], "labels": ["y"]},
             {"name": "c", "path": "/seed", "values": [5]}],
    "seeds": [1]
  })");
  const std::string text = ErrorsOf(conflict);
  EXPECT_THAT(text, HasSubstr("sweep.json: /axes/1/values/0: /task/initial_error_mm: also set by /axes/0/values/0 (/task)"));
  EXPECT_THAT(text, HasSubstr("sweep.json: /seeds/0: /seed: also set by /axes/2/values/0"));
  const std::string dup = Write("dup", R"({"base": "base.json",
    "axes": [{"name": "a", "path": "/controller/gp", "values": [0.5, 0.6], "labels": ["a b", "a-b"]}]})");
  EXPECT_THAT(ErrorsOf(dup), HasSubstr("sweep.json: two runs get the id \"a-b\" (runs 1 and 2)"));
}

// The paper's sweeps express the same cases as the single-case scenario files.
nlohmann::json Resolved(const nlohmann::json& doc) {
  json resolved;
  ParseScenario(doc, "x", &resolved);
  resolved.erase("name");
  resolved.erase("description");
  return resolved;
}

nlohmann::json RunScenario(const Sweep& s, const std::string& run_id) {
  json doc = io::LoadJsonWithBase(s.base);
  for (const SweepRun& r : s.runs)
    if (r.run_id == run_id)
      for (const SweepSet& set : r.sets) doc[json::json_pointer(set.pointer)] = set.value;
  return Resolved(doc);
}

TEST(SweepSpec, PlanKeyReachesTheResolvedSweepAndIsChecked) {
  const std::string path = Write("plan", R"({"base": "base.json", "plan": true,
    "axes": [{"name": "controller", "path": "/controller/type", "values": ["pa", "pid"]}]})");
  const Sweep s = LoadSweep(path);
  EXPECT_TRUE(s.plan);
  const nlohmann::ordered_json j = SweepJson(s);
  EXPECT_EQ(j["plan"], true);
  EXPECT_TRUE(SweepFromJson(j).plan);  // the Slurm tasks read it back
  // without the key: false, and sweep.json as before (no "plan")
  const Sweep plain = LoadSweep(Write("noplan", R"({"base": "base.json", "runs": [{"name": "a"}]})"));
  EXPECT_FALSE(plain.plan);
  EXPECT_FALSE(SweepJson(plain).contains("plan"));
  EXPECT_FALSE(SweepFromJson(SweepJson(plain)).plan);
  EXPECT_THAT(ErrorsOf(Write("badplan", R"({"base": "base.json", "plan": 1, "runs": [{"name": "a"}]})")),
              HasSubstr("sweep.json: /plan: expected true or false (every run with `softservo run --plan`), got number 1"));
}

TEST(SweepSpec, RunIdsAreSanitisedLabelsAndRunWhenThereAreNone) {
  // no axes, variants, runs or seeds: one run, id "run", named so
  const Sweep one = LoadSweep(Write("single", R"({"base": "base.json", "set": {"/controller/gp": 0.5}})"));
  ASSERT_EQ(one.runs.size(), 1u);
  EXPECT_EQ(one.runs[0].run_id, "run");
  EXPECT_EQ(Overrides(one.runs[0]), "/name=\"run\" /controller/gp=0.5");
  EXPECT_TRUE(one.label_names.empty());
  // [A-Za-z0-9.+-] kept, anything else (the '_' separator too) -> '-', never a leading '.';
  // an explicit run's id is its name alone (its labels do not enter it), then the seed
  const Sweep s = LoadSweep(Write("sanitise", R"({
    "base": "base.json",
    "axes": [{"name": "gain", "path": "/controller/gp", "values": [0.5, 1, 2], "labels": ["a b_c", ".hidden", "1e+0.5"]}],
    "runs": [{"name": "x/y", "labels": {"gain": "other"}, "set": {"/controller/gp": 3}}],
    "seeds": [3]
  })"));
  std::vector<std::string> ids;
  for (const auto& r : s.runs) ids.push_back(r.run_id);
  EXPECT_THAT(ids, ElementsAre("a-b-c_s3", "-hidden_s3", "1e+0.5_s3", "x-y_s3"));
  EXPECT_EQ(Overrides(s.runs[3]), "/name=\"x-y_s3\" /controller/gp=3 /seed=3");
}

TEST(PaperSweeps, Table1AndFig7MatchTheSingleCaseScenarioFiles) {
  const std::string dir = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/";
  const Sweep t1 = LoadSweep(dir + "table1.json");
  EXPECT_EQ(t1.runs.size(), 4u * 3 * 3 * 3);
  EXPECT_THAT(t1.label_names, ElementsAre("case", "manip", "controller"));
  for (const std::string c : {"S-N", "S-F", "L-N", "L-F"})
    for (const std::string ctrl : {"pa", "pid", "jacobian"})
      EXPECT_EQ(RunScenario(t1, c + "_m1_" + ctrl + "_s1"), Resolved(io::LoadJsonWithBase(dir + c + "-" + ctrl + ".json")))
          << c << " " << ctrl;
  // Fig. 7 over 3 seeds, through the oracle and the camera: each seed-1 run is its
  // single-case file (with /sensing = camera for the camera's), each other seed the same
  // but its /seed
  const Sweep f7 = LoadSweep(dir + "fig7.json");
  const Sweep f7c = LoadSweep(dir + "fig7-camera.json");
  ASSERT_EQ(f7.runs.size(), 15u);
  ASSERT_EQ(f7c.runs.size(), 15u);
  for (size_t i = 0; i < f7.runs.size(); ++i) {
    const SweepRun& r = f7.runs[i];
    EXPECT_EQ(Label(r, "case"), "L-F");
    json single = io::LoadJsonWithBase(dir + "fig7-" + Label(r, "config") + ".json");
    single["seed"] = r.seed;
    EXPECT_EQ(RunScenario(f7, r.run_id), Resolved(single)) << r.run_id;
    ASSERT_EQ(f7c.runs[i].run_id, r.run_id);
    single["sensing"] = "camera";
    EXPECT_EQ(RunScenario(f7c, r.run_id), Resolved(single)) << r.run_id;
  }
}

TEST(SweepDocs, EveryKeyIsDocumented) {
  std::ifstream in(std::string(SOFTSERVO_SOURCE_DIR) + "/docs/sweep.md");
  ASSERT_TRUE(in) << "docs/sweep.md missing";
  std::stringstream text;
  text << in.rdbuf();
  for (const std::string& key : SweepKeys()) EXPECT_THAT(text.str(), HasSubstr("`" + key + "`")) << key;
}

}  // namespace
}  // namespace softservo

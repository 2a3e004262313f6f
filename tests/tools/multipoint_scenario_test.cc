// /task/features and /task/manipulated (docs/multipoint.md#wiring, docs/scenario.md): what
// one entry each means (today's scenario), what several mean, and every bad entry and every
// refusal named with its key, what was expected and what came.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim/experiment.h"
#include "io/json_reader.h"
#include "scenario/scenario_file.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;

json Base() {
  return {{"task", {{"feature_xy_mm", {-20, 0}}, {"manipulated_xy_mm", {55, 0}}, {"initial_error_mm", {10, 0, 0}}}}};
}

std::string ErrorsOf(const json& doc) {
  try {
    ParseScenario(doc, "mp.json", nullptr);
  } catch (const io::ScenarioError& e) {
    return e.what();
  }
  return "";
}

TEST(MultipointScenario, AbsentKeysLeaveTheResolvedScenarioAsItWas) {
  json resolved;
  const Scenario s = ParseScenario(Base(), "mp.json", &resolved);
  EXPECT_FALSE(resolved.contains(json::json_pointer("/task/features")));
  EXPECT_FALSE(resolved.contains(json::json_pointer("/task/manipulated")));
  EXPECT_EQ(s.num_features(), 1);
  EXPECT_EQ(s.num_tools(), 1);
  EXPECT_TRUE(s.loop.more_force_limits.empty());
  EXPECT_EQ(s.loop.tool_v_max.size(), 0);
}

TEST(MultipointScenario, OneEntryEachIsTodaysScenario) {
  json doc = Base();
  doc["task"]["features"] = json::array({json::object()});
  doc["task"]["manipulated"] = json::array({json::object()});
  json with, without;
  const Scenario a = ParseScenario(doc, "mp.json", &with);
  const Scenario b = ParseScenario(Base(), "mp.json", &without);
  EXPECT_EQ(a.num_features(), 1);
  EXPECT_EQ(a.num_tools(), 1);
  EXPECT_EQ(a.feature_xy, b.feature_xy);
  EXPECT_EQ(a.manipulated_xy, b.manipulated_xy);
  EXPECT_EQ(a.initial_error, b.initial_error);
  EXPECT_EQ(a.robot.v_max, b.robot.v_max);
  EXPECT_EQ(a.loop.force_limit, b.loop.force_limit);
  // the arrays resolved with every field, the rest the same
  EXPECT_EQ(with["task"]["features"][0]["xy_mm"], json({-20.0, 0.0}));
  EXPECT_EQ(with["task"]["features"][0]["weight"], 1.0);
  EXPECT_EQ(with["task"]["manipulated"][0]["v_max_mm_per_s"], 50.0);
  with["task"].erase("features");
  with["task"].erase("manipulated");
  EXPECT_EQ(with, without);
}

TEST(MultipointScenario, FirstEntriesReplacePointOneAndToolOne) {
  json doc = Base();
  doc["task"]["features"] = {{{"xy_mm", {-10, 5}}, {"desired_mm", {-10, 5, 50}}, {"weight", 3}},
                             {{"xy_mm", {20, 0}}, {"initial_error_mm", {0, 0, 2}}, {"weight", 1.5}}};
  doc["task"]["manipulated"] = {{{"xy_mm", {50, 0}}, {"v_max_mm_per_s", 20}, {"force_limit_n", 10}},
                                {{"xy_mm", {40, 30}}, {"a_max_mm_per_s2", 500}}};
  const Scenario s = ParseScenario(doc, "mp.json", nullptr);
  ASSERT_EQ(s.num_features(), 2);
  ASSERT_EQ(s.num_tools(), 2);
  EXPECT_EQ(s.feature_xy, Eigen::Vector2d(-0.010, 0.005));
  ASSERT_TRUE(s.desired.has_value());
  EXPECT_EQ(s.feature_weight, 3);
  EXPECT_EQ(s.more_features[0].weight, 1.5);
  EXPECT_EQ(s.more_features[0].initial_error, Eigen::Vector3d(0, 0, 0.002));
  EXPECT_EQ(s.manipulated_xy, Eigen::Vector2d(0.050, 0));
  EXPECT_DOUBLE_EQ(s.robot.v_max, 0.020);
  EXPECT_EQ(s.loop.force_limit, 10);
  // tool 2: its own a_max, the /robot and /loop values for the rest
  EXPECT_DOUBLE_EQ(s.more_tools[0].limits.a_max, 0.5);
  EXPECT_DOUBLE_EQ(s.more_tools[0].limits.v_max, 0.050);
  EXPECT_EQ(s.more_tools[0].force_limit, 40);
  ASSERT_EQ(s.loop.more_force_limits.size(), 1u);
  EXPECT_EQ(s.loop.more_force_limits[0], 40);
  // the stacked law's per-tool speed: the lower of the law's (50 mm/s) and the tool's
  ASSERT_EQ(s.loop.tool_v_max.size(), 2);
  EXPECT_DOUBLE_EQ(s.loop.tool_v_max[0], 0.020);
  EXPECT_DOUBLE_EQ(s.loop.tool_v_max[1], 0.050);
  // the coarse task carries them (weights in point order)
  const CoarseTaskSpec t = ScenarioTask(s);
  ASSERT_EQ(t.more_feature_points.size(), 1u);
  ASSERT_EQ(t.more_manipulated_points.size(), 1u);
  ASSERT_EQ(t.feature_weights.size(), 2);
  EXPECT_EQ(t.feature_weights[0], 3);
  EXPECT_EQ(t.feature_weights[1], 1.5);
}

TEST(MultipointScenario, TheCameraDownFrameAppliesToEveryPoint) {
  json doc = Base();
  doc["task"]["error_frame"] = "camera-down";
  doc["task"]["features"] = {json::object(), {{"xy_mm", {20, 0}}, {"initial_error_mm", {1, 2, 3}}}};
  json resolved;
  const Scenario s = ParseScenario(doc, "mp.json", &resolved);
  EXPECT_EQ(s.more_features[0].initial_error, Eigen::Vector3d(0.001, -0.002, -0.003));
  EXPECT_EQ(resolved["task"]["features"][1]["initial_error_mm"], json({1.0, 2.0, 3.0}));  // as the file says
}

TEST(MultipointScenario, BadEntriesAreNamedWithTheirKeys) {
  json doc = Base();
  doc["task"]["features"] = {{{"weigth", 2}},
                             {{"initial_error_mm", {1, 0, 0}}, {"desired_mm", {0, 0, 50}}},
                             {{"xy_mm", {20, 0}}},
                             {{"xy_mm", {20, 0}}, {"initial_error_mm", {0, 0, 0}}, {"weight", 0}},
                             {{"xy_mm", {500, 0}}, {"initial_error_mm", {0, 0, 0}}},
                             7};
  doc["task"]["manipulated"] = {json::object(), {{"v_max_mm_per_s", -1}}};
  const std::string text = ErrorsOf(doc);
  EXPECT_THAT(text, HasSubstr("mp.json: /task/features/0/weigth: unknown key (expected one of {\"xy_mm\", "
                              "\"initial_error_mm\", \"desired_mm\", \"weight\"})"));
  EXPECT_THAT(text, HasSubstr("mp.json: /task/features/5: expected an object"));
  EXPECT_THAT(text, HasSubstr("got 7"));
  EXPECT_THAT(text, HasSubstr("mp.json: /task/manipulated/1/xy_mm: required key missing"));
  EXPECT_THAT(text, HasSubstr("mp.json: /task/manipulated/1/v_max_mm_per_s: expected a value in [0, 10000] mm/s, got -1"));
  // the features' own errors, once the array is objects
  doc["task"]["features"].erase(5);
  doc["task"]["features"][0].erase("weigth");
  const std::string entries = ErrorsOf(doc);
  EXPECT_THAT(entries, HasSubstr("/task/features/1: expected one of \"initial_error_mm\" and \"desired_mm\", got both"));
  EXPECT_THAT(entries, HasSubstr("/task/features/1/xy_mm: required key missing"));
  EXPECT_THAT(entries, HasSubstr("/task/features/2: expected one of \"initial_error_mm\""));
  EXPECT_THAT(entries, HasSubstr("got neither"));
  EXPECT_THAT(entries, HasSubstr("/task/features/3/weight: expected a weight > 0, got 0"));
}

TEST(MultipointScenario, PointsOffTheObjectTooManyAndToolsOnTopOfEachOther) {
  json doc = Base();
  doc["task"]["features"] = {json::object(), {{"xy_mm", {500, 0}}, {"initial_error_mm", {0, 0, 0}}}};
  doc["task"]["manipulated"] = {json::object(), {{"xy_mm", {55, 0}}}, {{"xy_mm", {-20, 0}}}};
  const std::string text = ErrorsOf(doc);
  EXPECT_THAT(text, HasSubstr("/task/manipulated/1/xy_mm: expected a tool at least 1 mm from tool 1"));
  EXPECT_THAT(text, HasSubstr("/task/manipulated/2/xy_mm: expected a tool at least 1 mm from feature point 1"));
  json many = Base();
  many["task"]["manipulated"] = json::array();
  for (int k = 0; k < 9; ++k) many["task"]["manipulated"].push_back({{"xy_mm", {10 + 5 * k, 0}}});
  EXPECT_THAT(ErrorsOf(many), HasSubstr("/task/manipulated: expected an array of 1 to 8 objects"));
  json off = Base();
  off["task"]["features"] = {json::object(), {{"xy_mm", {500, 0}}, {"initial_error_mm", {0, 0, 0}}}};
  EXPECT_THAT(ErrorsOf(off), HasSubstr("/task/features/1/xy_mm: expected a point on the object's top"));
}

TEST(MultipointScenario, OneToolOnePointControllersAndSensingAreRefusedNamingTheKey) {
  json doc = Base();
  doc["task"]["features"] = {json::object(), {{"xy_mm", {20, 0}}, {"initial_error_mm", {0, 0, 0}}}};
  for (const char* type : {"pid", "jacobian", "static"}) {
    json d = doc;
    d["controller"]["type"] = type;
    EXPECT_THAT(ErrorsOf(d), HasSubstr(std::string("/controller/type: \"") + type + "\" drives one tool from one "
                                       "feature point; with 2 feature point(s) (/task/features) and 1 tool(s) "
                                       "(/task/manipulated) expected \"pa\""));
  }
  json cam = doc;
  cam["sensing"] = "camera";
  EXPECT_THAT(ErrorsOf(cam), HasSubstr("/sensing: the camera tracks one marker; with 2 feature point(s)"));
  json sel = doc;
  sel["controller"]["saturation"] = "selective";
  EXPECT_THAT(ErrorsOf(sel), HasSubstr("/controller/saturation: the selective saturation is not generalised"));
  json implicit = Base();
  implicit["task"]["manipulated"] = {json::object(), {{"xy_mm", {40, 30}}}};
  implicit["truth"]["integrator"] = "implicit";
  EXPECT_THAT(ErrorsOf(implicit), HasSubstr("/truth/integrator: the implicit truth moves one tool"));
  // one point and one tool: every controller as before
  json pid = Base();
  pid["controller"]["type"] = "pid";
  EXPECT_EQ(ErrorsOf(pid), "");
}

TEST(MultipointScenario, ReachTargetsNeedNoErrorOfTheirOwn) {
  json doc = Base();
  doc["task"]["features"] = {json::object(), {{"xy_mm", {20, 0}}}};
  doc["task"]["manipulated"] = {{{"reach_mm", {-10, 5, 0}}}};
  json resolved;
  const Scenario s = ParseScenario(doc, "mp.json", &resolved);
  ASSERT_EQ(s.reach.cols(), 1);
  EXPECT_EQ(Eigen::Vector3d(s.reach.col(0)), Eigen::Vector3d(-0.010, 0.005, 0));
  EXPECT_EQ(resolved["task"]["manipulated"][0]["reach_mm"], json({-10.0, 5.0, 0.0}));
  doc["task"]["manipulated"][0]["reach_mm"] = {200, 0, 0};
  EXPECT_THAT(ErrorsOf(doc), HasSubstr("/task/manipulated/0/reach_mm/0: expected a value in [-100, 100] mm, got 200"));
}

}  // namespace
}  // namespace softservo

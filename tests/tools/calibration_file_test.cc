// calib.json is merged, never overwritten (io/calibration_file.h): a step writes its
// own entries and keeps every other one bit for bit; a file that is not a calibration is
// left alone.
#include "io/calibration_file.h"
#include "io/eigen_json.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace softservo::io {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

Eigen::Isometry3d Pose(double angle, const Eigen::Vector3d& axis, const Eigen::Vector3d& t) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  X.translation() = t;
  return X;
}

nlohmann::json Read(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return nlohmann::json::parse(text.str());
}

std::string Dir(const std::string& name) {
  const fs::path dir = fs::absolute(fs::path(::testing::TempDir()) / name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

TEST(CalibrationFile, TheHandEyeStepKeepsTheTableAndTheTip) {
  const std::string path = Dir("calibration_merge") + "/calib.json";
  // a file as the lab has it: an old hand-eye result, X_b_table and X_e_tip (irrational
  // entries: every bit must survive), and a key of the lab's own
  nlohmann::json old = CalibrationDocument(Pose(0.3, {1, 2, 3}, {0.1, -0.2, 0.6}));
  old["residual_translation_mm"] = 9.0;
  old["simulated"] = {{"seed", 3}};
  old["X_b_table"] = PoseRows(Pose(0.1, {0, 0, 1}, {0.41234567890123456, -0.1 / 3, 0.02 / 7}));
  old["X_e_tip"] = PoseRows(Pose(0.0, {0, 0, 1}, {0.001 / 3, 0.0, 0.1016 + 0.25 / 7}));
  old["lab_note"] = "stick B";
  std::ofstream(path) << old.dump(2);
  const nlohmann::json before = Read(path);
  // the hand-eye step again: new X_bc and residuals, no "simulated" this time
  nlohmann::json entries = CalibrationDocument(Pose(0.2, {0, 1, 0}, {0.0, -0.3, 0.5}));
  entries["residual_translation_mm"] = 0.5;
  MergeCalibrationFile(path, entries, kEyeToHandEntries);
  const nlohmann::json after = Read(path);
  EXPECT_EQ(after["X_b_table"], before["X_b_table"]);  // json equality: the doubles exactly
  EXPECT_EQ(after["X_e_tip"], before["X_e_tip"]);
  EXPECT_EQ(after["lab_note"], "stick B");
  EXPECT_EQ(after["X_bc"], entries["X_bc"]);
  EXPECT_EQ(after["residual_translation_mm"], 0.5);
  EXPECT_FALSE(after.contains("simulated")) << "a stale entry of the step's last run survived";
  // ... and the reader sees the same poses, bit for bit
  const Calibration c = ReadCalibrationFile(path);
  ASSERT_TRUE(c.X_b_table && c.X_e_tip);
  EXPECT_EQ(PoseRows(*c.X_b_table), PoseRows(ReadPose(before, path, "/X_b_table")));
  EXPECT_EQ(PoseRows(*c.X_e_tip), PoseRows(ReadPose(before, path, "/X_e_tip")));
}

TEST(CalibrationFile, EachStepWritesOnlyItsOwnEntries) {
  const std::string path = Dir("calibration_steps") + "/calib.json";
  MergeCalibrationFile(path, {{"X_e_tip", PoseRows(Pose(0, {0, 0, 1}, {0, 0, 0.35}))}, {"pivot", {{"poses", 8}}}},
                       kPivotEntries);
  MergeCalibrationFile(path, {{"X_b_table", PoseRows(Pose(0.2, {0, 0, 1}, {0.5, 0, 0}))}}, kTablePointsEntries);
  MergeCalibrationFile(path, CalibrationDocument(Pose(0, {0, 0, 1}, {0, -0.25, 0.45})), kEyeToHandEntries);
  const nlohmann::json doc = Read(path);
  EXPECT_EQ(doc["format"], "softservo-calibration");
  EXPECT_EQ(doc["version"], 1);
  EXPECT_EQ(doc["pivot"]["poses"], 8);
  EXPECT_TRUE(doc.contains("X_e_tip") && doc.contains("X_b_table") && doc.contains("X_bc"));
  // the pivot again: its own entries replaced, the others kept
  MergeCalibrationFile(path, {{"X_e_tip", PoseRows(Pose(0, {0, 0, 1}, {0, 0, 0.30}))}}, kPivotEntries);
  const nlohmann::json again = Read(path);
  EXPECT_FALSE(again.contains("pivot"));
  EXPECT_EQ(again["X_b_table"], doc["X_b_table"]);
  EXPECT_EQ(again["X_bc"], doc["X_bc"]);
}

TEST(CalibrationFile, NotACalibrationIsLeftAlone) {
  const std::string dir = Dir("calibration_refused");
  const std::string text = R"({"format": "softservo-scenario"})";
  std::ofstream(dir + "/other.json") << text;
  std::ofstream(dir + "/broken.json") << "{\"X_bc\": ";
  for (const char* name : {"other.json", "broken.json"}) {
    const std::string path = dir + "/" + name;
    std::stringstream before;
    before << std::ifstream(path).rdbuf();
    try {
      MergeCalibrationFile(path, CalibrationDocument(Eigen::Isometry3d::Identity()), kEyeToHandEntries);
      ADD_FAILURE() << name << " was merged into";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(path + ": "));
      EXPECT_THAT(e.what(), HasSubstr("nothing written"));
    }
    std::stringstream after;
    after << std::ifstream(path).rdbuf();
    EXPECT_EQ(after.str(), before.str());
  }
}

}  // namespace
}  // namespace softservo::io

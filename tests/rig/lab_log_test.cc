// The lab log (rig/lab_log.h): lines that read back as JSON with every number as it was
// (17 digits; non-finite as null), text escaped; lines appended whole, from several
// threads at once, none torn; a file that cannot be created named in the error; and
// RigBackend's on_stop hook (its ArmGuard's, rig/arm_guard.h) called for every stop
// latched (the force cutoff from the loop, then a signal's StopNow from another thread),
// after the arm's Stop, the first marked first.
#include "rig/lab_log.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "rig/rig_backend.h"
#include "tests/rig/fake_rig.h"

namespace softservo::rig {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> Lines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::string TempPath(const std::string& name) {
  return (fs::temp_directory_path() / ("softservo_lab_log_" + std::to_string(::getpid()) + "_" + name)).string();
}

TEST(JsonLine, ReadsBackAsJsonWithExactNumbersNullsAndEscapedText) {
  const double third = 1.0 / 3.0;
  const Eigen::Vector3d v(0.1, -2.5e-7, 123456.789);
  const std::string text = "a \"quoted\" \\ back\nslash\t\x01";
  const std::string line = JsonLine("frame")
                               .Number("third", third)
                               .Number("nan", std::numeric_limits<double>::quiet_NaN())
                               .Number("inf", std::numeric_limits<double>::infinity())
                               .Integer("n", -42)
                               .Bool("ok", true)
                               .Text("why", text)
                               .Vector("v_mm", v, 1e3)
                               .Null("none")
                               .Finish();
  ASSERT_EQ(line.back(), '\n');
  EXPECT_EQ(line.find('\n'), line.size() - 1) << "one line: " << line;
  const nlohmann::json j = nlohmann::json::parse(line);
  EXPECT_EQ(j["event"], "frame");
  EXPECT_EQ(j["third"].get<double>(), third);  // bit for bit
  EXPECT_TRUE(j["nan"].is_null());
  EXPECT_TRUE(j["inf"].is_null());
  EXPECT_EQ(j["n"].get<int>(), -42);
  EXPECT_EQ(j["ok"].get<bool>(), true);
  EXPECT_EQ(j["why"].get<std::string>(), text);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(j["v_mm"][i].get<double>(), 1e3 * v[i]);
  EXPECT_TRUE(j["none"].is_null());
}

TEST(LabLog, LinesFromManyThreadsAreAppendedWholeAndCounted) {
  const std::string path = TempPath("threads.jsonl");
  {
    LabLog log(path);
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t)
      threads.emplace_back([&log, t] {
        for (int k = 0; k < 500; ++k)
          log.Write(JsonLine("frame").Integer("thread", t).Integer("k", k).Text("pad", std::string(200, 'x')).Finish());
      });
    for (std::thread& t : threads) t.join();
    log.WriteSynced(JsonLine("end").Finish());
    EXPECT_EQ(log.lines(), 2001);
    EXPECT_EQ(log.failed_writes(), 0);
    // written as they go: readable before the log is closed
    EXPECT_EQ(Lines(path).size(), 2001u);
  }
  const std::vector<std::string> lines = Lines(path);
  ASSERT_EQ(lines.size(), 2001u);
  std::vector<int> next(4, 0);
  for (size_t i = 0; i + 1 < lines.size(); ++i) {
    const nlohmann::json j = nlohmann::json::parse(lines[i]);  // (throws on a torn line)
    const int t = j["thread"].get<int>();
    EXPECT_EQ(j["k"].get<int>(), next[t]++) << "thread " << t << "'s lines in order";
  }
  EXPECT_EQ(nlohmann::json::parse(lines.back())["event"], "end");
  // a second log on the same path starts it anew
  { LabLog again(path); }
  EXPECT_TRUE(Lines(path).empty());
  fs::remove(path);
}

TEST(LabLog, AFileThatCannotBeCreatedIsNamed) {
  try {
    LabLog log("/nonexistent-folder/lab_log.jsonl");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-folder/lab_log.jsonl"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos) << e.what();
  }
}

TEST(UtcText, IsoUtcWithMicroseconds) {
  EXPECT_EQ(UtcText(0.0), "1970-01-01T00:00:00.000000Z");
  EXPECT_EQ(UtcText(1798165980.25), "2026-12-25T02:33:00.250000Z");
}

TEST(RigBackend, EveryStopIsHandedToOnStopAfterTheArmStopped) {
  testing::ExactArm arm;
  testing::BlankFrames frames;
  testing::ScriptedForce force;
  CameraSensing sensing{CameraIntrinsics{}, Eigen::Isometry3d::Identity(), PerceptionConfig{}};
  SafetyLimits limits;
  limits.tool.v_max = 0.05;
  limits.tool.a_max = 10;
  limits.box_min = Eigen::Vector3d::Constant(-0.1);
  limits.box_max = Eigen::Vector3d::Constant(0.1);
  limits.force_cutoff_n = 5;
  arm.real_time = false;  // (the box predicted over one frame; the watchdog waits its 10 s floor: no stop of its own)
  force.reading.valid = true;
  force.reading.count = 1;
  const std::string path = TempPath("stops.jsonl");
  LabLog log(path);
  std::vector<bool> arm_stopped_when_logged;
  RigHooks hooks;
  hooks.on_stop = [&](const SafetyStop& s, bool first) {
    arm_stopped_when_logged.push_back(arm.stopped);
    log.Write(JsonLine("stop").Text("kind", SafetyStopName(s.kind)).Text("reason", s.reason).Bool("first", first).Finish());
  };
  {
    RigBackend b({&arm, &frames, &force, &sensing}, limits, 0.01, hooks);
    b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
    force.reading.force_n = {0, 0, 9};  // past the 5 N cutoff
    b.Act(Eigen::Vector3d(0.01, 0, 0), 0.01);
    std::thread signal_hook([&b] { b.StopNow({SafetyStopKind::kSignal, "stopped by SIGTERM"}); });
    signal_hook.join();
    EXPECT_EQ(b.stop().kind, SafetyStopKind::kForceCutoff) << "the first stop is the run's";
  }
  const std::vector<std::string> lines = Lines(path);
  ASSERT_EQ(lines.size(), 2u);
  const nlohmann::json first = nlohmann::json::parse(lines[0]), second = nlohmann::json::parse(lines[1]);
  EXPECT_EQ(first["kind"], "force_cutoff");
  EXPECT_EQ(first["first"], true);
  EXPECT_EQ(second["first"], false);
  EXPECT_NE(first["reason"].get<std::string>().find("9.0"), std::string::npos) << first["reason"];
  EXPECT_EQ(second["kind"], "signal");
  EXPECT_EQ(second["reason"], "stopped by SIGTERM");
  EXPECT_EQ(arm_stopped_when_logged, std::vector<bool>({true, true}));
  fs::remove(path);
}

}  // namespace
}  // namespace softservo::rig

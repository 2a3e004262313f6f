// The device registry (tools/devices.h): each table's names and whether each is real
// hardware; an unknown name, an ill-formed argument and a folder without a session
// refused with the registered choices; the tests' fault seam confined to the simulated
// arms (a real arm refused while $SOFTSERVO_TEST_RIG_FAULT is set, before its driver is
// looked for; a simulated one wrapped by it), and the tests' jog to the simulated arms
// made to read poses only; the RealSense's options read and checked by its entry alone.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>

#include "tools/devices.h"
#include "tools/test_seams.h"

namespace softservo::devices {
namespace {

using ::testing::HasSubstr;

template <class Device>
std::string Refusal(const std::vector<Entry<Device>>& table, const std::string& flag, const std::string& value,
                    const Filter<Device>& keep = nullptr) {
  try {
    Find(table, flag, value, keep);
  } catch (const DeviceError& e) {
    return e.what();
  }
  return "";
}

template <class Device>
void ExpectUniqueNames(const std::vector<Entry<Device>>& table) {
  std::set<std::string_view> names;
  for (const Entry<Device>& e : table) EXPECT_TRUE(names.insert(e.name).second) << e.name;
}

TEST(Devices, EachTableNamesItsDevicesOnceWithWhetherTheyAreRealHardware) {
  ExpectUniqueNames(Arms());
  ExpectUniqueNames(Cameras());
  ExpectUniqueNames(Forces());
  EXPECT_FALSE(Find(Arms(), "--arm", "kinematic").real());
  EXPECT_FALSE(Find(Arms(), "--arm", "viper850-sim").real());
  EXPECT_TRUE(Find(Arms(), "--arm", "viper850").real());
  EXPECT_TRUE(Find(Cameras(), "--camera", "virtual").from(Source::kLab));
  EXPECT_TRUE(Find(Cameras(), "--camera", "realsense").real());
  EXPECT_TRUE(Find(Forces(), "--force", "virtual").from(Source::kLab));
  const Choice<ForceSource> netft = Find(Forces(), "--force", "netft:10.0.0.2:49152");
  EXPECT_TRUE(netft.real());
  EXPECT_EQ(netft.argument, "10.0.0.2:49152");
  EXPECT_TRUE(Find(Forces(), "--force", "session").from(Source::kRecorded));
}

TEST(Devices, AnUnknownNameIsRefusedWithTheRegisteredChoices) {
  EXPECT_EQ(Refusal(Arms(), "--arm", "ur5"), "--arm: expected kinematic, viper850-sim or viper850, got 'ur5'");
  EXPECT_EQ(Refusal(Forces(), "--force", "bogus"),
            "--force: expected virtual, netft:HOST[:PORT] or session, got 'bogus'");
  EXPECT_THAT(Refusal(Forces(), "--force", "netft:h:99999"),
              HasSubstr("--force: expected netft:HOST[:PORT] (PORT 1-65535), got 'netft:h:99999'"));
  // a command's own subset (calibrate: live cameras only)
  const Filter<FrameSource> live = [](const CameraEntry& e) { return e.source != Source::kRecorded; };
  EXPECT_EQ(Refusal(Cameras(), "--camera", "/tmp", live), "--camera: expected virtual or realsense, got '/tmp'");
}

TEST(Devices, ASessionIsAFolderWithSessionJson) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "softservo-devices-test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  EXPECT_EQ(Refusal(Cameras(), "--camera", dir.string()),
            "--camera: expected virtual, realsense or a recorded session's folder (with session.json), got '" +
                dir.string() + "'");
  std::ofstream(dir / "session.json") << "{}\n";
  const Choice<FrameSource> session = Find(Cameras(), "--camera", dir.string());
  EXPECT_TRUE(session.from(Source::kRecorded));
  EXPECT_EQ(session.argument, dir.string());
  std::filesystem::remove_all(dir);
}

// The seam is linked into every build; the registry is where arms are made, and it lets
// the seam wrap none but the simulated ones.
// The RealSense's options reach its entry through Parts, and only it reads them: its
// check_parts refuses what a D435 does not offer (in any build: the check needs no
// librealsense2), every other entry checks nothing.
TEST(Devices, OnlyTheRealSenseEntryReadsAndChecksItsOptions) {
  std::set<std::string> readers;
  for (const CameraEntry& e : Cameras())
    if (e.reads_realsense) readers.insert(std::string(e.name));
  EXPECT_EQ(readers, std::set<std::string>({"realsense"}));
  for (const ArmEntry& e : Arms()) EXPECT_FALSE(e.reads_realsense) << e.name;
  for (const ForceEntry& e : Forces()) EXPECT_FALSE(e.reads_realsense) << e.name;
  Parts parts;
  const Choice<FrameSource> realsense = Find(Cameras(), "--camera", "realsense");
  EXPECT_EQ(CheckParts(realsense, parts), "");
  parts.realsense.fps = 25;
  parts.realsense.rate_source = "/frame_rate_hz = 25";
  parts.realsense.preset = "remove-ir-pattern";
  const std::string why = CheckParts(realsense, parts);
  EXPECT_THAT(why, HasSubstr("realsense: /frame_rate_hz = 25: a D435 streams depth and colour at 640x480 px at 6, 15, "
                             "30, 60 Hz, got 25 Hz"));
  EXPECT_THAT(why, HasSubstr("got 'remove-ir-pattern'"));
  EXPECT_EQ(CheckParts(Find(Cameras(), "--camera", "virtual"), parts), "");
}

TEST(Devices, TheTestFaultSeamNeverReachesARealArm) {
  ::setenv("SOFTSERVO_TEST_RIG_FAULT", "driver@0", 1);
  Parts parts;
  try {
    MakeArm(Find(Arms(), "--arm", "viper850"), parts);
    ADD_FAILURE() << "a real arm was made with the fault variable set";
  } catch (const DeviceError& e) {
    EXPECT_THAT(e.what(), HasSubstr("the tests' fault injection is for the simulated arms only"));
  }
  EXPECT_THAT(TestFaultRefusal(Find(Arms(), "--arm", "viper850")), HasSubstr("$SOFTSERVO_TEST_RIG_FAULT=driver@0"));
  EXPECT_EQ(TestFaultRefusal(Find(Arms(), "--arm", "kinematic")), "");
  const Choice<Arm> kinematic = Find(Arms(), "--arm", "kinematic");
  if (kinematic.entry->built()) {  // (with ViSP's arms) the simulated arm gets the fault: its driver "fails"
    parts.mount = PlaceArm(Eigen::Vector3d(0, 0, 0.05), Eigen::Vector3d::UnitZ(), 0.25);
    std::unique_ptr<Arm> arm = MakeArm(kinematic, parts);
    EXPECT_THROW(arm->SetTipVelocity(Eigen::Vector3d(0.01, 0, 0)), ArmError);
    ::unsetenv("SOFTSERVO_TEST_RIG_FAULT");
    std::unique_ptr<Arm> plain = MakeArm(kinematic, parts);
    EXPECT_NO_THROW(plain->SetTipVelocity(Eigen::Vector3d(0.01, 0, 0)));
  }
  ::unsetenv("SOFTSERVO_TEST_RIG_FAULT");
}

// The tests' jog ($SOFTSERVO_TEST_JOG, tools/test_seams.h) moves only a simulated arm made
// to read poses only, which the command still cannot move; a real arm is refused.
TEST(Devices, TheTestJogMovesOnlyASimulatedReadOnlyArm) {
  const std::string jog = ::testing::TempDir() + "/devices_test.jog";
  {
    std::ofstream f(jog);
    f << R"({"moves": [{}, {"move_mm": [10, 0, 0]}]})";
  }
  ::setenv("SOFTSERVO_TEST_JOG", jog.c_str(), 1);
  Parts parts;
  EXPECT_THAT(TestFaultRefusal(Find(Arms(), "--arm", "viper850")), HasSubstr("the tests' jog is for the simulated arms only"));
  EXPECT_THROW(MakeArm(Find(Arms(), "--arm", "viper850"), parts), DeviceError);
  const Choice<Arm> kinematic = Find(Arms(), "--arm", "kinematic");
  if (kinematic.entry->built()) {
    parts.mount = FlangeMount(/*read_only=*/true);
    std::unique_ptr<Arm> arm = MakeArm(kinematic, parts);
    const Eigen::Vector3d start = arm->TipPose().translation();
    EXPECT_THROW(arm->SetTipVelocity(Eigen::Vector3d(0.01, 0, 0)), ArmError);  // (not by the command)
    test_seams::JogBeforePose(*arm, 0);
    EXPECT_LT((arm->TipPose().translation() - start).norm(), 1e-9);
    test_seams::JogBeforePose(*arm, 1);
    EXPECT_LT((arm->TipPose().translation() - start - Eigen::Vector3d(0.01, 0, 0)).norm(), 1e-9);
    // a movable arm is not the jog's, nor is a read-only one without the variable
    parts.mount.read_only = false;
    std::unique_ptr<Arm> movable = MakeArm(kinematic, parts);
    const Eigen::Vector3d at = movable->TipPose().translation();
    test_seams::JogBeforePose(*movable, 1);
    EXPECT_EQ(movable->TipPose().translation(), at);
    ::unsetenv("SOFTSERVO_TEST_JOG");
    parts.mount.read_only = true;
    std::unique_ptr<Arm> still = MakeArm(kinematic, parts);
    test_seams::JogBeforePose(*still, 1);
    EXPECT_EQ(still->TipPose().translation(), start);
    EXPECT_THROW(still->SetTipVelocity(Eigen::Vector3d(0.01, 0, 0)), ArmError);
  }
  ::unsetenv("SOFTSERVO_TEST_JOG");
}

}  // namespace
}  // namespace softservo::devices

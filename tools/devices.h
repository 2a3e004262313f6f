// The devices a command may choose, by name — as ROS 2's hardware_interface registers its
// components, the mock components beside the real ones: one table per kind (arms, cameras,
// force sensors), each entry {name, real hardware or not, factory}. `softservo rig` and
// `softservo calibrate --capture` choose from these tables, never by comparing names of
// their own; an unknown name is refused listing the registered choices, one this build
// cannot make names what it lacks. The virtual lab (sim/virtual_lab.h) is one more device
// set: its camera and its force sensor, made on the lab the command built.
//
// The tables live in tools/ because the lab's entries reach sim/; rig/ (the drivers) stays
// free of sim/ (docs/architecture.md#rig), and a command reaches the lab through `Lab`.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "core/devices/arm.h"
#include "core/devices/force_source.h"
#include "core/devices/frame_source.h"
#include "core/util/enum_names.h"
#include "core/perception/rgbd.h"
#include "rig/netft_force.h"
#include "rig/realsense_options.h"
#include "rig/visp_arms.h"  // (ArmMount, ArmReach: declarations only; the arms are made here)
#include "sim/experiment.h"  // (ExperimentLog, SettledTruth, Scenario)

namespace softservo::sim {
class VirtualLab;
}
namespace softservo::rig {
class SessionReader;
}

namespace softservo::devices {

// Where a device's motion or readings come from.
enum class Source {
  kHardware,   // a real device through its driver: the real-arm rules apply, no test seam wraps it
  kModel,      // a model of the device (ViSP's Viper 850 models)
  kLab,        // the virtual lab: the simulated object's camera and force sensor
  kRecorded,   // a recorded session (rig/session.h): its frames and forces, open loop
};
inline constexpr EnumName<Source> kSourceNames[] = {
    {Source::kHardware, "hardware"}, {Source::kModel, "model"}, {Source::kLab, "lab"}, {Source::kRecorded, "recorded"}};
static_assert(NamesEveryValue(kSourceNames));
constexpr const char* SourceName(Source source) { return NameOf(kSourceNames, source); }

// The virtual lab (sim/virtual_lab.h) as a command meets it: the simulated object, its
// truth settled once when the lab is made (its mesh through the cache in cache_dir), and
// what a command may ask of it beside its camera and force sensor (Parts::lab) — where a
// simulated arm starts, the truth moved by the arm, the truth's feature. The command sees
// this, never the simulated object itself.
class Lab {
 public:
  Lab(const Scenario& s, const std::string& cache_dir, int threads, const ExperimentLog& log = {});
  ~Lab();
  Lab(const Lab&) = delete;
  Lab& operator=(const Lab&) = delete;

  // Where the simulated arm's tip starts (the truth's manipulated node, settled) [m] and
  // the stick's direction the scene is drawn with (tip -> robot), table frame.
  Eigen::Vector3d ToolTip() const;
  Eigen::Vector3d StickDirection() const;
  // The camera pose a perception of this lab uses without a calibration file (control frame).
  Eigen::Isometry3d CameraPoseUsed() const;
  // After the arm moved by delta [m] over dt [s]: the truth follows.
  void Moved(const Eigen::Vector3d& delta, double dt);
  // Where the marker really is, as a perfect perception would see it (control frame).
  Eigen::Vector3d TruthFeature() const;
  const SettledTruth& truth() const;
  // Truths this lab settled: 1 (summary.json's rig.truth_builds: a command without a lab
  // settles none).
  int truth_builds() const { return truth_builds_; }
  sim::VirtualLab* devices() const { return lab_.get(); }  // for Parts::lab

 private:
  std::unique_ptr<sim::VirtualLab> lab_;
  int truth_builds_ = 0;
};

// What a factory is given: the command fills what its chosen devices need.
struct Parts {
  rig::ArmMount mount;                    // an arm's
  rig::NetFtOptions netft;                // the Net F/T's settings (its address comes from netft:HOST[:PORT])
  rig::RealSenseOptions realsense;        // a RealSense's: the device, its streams' size and rate, preset, warm-up
  sim::VirtualLab* lab = nullptr;         // the lab's camera and force sensor
  rig::SessionReader* session = nullptr;  // a session's
  Arm* arm = nullptr;                     // the arm a camera renders at (the lab's)
  FrameSource* frames = nullptr;          // the frames a session's force follows
};

template <class Device>
struct Entry {
  std::string_view name = {};    // as typed; an entry with an argument is typed NAME:ARGUMENT
  std::string_view syntax = {};  // as the choices list it ("netft:HOST[:PORT]")
  Source source = Source::kModel;
  std::string_view help = {};
  // null: this build cannot make it, `missing` says why; `argument`: what followed NAME:
  // (or the folder)
  std::unique_ptr<Device> (*make)(const Parts& parts, const std::string& argument) = nullptr;
  std::string_view missing = {};
  bool takes_argument = false;  // NAME:ARGUMENT
  bool takes_folder = false;    // any other value is a folder this entry reads (a session's)
  // the typed value's form (NAME:ARGUMENT), checked when it is chosen: false with why
  bool (*check)(const std::string& value, std::string* why) = nullptr;
  // reads Parts::realsense (`rig --realsense-*` reach only such an entry)
  bool reads_realsense = false;
  // what it reads of the Parts, checked before any device is made (also in a build that
  // cannot make it): "" or every problem; null: nothing to check
  std::string (*check_parts)(const Parts& parts) = nullptr;
  bool real() const { return source == Source::kHardware; }
  bool built() const { return make != nullptr; }
};
using ArmEntry = Entry<Arm>;
using CameraEntry = Entry<FrameSource>;
using ForceEntry = Entry<ForceSource>;

const std::vector<ArmEntry>& Arms();        // kinematic, viper850-sim, viper850
const std::vector<CameraEntry>& Cameras();  // virtual, realsense, a session's folder
const std::vector<ForceEntry>& Forces();    // virtual, netft:HOST[:PORT], session

// Bad input naming the flag, what was expected (the registered choices) and what came.
class DeviceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

template <class Device>
using Filter = std::function<bool(const Entry<Device>&)>;
// (a filter parameter does not take part in deducing Device: a lambda converts to it)
template <class Device>
using FilterArg = std::type_identity_t<Filter<Device>>;

// "kinematic, viper850-sim or viper850": the entries' syntax (those `keep` accepts).
template <class Device>
std::string Choices(const std::vector<Entry<Device>>& table, const FilterArg<Device>& keep = nullptr);

// A chosen device: its entry and what followed NAME: (or the folder).
template <class Device>
struct Choice {
  const Entry<Device>* entry = nullptr;
  std::string argument;
  explicit operator bool() const { return entry != nullptr; }
  bool real() const { return entry && entry->real(); }
  bool from(Source s) const { return entry && entry->source == s; }
};

// The entry `value` of `flag` names (among those `keep` accepts), or DeviceError
// "--arm: expected kinematic, viper850-sim or viper850, got 'x'" (an ill-formed argument:
// "--force: expected netft:HOST[:PORT] ..."). A folder entry takes a folder holding
// session.json.
template <class Device>
Choice<Device> Find(const std::vector<Entry<Device>>& table, const std::string& flag, const std::string& value,
                    const FilterArg<Device>& keep = nullptr);

// "" when this build can make the entry, else "FLAG NAME: this build has no ..." .
template <class Device>
std::string BuildRefusal(const Choice<Device>& choice, const std::string& flag) {
  if (choice.entry->built()) return "";
  return flag + " " + std::string(choice.entry->name) + ": " + std::string(choice.entry->missing);
}

// "" or every problem with what the chosen entry reads of `parts` (a RealSense's options
// against the D435's streams: rig/realsense_options.h), before anything is made.
template <class Device>
std::string CheckParts(const Choice<Device>& choice, const Parts& parts) {
  return choice.entry->check_parts ? choice.entry->check_parts(parts) : "";
}

// "" or why the tests' seams refuse this arm: $SOFTSERVO_TEST_RIG_FAULT (the fault
// injection) or $SOFTSERVO_TEST_JOG (the jog of a simulated arm) set and the arm real hardware.
std::string TestFaultRefusal(const Choice<Arm>& arm);

// "kinematic: vpViper850 model ...; viper850-sim: ...": the choices for --help.
template <class Device>
std::string Help(const std::vector<Entry<Device>>& table, const FilterArg<Device>& keep = nullptr);

// The device, from its entry. DeviceError if this build cannot make it. An arm goes
// through the tests' fault seam (tools/test_seams.h) only when it is not real hardware:
// with $SOFTSERVO_TEST_RIG_FAULT set a real arm is refused here, before its driver is
// opened, whatever the command. A simulated arm asked to read poses only
// (ArmMount::read_only) goes through the tests' jog seam when $SOFTSERVO_TEST_JOG is set.
std::unique_ptr<Arm> MakeArm(const Choice<Arm>& choice, const Parts& parts);
std::unique_ptr<FrameSource> MakeCamera(const Choice<FrameSource>& choice, const Parts& parts);
std::unique_ptr<ForceSource> MakeForce(const Choice<ForceSource>& choice, const Parts& parts);

// The registered arms are Viper 850s (ViSP's model, its simulator, the robot): where a
// simulated one stands to hold its stick's tip at `tip_b` along `stick_b`, and the ball its
// tip can reach (rig/visp_arms.h). DeviceError without ViSP's arms in this build.
rig::ArmMount PlaceArm(const Eigen::Vector3d& tip_b, const Eigen::Vector3d& stick_b, double stick_length_m);
// The arm in its own base frame with the flange as its tool (eMc the identity: TipPose is
// the flange's pose, X_be), a simulated one at its home joints; `read_only`:
// ArmMount::read_only. DeviceError without ViSP's arms in this build.
rig::ArmMount FlangeMount(bool read_only);
rig::ArmReach ArmReach(const rig::ArmMount& mount);

}  // namespace softservo::devices

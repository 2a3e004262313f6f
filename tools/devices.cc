#include "tools/devices.h"

#include <cstdlib>
#include <filesystem>
#include <optional>

#include "rig/session.h"
#include "sim/virtual_lab.h"
#include "tools/simulated_run.h"
#include "tools/test_seams.h"
#ifdef SOFTSERVO_HAVE_REALSENSE
#include "rig/realsense_frames.h"
#endif

namespace softservo::devices {
namespace {

constexpr std::string_view kNoVispArms =
    "this build has no ViSP arms (install libvisp-dev and configure with -DSOFTSERVO_WITH_RIG=ON)";

#ifdef SOFTSERVO_HAVE_VISP_ARMS
std::unique_ptr<Arm> MakeKinematic(const Parts& p, const std::string&) { return rig::MakeKinematicArm(p.mount); }
std::unique_ptr<Arm> MakeViperSim(const Parts& p, const std::string&) { return rig::MakeViperSimArm(p.mount); }
std::unique_ptr<Arm> MakeViper850(const Parts& p, const std::string&) { return rig::MakeViper850Arm(p.mount); }
#endif

std::unique_ptr<FrameSource> MakeLabFrames(const Parts& p, const std::string&) {
  if (!p.lab || !p.arm) throw DeviceError("--camera virtual: the virtual lab and the arm are made first");
  return p.lab->MakeFrames(*p.arm);
}
std::unique_ptr<FrameSource> MakeSessionFrames(const Parts& p, const std::string&) {
  if (!p.session) throw DeviceError("--camera SESSION: the session is read first");
  return std::make_unique<rig::SessionFrameSource>(*p.session);
}
std::string CheckRealSense(const Parts& p) { return rig::CheckRealSenseOptions(p.realsense); }
#ifdef SOFTSERVO_HAVE_REALSENSE
std::unique_ptr<FrameSource> MakeRealSense(const Parts& p, const std::string&) {
  return rig::MakeRealSenseFrames(p.realsense);
}
#endif

std::unique_ptr<ForceSource> MakeLabForce(const Parts& p, const std::string&) {
  if (!p.lab) throw DeviceError("--force virtual: the virtual lab is made first");
  return p.lab->MakeForce();
}
bool CheckNetFt(const std::string& value, std::string* why) { return rig::ParseNetFtSpec(value, why).has_value(); }
std::unique_ptr<ForceSource> MakeNetFt(const Parts& p, const std::string& argument) {
  rig::NetFtOptions o = p.netft;
  const std::optional<rig::NetFtOptions> at = rig::ParseNetFtSpec("netft:" + argument);
  if (!at) throw DeviceError("--force netft:" + argument + ": expected netft:HOST[:PORT]");
  o.host = at->host;
  o.port = at->port;
  return std::make_unique<rig::NetFtForce>(o);
}
std::unique_ptr<ForceSource> MakeSessionForce(const Parts& p, const std::string&) {
  const auto* frames = dynamic_cast<const rig::SessionFrameSource*>(p.frames);
  if (!p.session || !frames) throw DeviceError("--force session: needs --camera SESSION (its frames, made first)");
  return std::make_unique<rig::SessionForceSource>(*p.session, *frames);
}

std::vector<ArmEntry> MakeArmTable() {
  std::vector<ArmEntry> t = {
      {.name = "kinematic", .syntax = "kinematic", .source = Source::kModel,
       .help = "vpViper850 model stepped by the rig (deterministic, no wall time)", .missing = kNoVispArms},
      {.name = "viper850-sim", .syntax = "viper850-sim", .source = Source::kModel,
       .help = "ViSP's vpSimulatorViper850 (real time)", .missing = kNoVispArms},
      {.name = "viper850", .syntax = "viper850", .source = Source::kHardware, .help = "the robot (vpRobotViper850)",
       .missing = kNoVispArms},
  };
#ifdef SOFTSERVO_HAVE_VISP_ARMS
  t[0].make = MakeKinematic;
  t[1].make = MakeViperSim;
  if (rig::Viper850DriverBuilt()) {
    t[2].make = MakeViper850;
  } else {
    t[2].missing = "this build has no vpRobotViper850 (ViSP without VISP_HAVE_VIPER850; README.md, \"On a real rig\")";
  }
#endif
  return t;
}

std::vector<CameraEntry> MakeCameraTable() {
  std::vector<CameraEntry> t = {
      {.name = "virtual", .syntax = "virtual", .source = Source::kLab,
       .help = "the virtual lab's camera: the simulated object rendered at the arm's tip", .make = MakeLabFrames},
      {.name = "realsense", .syntax = "realsense", .source = Source::kHardware,
       .help = "an Intel RealSense (librealsense2): colour + aligned depth",
       .missing = "this build has no librealsense2 (README.md, \"On a real rig\")", .reads_realsense = true,
       .check_parts = CheckRealSense},
      {.name = "SESSION", .syntax = "a recorded session's folder (with session.json)", .source = Source::kRecorded,
       .help = "a recorded session's frames, open loop", .make = MakeSessionFrames, .takes_folder = true},
  };
#ifdef SOFTSERVO_HAVE_REALSENSE
  t[1].make = MakeRealSense;
#endif
  return t;
}

std::vector<ForceEntry> MakeForceTable() {
  return {
      {.name = "virtual", .syntax = "virtual", .source = Source::kLab,
       .help = "the virtual lab's sensor: the simulated object's tool force", .make = MakeLabForce},
      {.name = "netft", .syntax = "netft:HOST[:PORT]", .source = Source::kHardware,
       .help = "an ATI Net F/T (RDT over UDP, port 49152 by default)", .make = MakeNetFt, .takes_argument = true,
       .check = CheckNetFt},
      {.name = "session", .syntax = "session", .source = Source::kRecorded,
       .help = "the force recorded with --camera SESSION's frames", .make = MakeSessionForce},
  };
}

}  // namespace

Lab::Lab(const Scenario& s, const std::string& cache_dir, int threads, const ExperimentLog& log)
    : lab_(std::make_unique<sim::VirtualLab>(s, BuildSettledTruth(s, cache_dir, log), threads)), truth_builds_(1) {}
Lab::~Lab() = default;
Eigen::Vector3d Lab::ToolTip() const { return lab_->ToolTip(); }
Eigen::Vector3d Lab::StickDirection() const { return lab_->StickDirection(); }
Eigen::Isometry3d Lab::CameraPoseUsed() const { return lab_->CameraPoseUsed(); }
void Lab::Moved(const Eigen::Vector3d& delta, double dt) { lab_->Moved(delta, dt); }
Eigen::Vector3d Lab::TruthFeature() const { return lab_->TruthFeature(); }
const SettledTruth& Lab::truth() const { return lab_->truth(); }

const std::vector<ArmEntry>& Arms() {
  static const std::vector<ArmEntry> table = MakeArmTable();
  return table;
}
const std::vector<CameraEntry>& Cameras() {
  static const std::vector<CameraEntry> table = MakeCameraTable();
  return table;
}
const std::vector<ForceEntry>& Forces() {
  static const std::vector<ForceEntry> table = MakeForceTable();
  return table;
}

template <class Device>
std::string Choices(const std::vector<Entry<Device>>& table, const FilterArg<Device>& keep) {
  std::vector<std::string_view> names;
  for (const Entry<Device>& e : table)
    if (!keep || keep(e)) names.push_back(e.syntax);
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += i + 1 == names.size() ? " or " : ", ";
    out += names[i];
  }
  return out;
}

template <class Device>
Choice<Device> Find(const std::vector<Entry<Device>>& table, const std::string& flag, const std::string& value,
                    const FilterArg<Device>& keep) {
  const Entry<Device>* folder = nullptr;
  for (const Entry<Device>& e : table) {
    if (keep && !keep(e)) continue;
    if (e.takes_folder) folder = &e;
    if (!e.takes_argument && !e.takes_folder && value == e.name) return {&e, ""};
    const std::string prefix = std::string(e.name) + ":";
    if (e.takes_argument && value.rfind(prefix, 0) == 0) {
      std::string why;
      if (e.check && !e.check(value, &why)) throw DeviceError(flag + ": " + why);
      return {&e, value.substr(prefix.size())};
    }
  }
  namespace fs = std::filesystem;
  std::error_code ec;
  if (folder && !value.empty() && fs::is_regular_file(fs::path(value) / "session.json", ec)) return {folder, value};
  throw DeviceError(flag + ": expected " + Choices(table, keep) + ", got '" + value + "'");
}

template <class Device>
std::string Help(const std::vector<Entry<Device>>& table, const FilterArg<Device>& keep) {
  std::string out;
  for (const Entry<Device>& e : table) {
    if (keep && !keep(e)) continue;
    if (!out.empty()) out += "; ";
    out += std::string(e.syntax) + ": " + std::string(e.help);
    if (e.real()) out += " (real hardware)";
    if (!e.built()) out += " (not in this build)";
  }
  return out;
}

template std::string Help<Arm>(const std::vector<ArmEntry>&, const Filter<Arm>&);
template std::string Help<FrameSource>(const std::vector<CameraEntry>&, const Filter<FrameSource>&);
template std::string Help<ForceSource>(const std::vector<ForceEntry>&, const Filter<ForceSource>&);
template std::string Choices<Arm>(const std::vector<ArmEntry>&, const Filter<Arm>&);
template std::string Choices<FrameSource>(const std::vector<CameraEntry>&, const Filter<FrameSource>&);
template std::string Choices<ForceSource>(const std::vector<ForceEntry>&, const Filter<ForceSource>&);
template Choice<Arm> Find<Arm>(const std::vector<ArmEntry>&, const std::string&, const std::string&, const Filter<Arm>&);
template Choice<FrameSource> Find<FrameSource>(const std::vector<CameraEntry>&, const std::string&, const std::string&,
                                  const Filter<FrameSource>&);
template Choice<ForceSource> Find<ForceSource>(const std::vector<ForceEntry>&, const std::string&, const std::string&,
                                  const Filter<ForceSource>&);

std::string TestFaultRefusal(const Choice<Arm>& arm) {
  if (!arm.real()) return "";
  if (!test_seams::RigTestFaultSpec().empty())
    return "--arm " + std::string(arm.entry->name) + " with $SOFTSERVO_TEST_RIG_FAULT=" + test_seams::RigTestFaultSpec() +
           ": the tests' fault injection is for the simulated arms only (unset it)";
  if (!test_seams::TestJogSpec().empty())
    return "--arm " + std::string(arm.entry->name) + " with $SOFTSERVO_TEST_JOG=" + test_seams::TestJogSpec() +
           ": the tests' jog is for the simulated arms only (unset it)";
  return "";
}

std::unique_ptr<Arm> MakeArm(const Choice<Arm>& choice, const Parts& parts) {
  const ArmEntry& e = *choice.entry;
  // the tests' faults never reach a real arm: refused before its driver is looked for
  if (const std::string why = TestFaultRefusal(choice); !why.empty()) throw DeviceError(why);
  if (!e.built()) throw DeviceError(BuildRefusal(choice, "--arm"));
  // the tests' jog of a simulated arm that reads poses only: made movable, wrapped read-only
  const bool jog = !e.real() && parts.mount.read_only && !test_seams::TestJogSpec().empty();
  Parts movable;
  if (jog) movable = parts, movable.mount.read_only = false;
  std::unique_ptr<Arm> arm = e.make(jog ? movable : parts, choice.argument);
  if (e.real()) return arm;
  if (jog) arm = test_seams::WrapSimulatedArmForTestJog(std::move(arm));
  return test_seams::WrapSimulatedArmForTestFault(std::move(arm));
}

std::unique_ptr<FrameSource> MakeCamera(const Choice<FrameSource>& choice, const Parts& parts) {
  if (!choice.entry->built()) throw DeviceError(BuildRefusal(choice, "--camera"));
  return choice.entry->make(parts, choice.argument);
}

std::unique_ptr<ForceSource> MakeForce(const Choice<ForceSource>& choice, const Parts& parts) {
  if (!choice.entry->built()) throw DeviceError(BuildRefusal(choice, "--force"));
  return choice.entry->make(parts, choice.argument);
}

rig::ArmMount PlaceArm(const Eigen::Vector3d& tip_b, const Eigen::Vector3d& stick_b, double stick_length_m) {
#ifdef SOFTSERVO_HAVE_VISP_ARMS
  return rig::PlaceViper850(tip_b, stick_b, stick_length_m);
#else
  (void)tip_b, (void)stick_b, (void)stick_length_m;
  throw DeviceError("--arm: " + std::string(kNoVispArms));
#endif
}

rig::ArmMount FlangeMount(bool read_only) {
#ifdef SOFTSERVO_HAVE_VISP_ARMS
  rig::ArmMount mount;
  mount.q_home = rig::Viper850HomeJoints();
  mount.read_only = read_only;
  return mount;
#else
  (void)read_only;
  throw DeviceError("--arm: " + std::string(kNoVispArms));
#endif
}

rig::ArmReach ArmReach(const rig::ArmMount& mount) {
#ifdef SOFTSERVO_HAVE_VISP_ARMS
  return rig::Viper850Reach(mount);
#else
  (void)mount;
  throw DeviceError("--arm: " + std::string(kNoVispArms));
#endif
}

}  // namespace softservo::devices

#include "tools/rig_command.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstring>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <variant>

#include "core/task/coarse_task.h"
#include "core/task/task_info.h"
#include "rig/lab_log.h"
#include "rig/netft_force.h"
#include "rig/realsense_options.h"
#include "rig/rig_backend.h"
#include "rig/session.h"
#include "rig/sight_check.h"
#include "tools/devices.h"
#include "io/calibration_file.h"
#include "io/digest.h"
#include "io/eigen_json.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/output_folder.h"
#include "io/run_output.h"
#include "tools/plan_command.h"
#include "tools/run_recording.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/signals.h"
#include "tools/test_seams.h"
#include "tools/version.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

constexpr int kRefused = 4;

using devices::Source;

// The devices the options name, from the registry (tools/devices.h).
struct RigChoices {
  devices::Choice<Arm> arm;
  devices::Choice<FrameSource> camera;
  devices::Choice<ForceSource> force;  // given, or the camera's own: the lab's sensor, the session's force
};

bool RealArm(const RigChoices& c) { return c.arm.real(); }

int Refuse(const std::string& message, int code) {
  std::cerr << "softservo rig: " << message << "; nothing written\n";
  return code;
}

// The --realsense-* flags reach only a camera whose registry entry reads them
// (devices::Entry::reads_realsense, through devices::Parts::realsense): 0, or exit 2.
int CheckRealSenseFlags(const RigOptions& o, const RigChoices& c) {
  const bool given = !o.realsense_serial.empty() || !o.realsense_preset.empty() ||
                     o.realsense_warmup != rig::RealSenseOptions{}.warmup_frames;
  if (!given || c.camera.entry->reads_realsense) return 0;
  const std::string readers =
      devices::Choices(devices::Cameras(), [](const devices::CameraEntry& e) { return e.reads_realsense; });
  return Refuse("--realsense-serial, --realsense-preset, --realsense-warmup: expected --camera " + readers +
                    " (the camera they set), got --camera " + o.camera,
                2);
}

// The devices the options name and the combinations that make sense, before anything is
// read (the scenario, the calibration) and before any device is opened: 0, or the exit
// code (message printed).
int CheckOptions(const RigOptions& o, RigChoices& c) {
  auto bad = [](const std::string& message, int code = 2) { return Refuse(message, code); };
  try {
    c.arm = devices::Find(devices::Arms(), "--arm", o.arm);
  } catch (const devices::DeviceError& e) {
    return bad(e.what());
  }
  const std::string arm = "--arm " + std::string(c.arm.entry->name);
  if (const std::string why = devices::TestFaultRefusal(c.arm); !why.empty()) return bad(why, kRefused);
  if (RealArm(c) && o.calibration.empty())
    return bad(arm + " moves a real robot: it needs --calibration FILE (and, without a terminal to confirm "
               "the limits on, --confirm-limits; --dry-run sends zero velocity)",
               kRefused);
  if (RealArm(c) && !o.confirm_limits && !isatty(STDIN_FILENO))
    return bad(arm + " moves a real robot: without a terminal to confirm its limits on (stdin is not one), "
               "expected --confirm-limits (the limits are printed before motion; check them in a dry run first: "
               "--dry-run sends zero velocity)",
               kRefused);
  try {
    c.camera = devices::Find(devices::Cameras(), "--camera", o.camera);
    if (!o.force.empty()) c.force = devices::Find(devices::Forces(), "--force", o.force);
  } catch (const devices::DeviceError& e) {
    return bad(e.what());
  }
  if (RealArm(c) && c.camera.from(Source::kRecorded))
    return bad(arm + " --camera " + o.camera + ": a recorded session's frames do not see the arm move, so "
               "they would drive a real robot open loop; expected a real camera (a session plays into a simulated "
               "arm: " + devices::Choices(devices::Arms(), [](const devices::ArmEntry& e) { return !e.real(); }) + ")",
               kRefused);
  if (RealArm(c) && c.camera.from(Source::kLab))
    return bad(arm + " --camera " + o.camera + ": a real arm is not driven by the simulated object's camera (give "
               "a real camera, or rehearse with a simulated arm)",
               kRefused);
  if (RealArm(c) && !c.force.real())
    return bad(arm + " needs a real force sensor (--force netft:HOST[:PORT]): a virtual or recorded force "
               "cannot stop a real arm",
               kRefused);
  const std::string camera = "--camera " + std::string(c.camera.entry->name);
  if (c.camera.real() && o.calibration.empty())
    return bad(camera + " needs --calibration FILE (the camera's pose: softservo calibrate)", kRefused);
  if (c.force.from(Source::kLab) && !c.camera.from(Source::kLab))
    return bad("--force " + o.force + " needs --camera virtual (the virtual sensor reads the simulated object); give "
               "--force netft:ADDR");
  if (c.force.from(Source::kRecorded) && !c.camera.from(Source::kRecorded))
    return bad("--force " + o.force + " needs --camera SESSION (the force recorded with its frames)");
  if (c.camera.real() && !c.force.real())
    return bad(camera + " needs --force netft:HOST[:PORT] (there is no simulated object to read a force on)");
  if (!c.force) {  // the camera's own sensor: the lab's, or the session's recorded force
    const Source own = c.camera.entry->source;
    for (const devices::ForceEntry& e : devices::Forces())
      if (e.source == own) c.force = {&e, ""};
  }
  if (!o.record.empty() && fs::exists(fs::path(o.record) / "session.json"))
    return bad("--record: " + o.record + " already holds a session (session.json); choose another folder");
  if (const int code = CheckRealSenseFlags(o, c); code != 0) return code;
  if (!(o.wrist_stop_deg < o.wrist_slow_deg)) {
    char why[200];
    std::snprintf(why, sizeof why, "--wrist-stop-deg: expected below --wrist-slow-deg (%g deg: the arm slows before it "
                  "stops), got %g deg", o.wrist_slow_deg, o.wrist_stop_deg);
    return bad(why);
  }
  if (c.force.real()) {
    std::string why;
    rig::NetFtOptions counts;
    if (!o.force_counts.empty() && !rig::ParseNetFtCounts(o.force_counts, counts, &why)) return bad(why);
  } else if (!o.force_counts.empty()) {
    return bad("--force-counts needs --force netft:ADDR");
  }
  return 0;
}

// A RealSense's options, as the registry's Parts carry them to its entry (tools/devices.h):
// the flags' device, preset and warm-up; the stream's size and rate are the scenario's
// (the intrinsics perception uses are the device's own, read once it streams).
rig::RealSenseOptions RealSenseOptionsOf(const RigOptions& o, const Scenario& scenario) {
  rig::RealSenseOptions r;
  r.serial = o.realsense_serial;
  r.preset = o.realsense_preset;
  r.warmup_frames = o.realsense_warmup;
  r.width = scenario.camera.intrinsics.width;
  r.height = scenario.camera.intrinsics.height;
  r.fps = rig::WholeRateHz(scenario.frame_rate);
  char source[64];
  std::snprintf(source, sizeof source, "/frame_rate_hz = %g", scenario.frame_rate);
  r.rate_source = source;
  return r;
}

// What this build lacks, once the options, the scenario and the calibration are known
// good (each mistake is reported before the build's limits): 0, or the exit code.
int CheckBuild(const RigChoices& c) {
  if (std::string why = devices::BuildRefusal(c.arm, "--arm"); !why.empty()) return Refuse(why, RealArm(c) ? kRefused : 2);
  if (std::string why = devices::BuildRefusal(c.camera, "--camera"); !why.empty()) return Refuse(why, 2);
  if (std::string why = devices::BuildRefusal(c.force, "--force"); !why.empty()) return Refuse(why, 2);
  return 0;
}

// A real arm has no simulated defaults: the calibration must say where the table is in
// the robot's base and where the stick's tip is on the flange. 0, or kRefused (printed).
int CheckRealArmCalibration(const RigChoices& choices, const std::optional<io::Calibration>& c) {
  if (!RealArm(choices) || !c) return 0;
  std::string missing;
  if (!c->X_b_table)
    missing += "\n  X_b_table: the table frame in the robot base (4 x 4, m): touch three table points with the "
               "stick's tip (origin, +x, a point with y > 0), then `softservo calibrate --table-points "
               "table.json --out " + c->path + "` (docs/commands.md#calibrate)";
  if (!c->X_e_tip)
    missing += "\n  X_e_tip: the stick's tip in the flange frame (ViSP's eMc, 4 x 4, m): hold the tip on one "
               "point under 4 or more orientations, then `softservo calibrate --pivot pivot.json --out " + c->path +
               "` (run it before --table-points when the touches are given as flange poses)";
  if (!missing.empty()) {
    std::cerr << "softservo rig: --arm " << choices.arm.entry->name << ": " << c->path << " lacks what a real arm needs (no simulated default "
              << "is used):" << missing << "\nnothing written\n";
    return kRefused;
  }
  return 0;
}

// The scenario with its overrides; box_given: it states the workspace box (either corner).
std::optional<Scenario> LoadRigScenario(const RigOptions& opt, const RigChoices& choices, nlohmann::json& resolved,
                                        bool& box_given) {
  try {
    return LoadScenario(opt.scenario, opt.overrides, &resolved, [&](io::LoadedJson& loaded) {
      if (choices.camera.from(Source::kLab)) io::ApplyOverrides(loaded, {"/sensing=camera"});
      if (opt.desired_mm.size() == 3) {  // --desired-mm X Y Z: /task/desired_mm, checked as the key is
        const nlohmann::json value = {opt.desired_mm[0], opt.desired_mm[1], opt.desired_mm[2]};
        loaded.doc[nlohmann::json::json_pointer("/task/desired_mm")] = value;
        char source[160];
        std::snprintf(source, sizeof source, "--desired-mm %g %g %g", opt.desired_mm[0], opt.desired_mm[1],
                      opt.desired_mm[2]);
        loaded.origins.Record(value, "/task/desired_mm", source);
      }
      const auto given = [&](const char* p) { return loaded.doc.is_object() && loaded.doc.contains(nlohmann::json::json_pointer(p)); };
      box_given = given("/robot/workspace_min_mm") || given("/robot/workspace_max_mm");
      // one arm, one marker: refused before the parse (whose camera sensing would name /sensing)
      for (const auto& [p, what] : {std::pair{"/task/manipulated", "the rig drives one arm; expected one tool"},
                                    std::pair{"/task/features", "the rig's camera tracks one marker; expected one feature point"}}) {
        if (!given(p)) continue;
        const nlohmann::json& a = loaded.doc.at(nlohmann::json::json_pointer(p));
        if (a.is_array() && a.size() > 1)
          throw io::ScenarioError({loaded.origins.Of(p) + ": " + p + ": " + what + ", got " + std::to_string(a.size())});
      }
    });
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo rig: invalid scenario or calibration (nothing written):\n" << e.what() << "\n";
    return std::nullopt;
  }
}

// A refusal found once the parts are made (exit 4, before the arm moves).
class RigRefusal : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The start tip's largest distance to the coarse model's nearest surface node [m]: the
// model's manipulated node is that node; farther, the tool does not hold the object
// where the model says.
constexpr double kStartTipTolerance = 0.010;

// The parts of one rig run and what owns them. The task's side (coarse model, desired
// point, correction) sees the devices only: the virtual lab is one of their sources.
struct Rig {
  RigChoices choices;
  std::optional<io::Calibration> calibration;
  std::unique_ptr<devices::Lab> lab;                // --camera virtual: the simulated object
  std::unique_ptr<rig::SessionReader> session;      // --camera SESSION
  std::unique_ptr<Arm> arm;
  std::unique_ptr<FrameSource> frames;
  std::unique_ptr<ForceSource> force;
  std::unique_ptr<CameraSensing> sensing;
  rig::RigHooks hooks;
  Eigen::Vector3d start_tip = Eigen::Vector3d::Zero();
  ArmJoints start_joints;  // the arm's joints at the start
  // the tip's workspace box [m], table frame, and where it comes from
  Eigen::Vector3d box_min = Eigen::Vector3d::Zero(), box_max = Eigen::Vector3d::Zero();
  std::string box_source;
  Eigen::Vector3d shoulder = Eigen::Vector3d::Zero();  // [m] the arm's shoulder, table frame
  double reach_m = 0;                                  // [m] the tip's reach from it
};

std::string MmText(const Eigen::Vector3d& v) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.1f, %.1f, %.1f) mm", 1e3 * v.x(), 1e3 * v.y(), 1e3 * v.z());
  return buf;
}

std::string BoxText(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "[%.1f, %.1f] x [%.1f, %.1f] x [%.1f, %.1f] mm", 1e3 * lo.x(), 1e3 * hi.x(),
                1e3 * lo.y(), 1e3 * hi.y(), 1e3 * lo.z(), 1e3 * hi.z());
  return buf;
}

// Every corner of the box within the arm's reach (a box typed in metres as millimetres,
// or one left at the scenario's unbounded default on one side, is far outside it).
void CheckBoxReach(const Rig& rig) {
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d c((corner & 1 ? rig.box_max : rig.box_min).x(), (corner & 2 ? rig.box_max : rig.box_min).y(),
                            (corner & 4 ? rig.box_max : rig.box_min).z());
    const double d = (c - rig.shoulder).norm();
    if (d <= rig.reach_m) continue;
    char why[400];
    std::snprintf(why, sizeof why, "the workspace box (%s) %s has its corner %s %.3f m from the arm's shoulder at %s, "
                  "expected every corner within the arm's reach (%.3f m: the Viper 850's wrist reach, its wrist and its "
                  "stick)", rig.box_source.c_str(), BoxText(rig.box_min, rig.box_max).c_str(), MmText(c).c_str(), d,
                  MmText(rig.shoulder).c_str(), rig.reach_m);
    throw RigRefusal(why);
  }
}

// The arm's start tip inside the box (an arm that starts outside would be stopped at once
// or, worse, be let move back through a face it already crossed).
void CheckStartInBox(const Rig& rig) {
  if ((rig.start_tip.array() >= rig.box_min.array()).all() && (rig.start_tip.array() <= rig.box_max.array()).all())
    return;
  throw RigRefusal("the arm's start tip " + MmText(rig.start_tip) + " is outside the workspace box (" + rig.box_source +
                   ") " + BoxText(rig.box_min, rig.box_max) + ": expected the tip inside it; move the arm into the box "
                   "or correct the box");
}

std::vector<rig::JointRange> JointRanges(const RigOptions& opt) {
  std::vector<rig::JointRange> ranges;
  for (const std::string& spec : opt.joint_limits) {
    rig::JointRange r;
    if (std::sscanf(spec.c_str(), "%d:%lf:%lf", &r.joint, &r.min_rad, &r.max_rad) != 3 || r.joint < 1 ||
        r.min_rad >= r.max_rad)
      throw std::runtime_error("--joint-limit: expected J:MIN:MAX (joint 1-6, degrees, MIN < MAX), got '" + spec + "'");
    r.joint -= 1;
    r.min_rad *= M_PI / 180, r.max_rad *= M_PI / 180;
    ranges.push_back(r);
  }
  return ranges;
}

// The arm (the registry's: tools/devices.h): a simulated one placed with its tip at `tip`
// and its stick along `stick`; on a rig, the robot where the calibration puts it with its
// own stick. A box the scenario gives is checked against the arm's reach before the arm
// is made.
std::unique_ptr<Arm> MakeArm(const RigOptions& opt, Rig& rig, const Eigen::Vector3d& tip, const Eigen::Vector3d& stick,
                             double stick_length_m) {
  devices::Parts parts;
  rig::ArmMount& mount = parts.mount;
  mount = devices::PlaceArm(tip, stick, stick_length_m);
  if (rig.calibration) {
    if (rig.calibration->X_b_table) mount.X_b_ref = rig.calibration->X_b_table->inverse();
    if (rig.calibration->X_e_tip) mount.eMc = *rig.calibration->X_e_tip;
  }
  mount.joint_limits = JointRanges(opt);
  const rig::ArmReach reach = devices::ArmReach(mount);
  rig.shoulder = reach.shoulder_b;
  rig.reach_m = reach.radius_m;
  if (!rig.box_source.empty()) CheckBoxReach(rig);
  return devices::MakeArm(rig.choices.arm, parts);
}

// Where a simulated arm starts: the lab's tool tip, the session's first recorded tip, or
// (a real arm, which is where it is) the scenario's manipulated point.
void SimulatedArmStart(const Scenario& scenario, const Rig& rig, Eigen::Vector3d& tip, Eigen::Vector3d& stick) {
  tip = ScenarioTask(scenario).manipulated_point;
  stick = Eigen::Vector3d::UnitZ();
  if (rig.lab) {
    tip = rig.lab->ToolTip();
    stick = rig.lab->StickDirection();
  } else if (rig.session) {
    if (rig.session->info().frames > 0) tip = rig.session->Meta(0).tool_tip;
    stick = rig.session->info().stick_direction;
  }
}

// The Net F/T's settings from the flags (its address is the registry's argument).
rig::NetFtOptions NetFtSettings(const RigOptions& opt) {
  rig::NetFtOptions o;
  if (!opt.force_counts.empty()) rig::ParseNetFtCounts(opt.force_counts, o, nullptr);  // (checked by CheckOptions)
  o.http_port = opt.force_http_port;
  o.max_preload_n = opt.max_preload_n;
  return o;
}

// A real force sensor (its counts read or given, biased); throws when it does not answer
// (exit 3, before the arm is made), RigRefusal on a preload at the tare.
std::unique_ptr<ForceSource> MakeRealForce(const RigOptions& opt, const RigChoices& c, const devices::Parts& parts) {
  std::unique_ptr<ForceSource> force = devices::MakeForce(c.force, parts);
  std::string why;
  if (!force->Bias(&why)) {
    const auto* netft = dynamic_cast<const rig::NetFtForce*>(force.get());
    if (netft && netft->last_tare_refused()) {
      char limit[64];
      std::snprintf(limit, sizeof limit, " (--max-preload, now %g N)", opt.max_preload_n);
      throw RigRefusal(why + limit);
    }
    throw std::runtime_error(why);
  }
  return force;
}

// The tip's box after the arm is made: the scenario's, else the start +- the margin
// (z: down to 10 mm below the floor), then checked: within reach, the start inside.
void SetWorkspaceBox(const RigOptions& opt, const Scenario& scenario, bool box_given, Rig& rig) {
  if (!box_given) {
    const Eigen::Vector3d m = Eigen::Vector3d::Constant(1e-3 * opt.workspace_margin_mm);
    rig.box_min = rig.start_tip - m;
    rig.box_max = rig.start_tip + m;
    if (std::isfinite(scenario.robot.min_tip_z))
      rig.box_min.z() = std::min(rig.box_min.z(), scenario.robot.min_tip_z - 0.01);
    char source[120];
    std::snprintf(source, sizeof source, "the start +- --workspace-margin-mm %g", opt.workspace_margin_mm);
    rig.box_source = source;
  }
  CheckBoxReach(rig);
  CheckStartInBox(rig);
}

// The devices of a run, from the registry (tools/devices.h): the virtual lab (its camera
// or force chosen; the only place the simulated truth lives), a recorded session or the
// real camera; the arm; the force sensor.
Rig MakeDevices(const RigOptions& opt, const RigChoices& choices, const Scenario& scenario,
                const std::optional<io::Calibration>& calibration, bool box_given,
                std::unique_ptr<rig::SessionReader> session, const std::string& cache, const ExperimentLog& log) {
  Rig rig;
  rig.choices = choices;
  rig.calibration = calibration;
  if (box_given) {
    rig.box_min = scenario.robot.box_min;
    rig.box_max = scenario.robot.box_max;
    rig.box_source = "the scenario's /robot/workspace_min_mm, workspace_max_mm";
  }
  rig.session = std::move(session);
  devices::Parts parts;
  parts.netft = NetFtSettings(opt);
  parts.realsense = RealSenseOptionsOf(opt, scenario);
  parts.session = rig.session.get();
  if (choices.force.real()) rig.force = MakeRealForce(opt, choices, parts);  // (one that does not answer: before the arm)
  if (choices.camera.from(Source::kLab) || choices.force.from(Source::kLab))
    rig.lab = std::make_unique<devices::Lab>(scenario, cache, scenario.loop.threads, log);
  parts.lab = rig.lab ? rig.lab->devices() : nullptr;
  Eigen::Vector3d tip, stick;
  SimulatedArmStart(scenario, rig, tip, stick);
  rig.arm = MakeArm(opt, rig, tip, stick, scenario.stick_length);  // (the stick the virtual camera draws)
  parts.arm = rig.arm.get();
  rig.start_tip = rig.arm->TipPosition();
  rig.start_joints = rig.arm->Joints();
  SetWorkspaceBox(opt, scenario, box_given, rig);
  rig.frames = devices::MakeCamera(choices.camera, parts);
  parts.frames = rig.frames.get();
  if (rig.lab) {
    devices::Lab* lab = rig.lab.get();
    rig.hooks.on_moved = [lab](const Eigen::Vector3d& delta, double dt) { lab->Moved(delta, dt); };
    rig.hooks.truth_feature = [lab] { return lab->TruthFeature(); };
  }
  if (!rig.force) rig.force = devices::MakeForce(choices.force, parts);
  return rig;
}

// The camera pose perception uses (control frame): the calibration's, else the lab's
// calibrated one (the scenario's calibration error), else the session's.
Eigen::Isometry3d CameraPose(const Rig& rig) {
  if (rig.calibration) return rig.calibration->CameraInTable();
  if (rig.lab) return rig.lab->CameraPoseUsed();
  return rig.session->info().X_bc_est;
}

// [m] the arm's start tip to the coarse model's manipulated node (its nearest surface node)
double StartTipGap(const CoarseTask& task, const Rig& rig) {
  return (task.mesh.nodes.col(task.manipulated_node) - rig.start_tip).norm();
}

// The task from what the rig sees, built as every command builds it (ScenarioTask,
// BuildCoarseTask: core/task/coarse_task.h): the coarse model's manipulated node is its
// surface node nearest the arm's measured start tip (refused beyond kStartTipTolerance);
// the target is the scenario's (/task/desired_mm, or --desired-mm; else the first valid
// observed feature - e(0)); the sensing and the correction through the camera pose
// perception uses. Nothing of the simulated object reaches it.
CoarseTask BuildRigTask(const Scenario& scenario, Rig& rig, const std::string& cache, const ExperimentLog& log) {
  auto truth = [&rig]() -> const SettledTruth& {
    if (!rig.lab)
      throw RigRefusal("/coarse/source = scan: the scan is not in the cache and this rig has no simulated object to "
                       "scan; scan it first (softservo scan) or give the coarse model from the shape");
    return rig.lab->truth();
  };
  CoarseTaskSpec spec = ScenarioTask(scenario);
  spec.manipulated_point = rig.start_tip;
  CoarseTask task = BuildCoarseTask(spec, CoarseMesh(scenario, cache, truth, log));
  const double gap = StartTipGap(task, rig);
  if (gap > kStartTipTolerance) {
    char why[300];
    std::snprintf(why, sizeof why,
                  "the arm's start tip (%.1f, %.1f, %.1f) mm is %.1f mm from the coarse model's nearest surface node "
                  "(at most %.0f mm): the tool does not hold the object where the model says; move the tip onto the "
                  "object or check the calibration's X_b_table",
                  1e3 * rig.start_tip.x(), 1e3 * rig.start_tip.y(), 1e3 * rig.start_tip.z(), 1e3 * gap,
                  1e3 * kStartTipTolerance);
    throw RigRefusal(why);
  }
  const Eigen::Isometry3d X_bc_est = CameraPose(rig);
  const CameraIntrinsics intrinsics = rig.frames->Intrinsics();
  rig.sensing = std::make_unique<CameraSensing>(intrinsics, X_bc_est, task.spec.perception, task.spec.stick.radius);
  task.setup.correspond = MakeCameraCorrection(task.mesh, X_bc_est, intrinsics, {});
  return task;
}

// A line read from the operator (stdin, a terminal) after `question` on stderr, trimmed
// and in lower case; "" at the end of the input.
std::string AskOperator(const char* question) {
  std::cerr << question << std::flush;
  std::string answer;
  if (!std::getline(std::cin, answer)) answer.clear();
  const size_t b = answer.find_first_not_of(" \t\r"), e = answer.find_last_not_of(" \t\r");
  answer = b == std::string::npos ? "" : answer.substr(b, e - b + 1);
  for (char& c : answer) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return answer;
}

// The limits the arm moves under, printed before motion (to stderr): on a real arm, and
// on any with --confirm-limits. On a terminal (stdin) the operator is then asked, and
// anything but y / yes refuses the run (exit 4) before the arm moves; without a terminal
// --confirm-limits is the confirmation (a real arm needs it: CheckOptions).
void ConfirmLimits(const RigOptions& opt, const Rig& rig, const rig::SafetyLimits& l, double frame_dt) {
  if (!RealArm(rig.choices) && !opt.confirm_limits) return;
  const double watchdog_s = rig::WatchdogPeriod(l, *rig.arm, frame_dt);
  char wrist[300] = "no wrist joint";
  const ArmJoints& j = rig.start_joints;
  if (std::isfinite(rig::WristFromSingularity(j)))
    std::snprintf(wrist, sizeof wrist, "joint %d at %.1f deg, %.1f deg from its singularity (0 or 180 deg)",
                  j.wrist_joint + 1, j.q[j.wrist_joint] * 180 / M_PI, rig::WristFromSingularity(j) * 180 / M_PI);
  char text[1800];
  std::snprintf(text, sizeof text,
                "softservo rig: the limits of this run (arm %s, camera %s, force %s%s):\n"
                "  workspace box  %s (%s; the tip is stopped at its faces)\n"
                "  start tip      %s (the arm's shoulder at %s, reach %.3f m)\n"
                "  speed          %.1f mm/s, acceleration %.1f mm/s^2, floor %.1f mm above the table\n"
                "  force cutoff   %.2f N on |F| (every sample); a reading older than %.3f s stops the arm\n"
                "  watchdog       %d frames, %.3f s without a command stops the arm\n"
                "  joints         stopped %.1f deg from their limits\n"
                "  wrist          %s: slowed within %.1f deg of it (a start there refused), stopped within %.1f deg\n",
                rig.arm->Name().c_str(), rig.frames->Name().c_str(), rig.force->Name().c_str(),
                l.dry_run ? "; dry run: zero velocity" : "", BoxText(l.box_min, l.box_max).c_str(),
                rig.box_source.c_str(), MmText(rig.start_tip).c_str(), MmText(rig.shoulder).c_str(), rig.reach_m,
                1e3 * l.tool.v_max, 1e3 * l.tool.a_max, 1e3 * l.tool.min_tip_z, l.force_cutoff_n, l.force_timeout_s,
                l.watchdog_frames, watchdog_s, l.joint_margin_rad * 180 / M_PI, wrist, l.wrist_slow_rad * 180 / M_PI,
                l.wrist_stop_rad * 180 / M_PI);
  std::cerr << text << std::flush;
  if (!isatty(STDIN_FILENO)) {
    std::cerr << "softservo rig: limits confirmed by --confirm-limits (stdin is not a terminal)\n";
    return;
  }
  const std::string answer = AskOperator("Move the arm within these limits? [y/N] ");
  if (answer != "y" && answer != "yes")
    throw RigRefusal("the limits were not confirmed (answered '" + answer + "'; expected y or yes); the arm did not move");
}

// The desired point, shown at the first sight (the first valid frame, after the camera's
// warm-up, before any command) on a real arm and on any with --confirm-limits, and
// confirmed as the limits are: on a terminal y / yes, else --confirm-limits. Returns ""
// (confirmed, or not asked) or why not; `how` says how it was confirmed.
std::string ConfirmDesired(const RigOptions& opt, const Rig& rig, const Observation& first,
                           const CoarseSetup& setup, std::string& how) {
  if (!RealArm(rig.choices) && !opt.confirm_limits) return "";
  const Eigen::Vector3d desired = DesiredAt(setup.target, first.feature);
  const auto* seen = std::get_if<DesiredFromFirstObservation>(&setup.target);
  const std::string from = seen ? "the feature seen at " + MmText(first.feature) + " minus e(0) = " +
                                      MmText(seen->initial_error)
                                : std::string("/task/desired_mm");
  char text[600];
  std::snprintf(text, sizeof text,
                "softservo rig: the desired point %s (%s); %.1f mm from the feature seen, the tip at %s\n",
                MmText(desired).c_str(), from.c_str(), 1e3 * (desired - first.feature).norm(),
                MmText(rig.start_tip).c_str());
  std::cerr << text << std::flush;
  if (!isatty(STDIN_FILENO)) {
    std::cerr << "softservo rig: desired point confirmed by --confirm-limits (stdin is not a terminal)\n";
    how = "--confirm-limits";
    return "";
  }
  const std::string answer = AskOperator("Drive the feature to this point? [y/N] ");
  if (answer != "y" && answer != "yes")
    return "the desired point was not confirmed (answered '" + answer + "'; expected y or yes); the arm did not move";
  how = "terminal";
  return "";
}

// An arm that moves in wall time keeps its last command while the process cannot run
// (killed by the kernel's OOM killer, paged out): the process lowers both risks where it
// may — /proc/self/oom_score_adj to -1000 (the OOM killer never chooses it; lowering it
// needs CAP_SYS_RESOURCE) and mlockall(MCL_CURRENT | MCL_FUTURE) (only with an unlimited
// RLIMIT_MEMLOCK or as root: under a finite limit MCL_FUTURE would make a later
// allocation fail) — and logs what it could not do; never a reason to refuse.
nlohmann::json LowerMemoryRisks(const ExperimentLog& log) {
  nlohmann::json out = {{"oom_score_adj", nullptr}, {"memory_locked", false}, {"notes", nlohmann::json::array()}};
  auto note = [&](const std::string& line) {
    out["notes"].push_back(line);
    log(line);
  };
  constexpr int kOomScoreAdj = -1000;
  const std::string value = std::to_string(kOomScoreAdj);
  const int fd = ::open("/proc/self/oom_score_adj", O_WRONLY | O_CLOEXEC);
  if (fd < 0 || ::write(fd, value.data(), value.size()) != static_cast<ssize_t>(value.size()))
    note("oom_score_adj not lowered to " + value + " (" + std::strerror(errno) +
         "; needs CAP_SYS_RESOURCE): the OOM killer may choose this process while the arm moves");
  else
    out["oom_score_adj"] = kOomScoreAdj;
  if (fd >= 0) ::close(fd);
  struct rlimit memlock = {};
  ::getrlimit(RLIMIT_MEMLOCK, &memlock);
  if (memlock.rlim_cur != RLIM_INFINITY && ::geteuid() != 0)
    note("memory not locked: RLIMIT_MEMLOCK is " + std::to_string(memlock.rlim_cur / 1024) +
         " KiB (ulimit -l unlimited, or memlock in limits.conf, lets the process lock its memory)");
  else if (::mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
    note(std::string("memory not locked: mlockall: ") + std::strerror(errno));
  else
    out["memory_locked"] = true;
  if (out["oom_score_adj"].is_number() && out["memory_locked"].get<bool>())
    log("oom_score_adj " + value + ", memory locked (mlockall)");
  return out;
}

rig::SafetyLimits Limits(const RigOptions& opt, const Scenario& scenario, const Rig& rig) {
  rig::SafetyLimits l;
  l.tool = scenario.robot;
  l.box_min = rig.box_min;
  l.box_max = rig.box_max;
  l.joint_margin_rad = opt.joint_margin_deg * M_PI / 180;
  l.wrist_stop_rad = opt.wrist_stop_deg * M_PI / 180;
  l.wrist_slow_rad = opt.wrist_slow_deg * M_PI / 180;
  l.force_cutoff_n = opt.force_cutoff_n > 0 ? opt.force_cutoff_n : scenario.loop.force_limit;
  l.force_timeout_s = opt.force_timeout_s;
  l.watchdog_frames = opt.watchdog_frames;
  l.watchdog_floor_simulated_s = opt.watchdog_floor_s;
  l.overrun_frames = opt.overrun_frames;
  l.dry_run = opt.dry_run;
  return l;
}


// summary.json's "rig": the parts, the limits, the stop and what was commanded last.
nlohmann::json RigSummary(const RigOptions& opt, const Rig& rig, rig::RigBackend& backend,
                          const rig::SafetyLimits& l) {
  const rig::SafetyStop stop = backend.stop();
  const rig::RigStats& st = backend.stats();
  nlohmann::json end_tip = nullptr;  // (null when the arm no longer answers)
  try {
    end_tip = io::JsonArray(backend.timed_arm().TipPosition(), 1e3);
  } catch (const std::exception&) {
  }
  const ForceReading force = rig.force->Latest();
  nlohmann::json netft = nullptr;
  if (const auto* n = dynamic_cast<const rig::NetFtForce*>(rig.force.get()))
  {
    const Eigen::Matrix<double, 6, 1> b = n->bias();
    netft = {{"counts_per_force", n->options().counts_per_force},
             {"counts_per_torque", n->options().counts_per_torque},
             {"force_unit", n->options().force_unit},
             {"torque_unit", n->options().torque_unit},
             {"bias_force_n", {b[0], b[1], b[2]}},
             {"bias_torque_nm", {b[3], b[4], b[5]}},
             {"max_preload_n", n->options().max_preload_n},
             {"max_check_gap_ms", 1e3 * n->max_check_gap_s()}};
  }
  return {{"arm", rig.arm->Name()},
          {"camera", rig.frames->Name()},
          {"force", rig.force->Name()},
          {"dry_run", opt.dry_run},
          {"calibration_file", rig.calibration ? rig.calibration->path : ""},
          {"camera_eye_mm", io::JsonArray(rig.sensing->X_bc_est().translation(), 1e3)},
          {"safety_stop", stop ? rig::SafetyStopName(stop.kind) : ""},
          {"safety_reason", stop.reason},
          {"last_command_mm_per_s", io::JsonArray(rig.arm->LastCommand(), 1e3)},
          {"start_tip_mm", io::JsonArray(rig.start_tip, 1e3)},
          {"start_wrist_deg", std::isfinite(rig::WristFromSingularity(rig.start_joints))
                                  ? nlohmann::json(rig::WristFromSingularity(rig.start_joints) * 180 / M_PI)
                                  : nlohmann::json(nullptr)},
          {"end_tip_mm", end_tip},
          {"frames_grabbed", st.frames_grabbed},
          {"grab_timeouts", st.grab_timeouts},
          {"commands_sent", st.commands_sent},
          {"max_speed_sent_mm_per_s", 1e3 * st.max_speed_sent},
          {"stop_after_last_command_ms", backend.stop_after_last_command_s() < 0
                                             ? nlohmann::json(nullptr)
                                             : nlohmann::json(1e3 * backend.stop_after_last_command_s())},
          {"overruns", st.overruns},
          {"max_overruns_in_row", st.max_overruns_in_row},
          {"max_frame_wall_ms", 1e3 * st.max_frame_wall_s},
          {"force_samples", force.count},
          {"force_lost_packets", force.lost},
          {"netft", netft},
          {"limits",
           {{"v_max_mm_per_s", 1e3 * l.tool.v_max},
            {"a_max_mm_per_s2", 1e3 * l.tool.a_max},
            {"min_tip_height_mm", 1e3 * l.tool.min_tip_z},
            {"box_min_mm", io::JsonArray(l.box_min, 1e3)},
            {"box_max_mm", io::JsonArray(l.box_max, 1e3)},
            {"box_source", rig.box_source},
            {"reach_m", rig.reach_m},
            {"joint_margin_deg", l.joint_margin_rad * 180 / M_PI},
            {"wrist_slow_deg", l.wrist_slow_rad * 180 / M_PI},
            {"wrist_stop_deg", l.wrist_stop_rad * 180 / M_PI},
            {"force_cutoff_n", l.force_cutoff_n},
            {"force_timeout_s", l.force_timeout_s},
            {"watchdog_frames", l.watchdog_frames},
            {"watchdog_s", backend.watchdog_s()},
            {"command_hold_s", backend.hold_s()},
            {"overrun_frames", l.overrun_frames}}}};
}

LoopResult RunRigLoop(const RigOptions& opt, const Scenario& scenario, const CoarseSetup& setup, Backend& backend,
                      const std::function<void(const FrameRecord&)>& each_frame) {
  const bool tty = isatty(STDERR_FILENO);
  int frames = 0;
  auto on_frame = [&](const FrameRecord& f) {
    ++frames;
    each_frame(f);
    const int every = tty ? 3 : 150;
    if (!opt.quiet && frames % every == 0) {
      char line[160];
      std::snprintf(line, sizeof line, "t = %6.2f s  |e| = %7.2f mm  |F| = %6.2f N  |v| = %5.1f mm/s", f.t,
                    1e3 * f.error.norm(), f.force_n, 1e3 * f.velocity.norm());
      if (tty) std::cerr << "\r" << line << std::flush;
      else std::cerr << "[" << scenario.name << " rig] " << line << "\n";
    }
    test_seams::RigFrameTestFault(frames, scenario.loop.frame_dt);
    return true;  // a signal stops the arm and the run through the backend (safety_stop)
  };
  LoopResult result = RunClosedLoop(scenario.loop, setup, backend, Now, on_frame);
  if (tty && !opt.quiet) std::cerr << "\n";
  return result;
}

// The rig's stop hook (tools/signals.h): a stop signal stops the arm and ends the run; a
// fatal one only stops the arm (the process dies of it).
void StopRigOnSignal(void* backend, int sig) {
  auto* b = static_cast<rig::RigBackend*>(backend);
  if (sig == SIGABRT || sig == SIGSEGV || sig == SIGBUS) return b->EmergencyStop();
  const bool suspend = sig == SIGTSTP || sig == SIGTTIN || sig == SIGTTOU;
  b->StopNow({rig::SafetyStopKind::kSignal, std::string("stopped by ") + signals::StopSignalName(sig) +
                                                (suspend ? " (the arm stopped before the process was suspended)" : "")});
}

// --record SESSION: every frame the rig grabbed, with the tip it was perceived with.
std::unique_ptr<rig::SessionWriter> StartRigRecording(const RigOptions& opt, const Scenario& scenario, const Rig& rig,
                                                      const nlohmann::json& resolved) {
  rig::SessionInfo info;
  info.source = "rig";
  info.intrinsics = rig.frames->Intrinsics();
  info.X_bc_est = rig.sensing->X_bc_est();
  info.desired = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());  // set at the end
  info.stick_direction = rig.arm->StickDirection();
  info.stick_radius_m = scenario.stick_radius;
  info.frame_dt = scenario.loop.frame_dt;
  return std::make_unique<rig::SessionWriter>(opt.record, info, resolved.dump(2) + "\n", opt.calibration);
}

// The lab log's "start" line (rig/lab_log.h): the parts, the limits, the start tip and
// the force sensor's bias and units.
std::string LabStartLine(const RigOptions& opt, const Scenario& scenario, const Rig& rig,
                         const rig::SafetyLimits& l, double watchdog_s) {
  const double wall = rig::WallClockS();
  rig::JsonLine line("start");
  line.Number("wall_s", wall).Text("utc", rig::UtcText(wall)).Text("scenario", scenario.name);
  line.Text("arm", rig.arm->Name()).Text("camera", rig.frames->Name()).Text("force", rig.force->Name());
  line.Bool("dry_run", opt.dry_run).Number("frame_dt_s", scenario.loop.frame_dt);
  line.Vector("start_tip_mm", rig.start_tip, 1e3).Vector("box_min_mm", l.box_min, 1e3).Vector("box_max_mm", l.box_max, 1e3);
  line.Number("v_max_mm_per_s", 1e3 * l.tool.v_max).Number("a_max_mm_per_s2", 1e3 * l.tool.a_max);
  line.Number("force_cutoff_n", l.force_cutoff_n).Number("watchdog_s", watchdog_s);
  line.Number("wrist_slow_deg", l.wrist_slow_rad * 180 / M_PI).Number("wrist_stop_deg", l.wrist_stop_rad * 180 / M_PI);
  line.Number("start_wrist_deg", rig::WristFromSingularity(rig.start_joints) * 180 / M_PI);  // (null: no wrist joint)
  if (const auto* n = dynamic_cast<const rig::NetFtForce*>(rig.force.get())) {
    const Eigen::Matrix<double, 6, 1> b = n->bias();
    line.Numbers("force_bias_n", b.data(), 3).Numbers("torque_bias_nm", b.data() + 3, 3);
    line.Text("force_unit", n->options().force_unit).Text("torque_unit", n->options().torque_unit);
  } else {
    line.Null("force_bias_n").Null("torque_bias_nm");  // (a simulated or recorded force: no tare)
  }
  return line.Finish();
}

// A "frame" line: after the loop's frame, the arm read again (joints, tip pose; null
// when it does not answer) and the force sensor's latest 6-axis reading, as biased.
std::string LabFrameLine(long long frame, const FrameRecord& f, rig::RigBackend& backend, ForceSource& force) {
  rig::JsonLine line("frame");
  line.Integer("frame", frame).Number("t_s", f.t).Number("wall_s", rig::WallClockS());
  if (const RgbdFrame* grabbed = backend.last_frame()) {
    line.Integer("camera_index", grabbed->index).Number("stamp_s", grabbed->stamp_s);
  } else {
    line.Null("camera_index").Null("stamp_s");
  }
  try {
    const ArmJoints j = backend.timed_arm().Joints();
    line.Numbers("q_rad", j.q.data(), static_cast<int>(j.q.size()));
  } catch (const std::exception&) {
    line.Null("q_rad");
  }
  try {
    const Eigen::Isometry3d X_b_tip = backend.timed_arm().TipPose();
    const Eigen::Matrix3d rows = X_b_tip.linear().transpose();  // (row-major in the file)
    line.Vector("tip_mm", X_b_tip.translation(), 1e3).Numbers("tip_rotation", rows.data(), 9);
  } catch (const std::exception&) {
    line.Null("tip_mm").Null("tip_rotation");
  }
  const ForceReading r = force.Latest();
  line.Bool("force_valid", r.valid).Vector("force_n", r.force_n).Vector("torque_nm", r.torque_nm);
  line.Number("force_age_ms", 1e3 * r.age_s);
  line.Vector("error_mm", f.error, 1e3).Vector("command_mm_per_s", f.velocity, 1e3);
  line.Bool("sensing_valid", f.sensing_valid).Text("sensing_note", f.sensing_note);
  line.Bool("stopped", backend.SafetyStopped());
  return line.Finish();
}

// A "stop" line, for every stop latched (the ArmGuard's on_stop); `first`: the run's stop.
std::string LabStopLine(const rig::SafetyStop& stop, bool first) {
  return rig::JsonLine("stop")
      .Number("wall_s", rig::WallClockS())
      .Text("kind", rig::SafetyStopName(stop.kind))
      .Text("reason", stop.reason)
      .Bool("first", first)
      .Finish();
}

// The "end" line, also when the loop ends by an exception (then: status error).
struct LabEnd {
  rig::LabLog& log;
  std::string status = "error", reason = "the run ended by an exception (summary.json: its reason)";
  long long frames = 0;
  ~LabEnd() {
    try {
      log.WriteSynced(rig::JsonLine("end")
                          .Number("wall_s", rig::WallClockS())
                          .Text("status", status)
                          .Text("reason", reason)
                          .Integer("frames", frames)
                          .Finish());
    } catch (...) {
    }
  }
};

// Builds the devices and the task, runs the loop, stops the arm, writes the files.
int RunRigExperiment(const RigOptions& opt, const RigChoices& choices, Scenario& scenario,
                     const std::optional<io::Calibration>& calibration,
                     bool box_given, std::unique_ptr<rig::SessionReader> session, const fs::path& out, const nlohmann::json& resolved,
                     double wall_start, const nlohmann::json* plan) {
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << " rig] " << line << "\n";
  };
  scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
  const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
  Rig rig = MakeDevices(opt, choices, scenario, calibration, box_given, std::move(session), cache, log);
  signals::InstallFatalHandlers();  // (a driver may have installed its own: vpRobotViper850 does)
  CoarseTask task = BuildRigTask(scenario, rig, cache, log);
  const rig::SafetyLimits limits = Limits(opt, scenario, rig);
  // a start near the wrist singularity: refused before motion (exit 4), as a start tip off
  // the model or outside the box is, before the limits are confirmed (the backend checks
  // it again before any command)
  if (const rig::SafetyStop s = rig::SafetyLayer(limits).CheckStart(rig.start_joints)) throw RigRefusal(s.reason);
  ConfirmLimits(opt, rig, limits, scenario.loop.frame_dt);
  const nlohmann::json memory = rig.arm->RealTime() ? LowerMemoryRisks(log) : nlohmann::json(nullptr);
  // the lab log, line by line from here (it outlives the backend, whose threads log stops)
  rig::LabLog lab((out / "lab_log.jsonl").string());
  lab.WriteSynced(LabStartLine(opt, scenario, rig, limits, rig::WatchdogPeriod(limits, *rig.arm, scenario.loop.frame_dt)));
  // (the backend's ArmGuard calls it for every stop latched: rig/arm_guard.h)
  rig.hooks.on_stop = [&lab](const rig::SafetyStop& stop, bool first) { lab.WriteSynced(LabStopLine(stop, first)); };
  LabEnd lab_end{lab};
  rig::FrameTiming timing(scenario.frame_rate);
  // the first valid frame against the task, before any command (rig/sight_check.h); a
  // dry run, which moves nothing, only reports a disagreement
  std::optional<rig::FirstSightFigures> first_sight;
  std::string first_sight_disagrees;
  std::string desired_confirmed;  // ConfirmDesired's how ("" : not asked)
  rig.hooks.first_sight = [&, feature = task.setup.feature.Position(task.mesh.nodes)](const Observation& obs) {
    const rig::FirstSight sight{obs.feature, feature, rig.sensing->last().plane_cam, rig.sensing->X_bc_est()};
    first_sight = rig::MeasureFirstSight(sight);
    first_sight_disagrees = rig::CheckFirstSight(sight);
    if (!first_sight_disagrees.empty() && !opt.dry_run) return first_sight_disagrees;
    if (!first_sight_disagrees.empty()) log("first sight (a dry run: not refused): " + first_sight_disagrees);
    return ConfirmDesired(opt, rig, obs, task.setup, desired_confirmed);
  };
  rig::RigBackend backend({rig.arm.get(), rig.frames.get(), rig.force.get(), rig.sensing.get()}, limits,
                          scenario.loop.frame_dt, rig.hooks);
  // from here a stop signal stops the arm at once (the hook) and ends the loop (safety stop)
  const int hook = signals::AddStopHook(StopRigOnSignal, &backend);
  signals::ClearStopAction();
  std::unique_ptr<rig::SessionWriter> writer;
  std::unique_ptr<rig::RecordingBackend> recording;
  if (!opt.record.empty()) {
    writer = StartRigRecording(opt, scenario, rig, resolved);
    auto probe = [&backend] { return rig::SensedFrame{backend.last_frame(), backend.last_sensed_tip()}; };
    recording = std::make_unique<rig::RecordingBackend>(backend, probe, *writer, scenario.loop.frame_dt);
  }
  if (const auto* n = dynamic_cast<const rig::NetFtForce*>(rig.force.get())) {
    const Eigen::Matrix<double, 6, 1> b = n->bias();
    char s[240];
    std::snprintf(s, sizeof s, "force %s: units %s / %s, tared on %.3f N (%.3f, %.3f, %.3f), %.4f N m", rig.force->Name().c_str(),
                  n->options().force_unit.c_str(), n->options().torque_unit.c_str(), b.head<3>().norm(), b[0], b[1],
                  b[2], b.tail<3>().norm());
    log(s);
  }
  log("arm " + rig.arm->Name() + ", camera " + rig.frames->Name() + ", force " + rig.force->Name() +
      (opt.dry_run ? " (dry run: zero velocity)" : "") + (recording ? ", recording into " + opt.record : ""));
  const double loop_start = Now();
  long long lab_frames = 0;
  auto each_frame = [&](const FrameRecord& f) {
    if (const RgbdFrame* grabbed = backend.last_frame()) timing.Add(grabbed->stamp_s);
    lab.Write(LabFrameLine(++lab_frames, f, backend, *rig.force));
  };
  LoopResult result = RunRigLoop(opt, scenario, task.setup,
                                 recording ? static_cast<Backend&>(*recording) : static_cast<Backend&>(backend), each_frame);
  backend.Shutdown();  // zero velocity and STATE_STOP before anything is written
  signals::RemoveStopHook(hook);
  const double loop_wall = Now() - loop_start;
  const int signal = signals::StopSignal();
  if (signal != 0) {
    result.status = RunStatus::kKilled;
    result.reason = backend.stop().reason.empty() ? std::string("stopped by ") + signals::StopSignalName(signal)
                                                  : backend.stop().reason;
  }
  const double simulated = result.frames.size() * scenario.loop.frame_dt;
  nlohmann::json summary = io::SummaryJson(result, loop_wall, simulated, scenario.seed, io::Sha256Hex(resolved.dump()),
                                           SoftservoVersion());
  summary["scenario"] = scenario.name;
  if (plan) summary["plan"] = *plan;  // (the plan before motion, as `run --plan` stores it)
  summary["controller"] = ControllerName(scenario.loop.controller);
  summary["setup_wall_s"] = loop_start - wall_start;
  summary["threads"] = scenario.loop.threads;
  nlohmann::json coarse = CoarseTaskInfo(task);
  coarse["start_tip_to_node_mm"] = 1e3 * StartTipGap(task, rig);
  summary["model"] = {{"coarse", coarse}, {"truth", rig.lab ? rig.lab->truth().info : nlohmann::json(nullptr)}};
  summary["rig"] = RigSummary(opt, rig, backend, limits);
  summary["rig"]["memory"] = memory;
  summary["rig"]["desired_mm"] = io::JsonArray(result.desired, 1e3);
  summary["rig"]["desired_confirmed"] = desired_confirmed.empty() ? nlohmann::json(nullptr) : nlohmann::json(desired_confirmed);
  summary["rig"]["truth_builds"] = rig.lab ? rig.lab->truth_builds() : 0;
  summary["rig"]["first_sight"] = nullptr;
  if (first_sight)
    summary["rig"]["first_sight"] = {{"feature_offset_mm", 1e3 * first_sight->feature_offset_m},
                                     {"table_tilt_deg", first_sight->table_tilt_deg},
                                     {"table_offset_mm", 1e3 * first_sight->table_offset_m},
                                     {"feature_tolerance_mm", 1e3 * rig::kFeatureToleranceM},
                                     {"table_tilt_tolerance_deg", rig::kTableTiltToleranceDeg},
                                     {"table_offset_tolerance_mm", 1e3 * rig::kTableOffsetToleranceM},
                                     {"disagreement", first_sight_disagrees}};
  const bool refused = backend.stop().kind == rig::SafetyStopKind::kSightCheck;
  if (refused) summary["reason"] = result.reason = "refused: " + backend.stop().reason;
  const rig::FrameTimingCounts& tc = timing.counts();
  summary["rig"]["frame_timing"] = {{"fps", scenario.frame_rate},
                                    {"tolerance_of_period", timing.tolerance()},
                                    {"frames", tc.frames},
                                    {"early", tc.early},
                                    {"late", tc.late},
                                    {"missed", tc.missed},
                                    {"min_interval_ms", 1e3 * tc.min_interval_s},
                                    {"max_interval_ms", 1e3 * tc.max_interval_s}};
  summary["rig"]["lab_log"] = {{"file", "lab_log.jsonl"}, {"lines", lab.lines() + 1}, {"failed_writes", lab.failed_writes()}};
  lab_end.status = RunStatusName(result.status);
  lab_end.reason = result.reason;
  lab_end.frames = static_cast<long long>(result.frames.size());
  if (writer) {
    writer->SetDesired(result.desired);
    writer->Finish();
    summary["record"] = {{"session", opt.record}, {"frames", writer->frames()}, {"write_s", writer->seconds()}};
  }
  io::WriteFileAtomic((out / "timeseries.csv").string(), io::TimeseriesCsv(result));
  io::WriteFileAtomic((out / "summary.json").string(), summary.dump(2) + "\n");
  if (!opt.quiet)
    std::printf("%-22s %-11s final |e| %7.3f mm  max |F| %6.2f N  (%zu frames)\n  %s\n", scenario.name.c_str(),
                RunStatusName(result.status), 1e3 * result.final_error, result.max_force_n, result.frames.size(),
                result.reason.c_str());
  if (refused) std::cerr << "softservo rig: refused: " << backend.stop().reason << "\n";
  return signal != 0 ? 128 + signal : refused ? kRefused : 0;
}

}  // namespace

// The plan before motion (tools/plan_command.h): for a real arm unless --allow-infeasible,
// for any with --require-feasible; after the scenario's and the calibration's checks and
// before the build's limits and any device. A task the plan predicts infeasible is refused:
// the folder gets config.json and summary.json (status "refused", the plan), exit 5.
// -1 to go on (the plan feasible, kept in `kept` for the run's summary, or not asked for),
// else the exit code (message printed).
int RefuseInfeasible(const RigOptions& opt, const RigChoices& c, const Scenario& scenario,
                     const nlohmann::json& resolved, std::optional<nlohmann::json>& kept) {
  if (!RefusesInfeasible(RealArm(c), opt.allow_infeasible, opt.require_feasible)) return -1;
  const double wall_start = Now();
  PlanGate plan;
  try {
    plan = PlanBeforeMotion(scenario, opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir, opt.plan_max_seconds,
                            [&](const std::string& line) {
                              if (!opt.quiet) std::cerr << "[" << scenario.name << "] " << line << "\n";
                            });
  } catch (const std::exception& e) {
    return Refuse(std::string("the plan before motion failed: ") + e.what(), 3);
  }
  if (plan.feasible) {
    kept = std::move(plan.plan);
    return -1;
  }
  const std::string why = plan.refusal + (RealArm(c) ? " (a real arm; --allow-infeasible to run it anyway)"
                                                     : " (--require-feasible)");
  const fs::path out(opt.out);
  const io::OutputFolder folder{"softservo rig", "run", "use --overwrite", {"timeseries.csv", "config.json"}};
  if (const int code = io::PrepareOutputFolder(folder, out, opt.overwrite); code != 0) return code;
  try {
    LoopResult r;
    r.status = RunStatus::kRefused;
    r.reason = why;
    nlohmann::json s = io::SummaryJson(r, Now() - wall_start, 0.0, scenario.seed, io::Sha256Hex(resolved.dump()),
                                       SoftservoVersion());
    s["scenario"] = scenario.name;
    s["plan"] = plan.plan;
    io::WriteFileAtomic((out / "config.json").string(), resolved.dump(2) + "\n");
    io::WriteFileAtomic((out / "summary.json").string(), s.dump(2) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "softservo rig: " << e.what() << "\n";
  }
  std::cerr << "softservo rig: " << why << "; the arm was not moved\n";
  return kInfeasibleExit;
}

int RunRig(const RigOptions& opt) {
  RigChoices choices;
  if (const int code = CheckOptions(opt, choices); code != 0) return code;
  nlohmann::json resolved;
  bool box_given = false;
  std::optional<Scenario> loaded = LoadRigScenario(opt, choices, resolved, box_given);
  if (!loaded) return 2;

  std::optional<io::Calibration> calibration;
  if (!opt.calibration.empty()) {
    try {
      calibration = io::ReadCalibrationFile(opt.calibration);
    } catch (const std::exception& e) {
      std::cerr << "softservo rig: --calibration: " << e.what() << "; nothing written\n";
      return 2;
    }
  }
  if (const int code = CheckRealArmCalibration(choices, calibration); code != 0) return code;
  // what the chosen camera reads of the parts (a RealSense's options and the scenario's size and rate)
  devices::Parts camera_parts;
  camera_parts.realsense = RealSenseOptionsOf(opt, *loaded);
  if (const std::string why = devices::CheckParts(choices.camera, camera_parts); !why.empty()) return Refuse(why, 2);
  if (RealArm(choices) && !box_given)
    return Refuse("--arm " + std::string(choices.arm.entry->name) + ": the scenario states no workspace box (expected /robot/workspace_min_mm and "
                  "/robot/workspace_max_mm [mm, table frame] around the object, got the unbounded default): a real arm "
                  "moves only inside a box the lab chose",
                  kRefused);
  std::optional<nlohmann::json> plan;  // the plan before motion, when one was made
  if (const int code = RefuseInfeasible(opt, choices, *loaded, resolved, plan); code >= 0) return code;
  if (const int code = CheckBuild(choices); code != 0) return code;
  if (!opt.record.empty() && choices.camera.from(Source::kLab)) {
    if (const std::string why = RecordRefusal(*loaded, opt.record); !why.empty()) {
      std::cerr << "softservo rig: " << why << "; nothing written\n";
      return 2;
    }
  }
  std::unique_ptr<rig::SessionReader> session;
  if (choices.camera.from(Source::kRecorded)) {
    try {
      session = std::make_unique<rig::SessionReader>(choices.camera.argument);
      session->Validate();
    } catch (const rig::SessionError& e) {
      std::cerr << "softservo rig: --camera: bad session (nothing written): " << e.what() << "\n";
      return 2;
    }
  }
  const fs::path out(opt.out);
  const io::OutputFolder folder{"softservo rig", "run", "use --overwrite", {"timeseries.csv", "config.json"}};
  if (const int code = io::PrepareOutputFolder(folder, out, opt.overwrite); code != 0) return code;
  const double wall_start = Now();
  // a summary of a run that ends before its loop (an error, a refusal, a signal during setup)
  auto end_summary = [&](RunStatus status, const std::string& reason) {
    LoopResult r;
    r.status = status;
    r.reason = reason;
    nlohmann::json s = io::SummaryJson(r, Now() - wall_start, 0.0, loaded->seed, io::Sha256Hex(resolved.dump()),
                                       SoftservoVersion());
    s["scenario"] = loaded->name;
    if (plan) s["plan"] = *plan;
    io::WriteFileAtomic((out / "summary.json").string(), s.dump(2) + "\n");
  };
  signals::SetStopAction([&](int sig) {  // (until the loop starts; the arm has not moved)
    const std::string reason = std::string("interrupted by ") + signals::StopSignalName(sig) + " during setup";
    end_summary(RunStatus::kKilled, reason);
    std::cerr << "\nsoftservo rig: " << reason << "\n";
  });
  int code = 0;
  try {
    io::WriteFileAtomic((out / "config.json").string(), resolved.dump(2) + "\n");
    code = RunRigExperiment(opt, choices, *loaded, calibration, box_given, std::move(session), out, resolved, wall_start,
                            plan ? &*plan : nullptr);
  } catch (const std::exception& e) {
    signals::ClearStopAction();
    const bool refused = dynamic_cast<const RigRefusal*>(&e) != nullptr;
    const std::string reason = std::string(refused ? "refused: " : "") + e.what();
    try {
      end_summary(RunStatus::kError, reason);
    } catch (const std::exception& w) {
      std::cerr << "softservo rig: " << w.what() << "\n";
    }
    std::cerr << "softservo rig: " << reason << "\n";
    code = refused ? kRefused : 3;
  }
  signals::ClearStopAction();
  return code;
}

void AddRigCommand(CLI::App& app) {
  auto opt = std::make_shared<RigOptions>();
  CLI::App* c = app.add_subcommand("rig", "Run a scenario on a rig (arm, RGB-D camera, force sensor) through the "
                                          "safety layer; --camera virtual closes the loop on the simulated object");
  c->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
  c->add_option("--out,-o", opt->out, "Output folder")->required();
  c->add_option("--arm", opt->arm, "The arm: " + devices::Help(devices::Arms()));
  c->add_option("--camera", opt->camera, "The camera: " + devices::Help(devices::Cameras()));
  c->add_option("--force", opt->force, "The force sensor: " + devices::Help(devices::Forces()) +
                                           " (default: the camera's own, virtual or the session's)");
  c->add_option("--force-counts", opt->force_counts, "The Net F/T's counts per N and per N m, CPF:CPT (default: read "
                                                     "from the sensor's netftapi2.xml)");
  c->add_option("--max-preload", opt->max_preload_n, "Refuse to start when the Net F/T's start tare finds more "
                                                     "than this |F| [N]: a contact preload the tare would hide")
      ->check(CLI::Range(0.0, 1e3));
  c->add_option("--force-http-port", opt->force_http_port, "The Net F/T's web server port (netftapi2.xml)")
      ->check(CLI::Range(1, 65535));
  c->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  c->add_option("--calibration", opt->calibration, "Calibration file (softservo calibrate's X_bc, with X_b_table and X_e_tip on a real arm; required with --arm viper850)");
  c->add_option("--record", opt->record, "Store every frame the rig grabs, with its tip, force and command, in this session folder (softservo replay and rig --camera SESSION read it)");
  c->add_option("--desired-mm", opt->desired_mm, "An absolute desired point X Y Z [mm] in the table frame: sets "
                                                 "/task/desired_mm, checked as that key is (default: the scenario's, "
                                                 "else the first valid observed feature - /task/initial_error_mm)")
      ->expected(3);
  c->add_option("--realsense-serial", opt->realsense_serial, "--camera realsense: the device's serial number "
                                                             "(default: the first found)");
  c->add_option("--realsense-preset", opt->realsense_preset, "--camera realsense: the depth sensor's visual preset: "
                                                             "custom, default, hand, high-accuracy, high-density or "
                                                             "medium-density (a D435's; default: as set)");
  c->add_option("--realsense-warmup", opt->realsense_warmup, "--camera realsense: framesets discarded after start "
                                                             "(auto-exposure settling)");
  c->add_flag("--dry-run", opt->dry_run, "Run everything but send zero velocity");
  c->add_flag("--confirm-limits", opt->confirm_limits,
              "Print the limits before motion and ask on a terminal (always with --arm viper850); without a terminal "
              "(stdin), the flag is the confirmation, which --arm viper850 then needs");
  c->add_option("--workspace-margin-mm", opt->workspace_margin_mm,
                "A scenario without /robot/workspace_min_mm, workspace_max_mm (simulated arms only): the tip's box is "
                "the start +- this [mm] (down to 10 mm below the floor)")
      ->check(CLI::Range(1.0, 1000.0));
  c->add_option("--watchdog-frames", opt->watchdog_frames, "Stop the arm when no command arrives within this many "
                                                           "frames")
      ->check(CLI::Range(1, 1000));
  c->add_option("--watchdog-floor", opt->watchdog_floor_s, "With an arm that does not move in wall time (kinematic): "
                                                           "the watchdog waits at least this long [s]")
      ->check(CLI::Range(0.0, 3600.0));
  c->add_option("--force-cutoff", opt->force_cutoff_n, "Stop the arm above this force [N] (0: /loop/force_limit_n)")
      ->check(CLI::Range(0.0, 1e4));
  c->add_option("--overrun-frames", opt->overrun_frames, "With an arm that moves in wall time: stop the arm after "
                                                         "this many frames in a row slower than the frame period")
      ->check(CLI::Range(1, 100000));
  c->add_option("--force-timeout", opt->force_timeout_s, "Stop the arm when the force reading is older [s]")
      ->check(CLI::Range(0.001, 60.0));
  c->add_option("--joint-margin", opt->joint_margin_deg, "Stop a joint this close to its limits [deg]")
      ->check(CLI::Range(0.0, 90.0));
  c->add_option("--wrist-slow-deg", opt->wrist_slow_deg, "Slow the arm when the wrist joint (the Viper 850's q5) comes "
                                                         "within this of its singularity, 0 or 180 deg [deg]; a start "
                                                         "within it is refused")
      ->check(CLI::Range(0.5, 90.0));
  c->add_option("--wrist-stop-deg", opt->wrist_stop_deg, "Stop the arm when the wrist joint comes within this of its "
                                                         "singularity [deg] (below --wrist-slow-deg)")
      ->check(CLI::Range(0.5, 90.0));
  c->add_option("--joint-limit", opt->joint_limits, "Narrow a joint's limits: J:MIN:MAX (joint 1-6, degrees; "
                                                    "repeatable)");
  c->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  c->add_option("--threads", opt->threads, "Worker threads inside a frame (0 = the CPUs this process may use)")
      ->check(CLI::Range(0, 256));
  CLI::Option* allow = c->add_flag("--allow-infeasible", opt->allow_infeasible,
                                   "A real arm: run a task the plan predicts infeasible (by default refused before "
                                   "motion, exit 5)");
  c->add_flag("--require-feasible", opt->require_feasible,
              "Any arm: plan the task first and refuse it, before motion, when the plan predicts it infeasible (exit "
              "5; a real arm does so by default)")
      ->excludes(allow);
  c->add_option("--plan-max-seconds", opt->plan_max_seconds,
                "The plan's time budget in seconds (as `softservo plan --max-seconds`; default 60, 0: none)")
      ->check(CLI::Range(0.0, 1e6));
  c->add_flag("--overwrite", opt->overwrite, "Replace a run already in --out");
  c->add_flag("--quiet,-q", opt->quiet, "No progress output");
  c->callback([opt] {
    const int code = RunRig(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

#include "tools/rig_command.h"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "rig/rig_backend.h"
#include "rig/signals.h"
#include "rig/virtual_rig.h"
#include "sim/experiment.h"
#include "sim/virtual_camera.h"
#include "tools/io/calibration_file.h"
#include "tools/io/digest.h"
#include "tools/io/json_reader.h"
#include "tools/io/output_folder.h"
#include "tools/io/run_output.h"
#include "tools/scenario.h"
#include "tools/test_seams.h"
#include "tools/version.h"
#ifdef SOFTSERVO_HAVE_VISP
#include "rig/netft_force.h"
#include "rig/visp_arms.h"
#endif
#ifdef SOFTSERVO_HAVE_REALSENSE
#include "rig/realsense_frames.h"
#endif

namespace softservo {
namespace {

namespace fs = std::filesystem;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

constexpr int kRefused = 4;
constexpr double kStickLength = 0.25;  // [m] the simulated arms' stick (the virtual camera draws 0.25 m)

bool RealArm(const RigOptions& o) { return o.arm == "viper850"; }

// The combinations this build can run, before anything is read: 0, or the exit code
// (message printed).
int CheckOptions(const RigOptions& o) {
  auto bad = [](const std::string& message, int code = 2) {
    std::cerr << "softservo rig: " << message << "; nothing written\n";
    return code;
  };
  if (o.arm != "kinematic" && o.arm != "viper850-sim" && o.arm != "viper850")
    return bad("--arm: expected kinematic, viper850-sim or viper850, got '" + o.arm + "'");
#ifndef SOFTSERVO_HAVE_VISP
  return bad("--arm " + o.arm + ": this build has no ViSP (install libvisp-dev and reconfigure)");
#endif
  if (RealArm(o) && (o.calibration.empty() || !o.confirm_limits))
    return bad("--arm viper850 moves a real robot: it needs --calibration FILE and --confirm-limits (check the "
               "workspace box, speed and force limits first; --dry-run sends zero velocity)",
               kRefused);
#ifdef SOFTSERVO_HAVE_VISP
  if (RealArm(o) && !rig::Viper850DriverBuilt())
    return bad("--arm viper850: this build has no vpRobotViper850 (ViSP without VISP_HAVE_VIPER850; README.md, \"On "
               "a real rig\")",
               kRefused);
#endif
  const bool session = o.camera != "virtual" && o.camera != "realsense";
  if (session)
    return bad("--camera " + o.camera + ": recorded sessions are replayed by `softservo replay` (issue 14, item 6); "
               "not in this build");
#ifndef SOFTSERVO_HAVE_REALSENSE
  if (o.camera == "realsense")
    return bad("--camera realsense: this build has no librealsense2 (README.md, \"On a real rig\")");
#endif
  if (o.camera != "virtual" && (o.force.empty() || o.force == "virtual"))
    return bad("--force virtual needs --camera virtual (the virtual sensor reads the simulated object); give "
               "--force netft:ADDR");
  if (!o.force.empty() && o.force != "virtual" && o.force.rfind("netft:", 0) != 0)
    return bad("--force: expected virtual or netft:HOST[:PORT], got '" + o.force + "'");
  if (!o.record.empty())
    return bad("--record " + o.record + ": recording sessions is issue 14, item 6; not in this build");
  if (!o.workspace.empty() && o.workspace.size() != 6)
    return bad("--workspace: expected 6 numbers x0 y0 z0 x1 y1 z1 [m], got " + std::to_string(o.workspace.size()));
  return 0;
}

std::optional<Scenario> LoadRigScenario(const RigOptions& opt, nlohmann::json& resolved) {
  try {
    nlohmann::json doc = io::LoadJsonWithBase(opt.scenario);
    io::ApplyOverrides(doc, opt.overrides);
    if (opt.camera == "virtual") io::ApplyOverrides(doc, {"/sensing=camera"});
    return ParseScenario(doc, opt.scenario, &resolved);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo rig: invalid scenario or calibration (nothing written):\n" << e.what() << "\n";
    return std::nullopt;
  }
}

// The parts of one rig run and what owns them.
struct Rig {
  std::optional<io::Calibration> calibration;
  std::unique_ptr<rig::Arm> arm;
  std::unique_ptr<rig::FrameSource> frames;
  std::unique_ptr<rig::ForceSource> force;
  std::unique_ptr<CameraSensing> sensing;
  rig::RigHooks hooks;
  Eigen::Vector3d start_tip = Eigen::Vector3d::Zero();
};

#ifdef SOFTSERVO_HAVE_VISP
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

std::unique_ptr<rig::Arm> MakeArm(const RigOptions& opt, const Rig& rig, const Eigen::Vector3d& tip,
                                  const Eigen::Vector3d& stick) {
  rig::ArmMount mount = rig::PlaceViper850(tip, stick, kStickLength);
  if (rig.calibration) {  // on a rig: the robot where the calibration puts it, its own stick
    if (rig.calibration->X_b_table) mount.X_b_ref = rig.calibration->X_b_table->inverse();
    if (rig.calibration->X_e_tip) mount.eMc = *rig.calibration->X_e_tip;
  }
  mount.joint_limits = JointRanges(opt);
  std::unique_ptr<rig::Arm> arm = opt.arm == "kinematic"      ? rig::MakeKinematicArm(mount)
                                  : opt.arm == "viper850-sim" ? rig::MakeViperSimArm(mount)
                                                              : rig::MakeViper850Arm(mount);
  return test_seams::WrapArmForRigTestFault(std::move(arm));
}
#endif

// The arm, the camera, the force sensor and the sensing of a run (exp: the experiment
// built for the scenario; its world is the simulated object of --camera virtual).
Rig MakeRig(const RigOptions& opt, const Scenario& scenario, Experiment& exp,
            const std::optional<io::Calibration>& calibration) {
  Rig rig;
  rig.calibration = calibration;
  const sim::CameraSceneStyle style;
  sim::SimCamera* camera = opt.camera == "virtual" ? &rig::WorldSimCamera(*exp.world) : nullptr;
  const Eigen::Vector3d stick = camera ? camera->stick_direction() : Eigen::Vector3d::UnitZ();
#ifdef SOFTSERVO_HAVE_VISP
  rig.arm = MakeArm(opt, rig, exp.world->ToolTip(), stick);
#endif
  rig.start_tip = rig.arm->TipPosition();
  CameraIntrinsics intrinsics = scenario.camera.intrinsics;
  Eigen::Isometry3d X_bc_est = camera ? camera->sensing().X_bc_est() : Eigen::Isometry3d::Identity();
  if (rig.calibration) X_bc_est = rig.calibration->CameraInTable();
  if (camera) {
    rig.frames = std::make_unique<rig::VirtualFrames>(*exp.world, *camera, *rig.arm);
    rig.hooks = rig::VirtualRigHooks(*exp.world, *camera);
  }
#ifdef SOFTSERVO_HAVE_REALSENSE
  if (opt.camera == "realsense") rig.frames = rig::MakeRealSenseFrames({});
#endif
  intrinsics = rig.frames->Intrinsics();
  rig.sensing = std::make_unique<CameraSensing>(intrinsics, X_bc_est, CameraPerceptionConfig(), style.stick_radius_m);
  if (rig.calibration) exp.setup.correspond = MakeCameraCorrection(exp.coarse_mesh, X_bc_est, intrinsics, {});
  if (opt.force.empty() || opt.force == "virtual") {
    rig.force = std::make_unique<rig::VirtualForce>(*exp.world);
  } else {
#ifdef SOFTSERVO_HAVE_VISP
    rig.force = std::make_unique<rig::NetFtForce>(*rig::ParseNetFtSpec(opt.force));
    std::string why;
    if (!rig.force->Bias(&why)) throw std::runtime_error(why);
#endif
  }
  return rig;
}

rig::SafetyLimits Limits(const RigOptions& opt, const Scenario& scenario, const Rig& rig) {
  rig::SafetyLimits l;
  l.tool = scenario.robot;
  if (opt.workspace.size() == 6) {
    l.box_min = {opt.workspace[0], opt.workspace[1], opt.workspace[2]};
    l.box_max = {opt.workspace[3], opt.workspace[4], opt.workspace[5]};
  } else {  // the margin around the start (z: from below the floor, if it is higher)
    const Eigen::Vector3d m = Eigen::Vector3d::Constant(opt.workspace_margin_m);
    l.box_min = rig.start_tip - m;
    l.box_max = rig.start_tip + m;
    if (std::isfinite(l.tool.min_tip_z)) l.box_min.z() = std::min(l.box_min.z(), l.tool.min_tip_z - 0.01);
  }
  l.joint_margin_rad = opt.joint_margin_deg * M_PI / 180;
  l.force_cutoff_n = opt.force_cutoff_n > 0 ? opt.force_cutoff_n : scenario.loop.force_limit;
  l.force_timeout_s = opt.force_timeout_s;
  l.watchdog_frames = opt.watchdog_frames;
  l.watchdog_floor_simulated_s = opt.watchdog_floor_s;
  l.dry_run = opt.dry_run;
  return l;
}

nlohmann::json Vec(const Eigen::Vector3d& v, double scale = 1.0) { return {scale * v.x(), scale * v.y(), scale * v.z()}; }

// summary.json's "rig": the parts, the limits, the stop and what was commanded last.
nlohmann::json RigSummary(const RigOptions& opt, const Rig& rig, const rig::RigBackend& backend,
                          const rig::SafetyLimits& l, double watchdog_s) {
  const rig::SafetyStop stop = backend.stop();
  const rig::RigStats& st = backend.stats();
  return {{"arm", rig.arm->Name()},
          {"camera", rig.frames->Name()},
          {"force", rig.force->Name()},
          {"dry_run", opt.dry_run},
          {"calibration_file", rig.calibration ? rig.calibration->path : ""},
          {"camera_eye_mm", Vec(rig.sensing->X_bc_est().translation(), 1e3)},
          {"safety_stop", stop ? rig::SafetyStopName(stop.kind) : ""},
          {"safety_reason", stop.reason},
          {"last_command_mm_per_s", Vec(rig.arm->LastCommand(), 1e3)},
          {"start_tip_mm", Vec(rig.start_tip, 1e3)},
          {"end_tip_mm", Vec(rig.arm->TipPosition(), 1e3)},
          {"frames_grabbed", st.frames_grabbed},
          {"grab_timeouts", st.grab_timeouts},
          {"commands_sent", st.commands_sent},
          {"max_speed_sent_mm_per_s", 1e3 * st.max_speed_sent},
          {"limits",
           {{"v_max_mm_per_s", 1e3 * l.tool.v_max},
            {"a_max_mm_per_s2", 1e3 * l.tool.a_max},
            {"min_tip_height_mm", 1e3 * l.tool.min_tip_z},
            {"box_min_mm", Vec(l.box_min, 1e3)},
            {"box_max_mm", Vec(l.box_max, 1e3)},
            {"joint_margin_deg", l.joint_margin_rad * 180 / M_PI},
            {"force_cutoff_n", l.force_cutoff_n},
            {"force_timeout_s", l.force_timeout_s},
            {"watchdog_frames", l.watchdog_frames},
            {"watchdog_s", watchdog_s}}}};
}

LoopResult RunRigLoop(const RigOptions& opt, const Scenario& scenario, Experiment& exp, rig::RigBackend& backend) {
  const bool tty = isatty(STDERR_FILENO);
  int frames = 0;
  auto on_frame = [&](const FrameRecord& f) {
    ++frames;
    const int every = tty ? 3 : 150;
    if (!opt.quiet && frames % every == 0) {
      char line[160];
      std::snprintf(line, sizeof line, "t = %6.2f s  |e| = %7.2f mm  |F| = %6.2f N  |v| = %5.1f mm/s", f.t,
                    1e3 * f.error.norm(), f.force_n, 1e3 * f.velocity.norm());
      if (tty) std::cerr << "\r" << line << std::flush;
      else std::cerr << "[" << scenario.name << " rig] " << line << "\n";
    }
    test_seams::RigFrameTestFault(frames);
    return true;  // a signal stops the arm and the run through the backend (safety_stop)
  };
  LoopResult result = RunClosedLoop(scenario.loop, exp.setup, backend, Now, on_frame);
  if (tty && !opt.quiet) std::cerr << "\n";
  return result;
}

// Builds the experiment and the rig, runs the loop, stops the arm, writes the files.
int RunRigExperiment(const RigOptions& opt, Scenario& scenario, const std::optional<io::Calibration>& calibration,
                     const fs::path& out, const nlohmann::json& resolved, double wall_start) {
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << " rig] " << line << "\n";
  };
  scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
  Experiment exp = BuildExperiment(scenario, opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir, log);
  exp.world->SetThreads(scenario.loop.threads);
  rig::ClearStopSignal();
  rig::InstallStopSignals();
  Rig rig = MakeRig(opt, scenario, exp, calibration);
  const rig::SafetyLimits limits = Limits(opt, scenario, rig);
  rig::RigBackend backend({rig.arm.get(), rig.frames.get(), rig.force.get(), rig.sensing.get()}, limits,
                          scenario.loop.frame_dt, rig.hooks);
  log("arm " + rig.arm->Name() + ", camera " + rig.frames->Name() + ", force " + rig.force->Name() +
      (opt.dry_run ? " (dry run: zero velocity)" : ""));
  const double loop_start = Now();
  LoopResult result = RunRigLoop(opt, scenario, exp, backend);
  backend.Shutdown();  // zero velocity and STATE_STOP before anything is written
  const double loop_wall = Now() - loop_start;
  const int signal = rig::PendingStopSignal();
  rig::RestoreStopSignals();
  const double simulated = result.frames.size() * scenario.loop.frame_dt;
  nlohmann::json summary = io::SummaryJson(result, loop_wall, simulated, scenario.seed, io::Sha256Hex(resolved.dump()),
                                           SoftservoVersion());
  summary["scenario"] = scenario.name;
  summary["controller"] = ControllerName(scenario.loop.controller);
  summary["setup_wall_s"] = loop_start - wall_start;
  summary["threads"] = scenario.loop.threads;
  summary["model"] = exp.info;
  summary["rig"] = RigSummary(opt, rig, backend, limits, rig::WatchdogPeriod(limits, *rig.arm, scenario.loop.frame_dt));
  io::WriteFileAtomic((out / "timeseries.csv").string(), io::TimeseriesCsv(result));
  io::WriteFileAtomic((out / "summary.json").string(), summary.dump(2) + "\n");
  if (!opt.quiet)
    std::printf("%-22s %-11s final |e| %7.3f mm  max |F| %6.2f N  (%zu frames)\n  %s\n", scenario.name.c_str(),
                RunStatusName(result.status), 1e3 * result.final_error, result.max_force_n, result.frames.size(),
                result.reason.c_str());
  return signal != 0 ? 128 + signal : 0;
}

}  // namespace

int RunRig(const RigOptions& opt) {
  if (const int code = CheckOptions(opt); code != 0) return code;
  nlohmann::json resolved;
  std::optional<Scenario> loaded = LoadRigScenario(opt, resolved);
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
  const fs::path out(opt.out);
  const io::OutputFolder folder{"softservo rig", "run", "use --overwrite", {"timeseries.csv", "config.json"}};
  if (const int code = io::PrepareOutputFolder(folder, out, opt.overwrite); code != 0) return code;
  const double wall_start = Now();
  try {
    io::WriteFileAtomic((out / "config.json").string(), resolved.dump(2) + "\n");
    return RunRigExperiment(opt, *loaded, calibration, out, resolved, wall_start);
  } catch (const std::exception& e) {
    LoopResult r;
    r.reason = e.what();
    nlohmann::json s = io::SummaryJson(r, Now() - wall_start, 0.0, loaded->seed, io::Sha256Hex(resolved.dump()),
                                       SoftservoVersion());
    s["scenario"] = loaded->name;
    io::WriteFileAtomic((out / "summary.json").string(), s.dump(2) + "\n");
    std::cerr << "softservo rig: " << e.what() << "\n";
    return 3;
  }
}

void AddRigCommand(CLI::App& app) {
  auto opt = std::make_shared<RigOptions>();
  CLI::App* c = app.add_subcommand("rig", "Run a scenario on a rig (arm, RGB-D camera, force sensor) through the "
                                          "safety layer; --camera virtual closes the loop on the simulated object");
  c->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
  c->add_option("--out,-o", opt->out, "Output folder")->required();
  c->add_option("--arm", opt->arm, "kinematic (vpViper850 model, deterministic), viper850-sim (ViSP's simulator, "
                                   "real time) or viper850 (the robot)");
  c->add_option("--camera", opt->camera, "virtual (renders the simulated object at the arm's tip), realsense, or a "
                                         "recorded session's folder");
  c->add_option("--force", opt->force, "virtual (with --camera virtual: the default) or netft:HOST[:PORT]");
  c->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  c->add_option("--calibration", opt->calibration, "Calibration file (softservo calibrate's X_bc, with X_b_table and X_e_tip on a real arm; required with --arm viper850)");
  c->add_option("--record", opt->record, "Store every frame in this session folder (issue 14, item 6)");
  c->add_flag("--dry-run", opt->dry_run, "Run everything but send zero velocity");
  c->add_flag("--confirm-limits", opt->confirm_limits, "Confirm the safety limits (required with --arm viper850)");
  c->add_option("--workspace", opt->workspace, "The tip's box in the table frame: x0 y0 z0 x1 y1 z1 [m] "
                                               "(default: 150 mm around the start, down to the floor)")
      ->expected(6);
  c->add_option("--workspace-margin", opt->workspace_margin_m, "Without --workspace: the box is the start +- this "
                                                               "[m] (down to 10 mm below the floor)")
      ->check(CLI::Range(0.0, 2.0));
  c->add_option("--watchdog-frames", opt->watchdog_frames, "Stop the arm when no command arrives within this many "
                                                           "frames")
      ->check(CLI::Range(1, 1000));
  c->add_option("--watchdog-floor", opt->watchdog_floor_s, "With an arm that does not move in wall time (kinematic): "
                                                           "the watchdog waits at least this long [s]")
      ->check(CLI::Range(0.0, 3600.0));
  c->add_option("--force-cutoff", opt->force_cutoff_n, "Stop the arm above this force [N] (0: /loop/force_limit_n)")
      ->check(CLI::Range(0.0, 1e4));
  c->add_option("--force-timeout", opt->force_timeout_s, "Stop the arm when the force reading is older [s]")
      ->check(CLI::Range(0.001, 60.0));
  c->add_option("--joint-margin", opt->joint_margin_deg, "Stop a joint this close to its limits [deg]")
      ->check(CLI::Range(0.0, 90.0));
  c->add_option("--joint-limit", opt->joint_limits, "Narrow a joint's limits: J:MIN:MAX (joint 1-6, degrees; "
                                                    "repeatable)");
  c->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  c->add_option("--threads", opt->threads, "Worker threads inside a frame (0 = the CPUs this process may use)")
      ->check(CLI::Range(0, 256));
  c->add_flag("--overwrite", opt->overwrite, "Replace a run already in --out");
  c->add_flag("--quiet,-q", opt->quiet, "No progress output");
  c->callback([opt] {
    const int code = RunRig(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

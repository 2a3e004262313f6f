// `softservo rig SCENARIO --arm viper850|viper850-sim|kinematic
//                 --camera realsense|virtual|SESSION --force netft:ADDR|virtual --out DIR
//                 [--set /pointer=value ...] [--dry-run] [--confirm-limits]
//                 [--calibration FILE] [--record SESSION]`
// The real-rig validation mode: the loop of `softservo run` against the rig's arm, camera
// and force sensor (the device interfaces of core/devices/: rig/'s drivers, a recorded
// session, or the virtual lab of sim/virtual_lab.h), through the safety layer
// (rig/safety.h). The task comes from what the rig sees (tools/rig_command.cc).
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "rig/realsense_options.h"
#include "rig/safety.h"

namespace softservo {

struct RigOptions {
  std::string scenario;
  std::string out;
  std::vector<std::string> overrides;  // --set /pointer=value
  std::string cache_dir;
  std::string arm = "kinematic";     // kinematic | viper850-sim | viper850
  std::string camera = "virtual";    // virtual | realsense | a recorded session's folder
  std::string force;                 // netft:ADDR[:PORT] | virtual; empty: virtual with --camera virtual, the
                                     // session's recorded force with --camera SESSION
  std::string force_counts;          // CPF:CPT of the Net F/T; empty: read from its netftapi2.xml
  int force_http_port = 80;          // the Net F/T's web server
  double max_preload_n = 2;          // [N] refuse to start when the Net F/T's start tare finds a larger |F|
  std::string calibration;           // calibration file (required with a real arm)
  std::string record;                // --record SESSION: store every frame grabbed
  // --camera realsense (rig/realsense_options.h; its size and rate are the scenario's
  // /camera/width_px, height_px and /frame_rate_hz)
  std::string realsense_serial;      // the device's serial number; "": the first found
  std::string realsense_preset;      // a D400 visual preset; "": the device's own
  int realsense_warmup = rig::RealSenseOptions{}.warmup_frames;  // framesets discarded after start
  std::vector<double> desired_mm;    // [mm] an absolute desired point (table frame): sets /task/desired_mm;
                                     // empty: the scenario's (else the first valid observed feature - e(0))
  bool dry_run = false;              // everything runs, zero velocity is sent
  bool confirm_limits = false;       // required with a real arm
  bool overwrite = false;
  bool quiet = false;
  int threads = 0;
  // safety (rig/safety.h's SafetyLimits; the scenario's /robot and /loop give the rest)
  int watchdog_frames = 10;          // stop when no command arrives within this many frames
  double watchdog_floor_s = 10;      // [s] ... but not sooner than this with an arm that does not move in wall time
  double force_cutoff_n = 0;         // [N] hard stop above this; 0: the scenario's /loop/force_limit_n
  double force_timeout_s = 0.25;     // [s] a force reading older than this stops the arm
  int overrun_frames = 5;            // wall-time arms: this many frames in a row slower than frame_dt stop the arm
  double joint_margin_deg = 5;       // [deg] a joint this close to a limit stops the arm
  // [deg] the wrist joint's margins from its singularity (rig/safety.h): slowed within
  // wrist_slow_deg (a start within it refused), stopped within wrist_stop_deg (< slow)
  double wrist_slow_deg = rig::kWristSlowDegDefault, wrist_stop_deg = rig::kWristStopDegDefault;
  std::vector<std::string> joint_limits;  // J:MIN:MAX [deg]: narrower limits (the operator's)
  // the tip's box is the scenario's /robot/workspace_min_mm, workspace_max_mm; a scenario
  // without them (a simulated arm only): the start +- this [mm] (z: down to the floor)
  double workspace_margin_mm = 150;
  // the plan before motion (tools/plan_command.h): a real arm refuses a task the plan
  // predicts infeasible unless allow_infeasible; require_feasible asks it of any arm
  bool allow_infeasible = false;
  bool require_feasible = false;
  double plan_max_seconds = 60;  // [s] the plan's budget; <= 0: none
};

// Exit codes as `softservo run` (0, 2 bad input, 3 setup failed, 128 + the signal when
// stopped by one: the summary says `killed`),
// and 4 when the rig refuses to start (a real arm without --calibration, without
// --confirm-limits off a terminal, with a virtual camera or force, a recorded session's
// frames or $SOFTSERVO_TEST_RIG_FAULT, a calibration without X_b_table / X_e_tip or a
// scenario without a workspace box for a real arm; a box beyond the arm's reach or
// without the start tip; limits not confirmed on a terminal; the arm's start tip farther
// than 10 mm from the coarse model's surface; the first valid frame's marker or table
// beyond their tolerances of the model's feature and the table frame, rig/sight_check.h);
// 5 (kInfeasibleExit) when the plan predicts the task infeasible (a real arm unless
// --allow-infeasible, any arm with --require-feasible): summary.json status "refused",
// before any device is opened.
int RunRig(const RigOptions& options);

void AddRigCommand(CLI::App& app);

}  // namespace softservo

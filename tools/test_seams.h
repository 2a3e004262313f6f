// Test seams: behaviour that exists only for the test suite, in one place, named as such.
// Each is inert unless its environment variable is set; tests/tools/*.sh set them.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "core/devices/arm.h"

namespace softservo::test_seams {

// $SOFTSERVO_TEST_CRASH_RUN=<run_id>: a `softservo run` whose --out folder is named
// <run_id> aborts (SIGABRT, no summary) here, as a crash would. Called right after
// config.json is written. Used by tests/tools/sweep_test.sh and slurm_cluster.sh to check
// that a sweep records a crashed run as such and goes on (docs/sweep.md, "Test hook").
void CrashRunIfRequested(const std::filesystem::path& run_out);

// $SOFTSERVO_TEST_RIG_FAULT=<kind>@<step> (`softservo rig`, after each frame;
// `softservo calibrate --capture`, after each command of its motion; tests/tools/rig_test.sh,
// calibrate_guards_test.sh):
//   stall@N    the caller stalls for 4 s after step N (the watchdog must stop the arm);
//   driver@N   the arm's driver throws from its Nth command on (a lost link);
//   hang@N     the arm's position reads never return after step N (its stop still works);
//   slow@N     every step from step N on takes 2 dt longer (a frame overrun);
//   sigint@N, sigterm@N, sighup@N, sigtstp@N   the process sends itself that signal after
//              step N.
// Confined to the simulated arms: the one place arms are made (tools/devices.h, MakeArm)
// wraps an arm with WrapSimulatedArmForTestFault only when its registry entry is not real
// hardware, and refuses a real arm while the variable is set.
std::string RigTestFaultSpec();  // the variable's value ("" when unset)
std::unique_ptr<Arm> WrapSimulatedArmForTestFault(std::unique_ptr<Arm> arm);
void RigFrameTestFault(int steps_done, double dt);

// $SOFTSERVO_TEST_JOG=FILE (`softservo calibrate --table-points` / `--pivot` on an arm,
// tests/tools/calibrate_poses_test.sh): the operator's jog of a simulated arm between the
// poses the command reads. FILE is {"moves": [{"move_mm": [x, y, z], "turn_deg": [x, y, z],
// "about_mm": [x, y, z]}, ...]} (each key optional, default zeros): before the command
// asks for pose k, the arm is driven to its start pose X0 turned by the rotation vector
// turn_deg (base frame) about the point about_mm of X0's frame (the flange: a stick's tip
// held on a pivot) and moved by move_mm (base frame) — by the seam's own velocity commands
// on the arm, as a pendant would; the command itself only reads poses. Confined as the
// faults are: MakeArm (tools/devices.h) gives an arm made to read poses only
// (ArmMount::read_only) the motion back only when it is simulated, wrapped so that the
// command still cannot move it; a real arm is refused while the variable is set.
std::string TestJogSpec();  // the variable's value ("" when unset)
std::unique_ptr<Arm> WrapSimulatedArmForTestJog(std::unique_ptr<Arm> arm);
// Drives a wrapped arm to the move for pose `pose_index` (0-based), if FILE has one; does
// nothing to any other arm. Throws ArmError (a bad FILE, a pose not reached).
void JogBeforePose(Arm& arm, int pose_index);

}  // namespace softservo::test_seams

// `softservo calibrate --table-points FILE --out calib.json` and `calibrate --pivot FILE
// --out calib.json`: the table frame X_b_table from three touched table points and the
// stick's tip X_e_tip from a pivot (rig/tool_calibration.h), each merged into calib.json
// (io::MergeCalibrationFile: the file's other entries stay). No ViSP needed.
//
// On the arm (no FILE, `--arm NAME`, docs/commands.md#calibrate-live): the flange poses
// are read from the arm (the device registry, tools/devices.h) each time the operator
// presses Enter on a terminal, while they jog it (pendant, free-drive); the arm is made to
// read poses only (rig::ArmMount::read_only: never put in a motion state, never moved).
// The poses read go to FILE's form beside calib.json (<stem>.table-points-poses.json,
// <stem>.pivot-poses.json; `--table-points` / `--pivot` re-solve from it). Refused without a
// terminal (exit 4), with too few poses asked for (exit 2), before the arm is made.
//
// FILE (JSON):
//   --table-points: {"points_mm": [[x, y, z] x 3]}  the tip's positions in the robot base [mm]
//                or {"X_be": [4 x 4 rows] x 3}       the flange poses the arm reported [m], the
//                                                    tip through calib.json's X_e_tip (--pivot first);
//                   optional "first_point_in_table_mm": [x, y] (default [0, 0]): where the first
//                   point is in the scenario's table frame;
//   --pivot:        {"X_be": [4 x 4 rows] x N}       N >= 4 flange poses [m], the tip on one point;
//                   --max-rms-mm bounds the RMS residual (default 1 mm).
// Exit codes: 0 written, 2 bad input (the file, the key, expected and got), 3 refused (the
// points near-collinear, the rotations too alike, the residual too large; on the arm, the
// input ended before the last pose) or a write failed, 4 (on the arm) refused before the
// arm is made: stdin not a terminal, a real arm with the tests' seams set, a build
// without the arm.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <string>
#include <vector>

namespace softservo {

struct CalibratePointsOptions {
  std::string table_points, pivot;  // the input files ("" given without one: the poses from --arm)
  double max_rms_mm = 1.0;          // --pivot: the RMS residual's bound [mm]
  int capture_poses = 0;            // on the arm: the poses to read (0: 3 table points, 6 pivot poses)
  std::vector<double> first_point_mm;  // on the arm, --table-points: the first point in the table frame [mm]
  CLI::Option* table_option = nullptr;
  CLI::Option* pivot_option = nullptr;
  CLI::Option* capture_poses_option = nullptr;
  CLI::Option* first_point_option = nullptr;
  bool Given() const { return table_option->count() > 0 || pivot_option->count() > 0; }
  bool OnArm() const { return Given() && table_points.empty() && pivot.empty(); }
};

// Adds --table-points [FILE], --pivot [FILE], --max-rms-mm, --capture-poses and
// --first-point-in-table-mm to the calibrate command.
std::shared_ptr<CalibratePointsOptions> AddCalibratePointsOptions(CLI::App& calibrate);

// Runs the step given; `out` is calib.json, `arm` the --arm given ("" none: needed on the
// arm). Returns the exit code (message printed).
int RunCalibratePoints(const CalibratePointsOptions& opt, const std::string& out, const std::string& arm, bool quiet);

}  // namespace softservo

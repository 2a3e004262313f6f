// `softservo calibrate --table-points FILE --out calib.json` and `calibrate --pivot FILE
// --out calib.json`: the table frame X_b_table from three touched table points and the
// stick's tip X_e_tip from a pivot (rig/tool_calibration.h), each merged into calib.json
// (io::MergeCalibrationFile: the file's other entries stay). No ViSP needed.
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
// points near-collinear, the rotations too alike, the residual too large) or a write failed.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <string>

namespace softservo {

struct CalibratePointsOptions {
  std::string table_points, pivot;  // the input files ("" not given)
  double max_rms_mm = 1.0;          // --pivot: the RMS residual's bound [mm]
  CLI::Option* table_option = nullptr;
  CLI::Option* pivot_option = nullptr;
  bool Given() const { return !table_points.empty() || !pivot.empty(); }
};

// Adds --table-points, --pivot and --max-rms-mm to the calibrate command.
std::shared_ptr<CalibratePointsOptions> AddCalibratePointsOptions(CLI::App& calibrate);

// Runs the step given; `out` is calib.json. Returns the exit code (message printed).
int RunCalibratePoints(const CalibratePointsOptions& opt, const std::string& out, bool quiet);

}  // namespace softservo

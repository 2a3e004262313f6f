// The calibration file: one format, written by `softservo calibrate`, read by the rig
// (`--calibration FILE`) and by a run (the scenario key /camera/calibration_file). JSON:
//   {"format": "softservo-calibration", "version": 1,
//    "X_bc":      [[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz], [0, 0, 0, 1]],
//    "X_b_table": 4 x 4 (optional): the scenario's table frame in the robot base frame,
//    "X_e_tip":   4 x 4 (optional): the stick's tip in the end-effector (flange) frame
//                 (ViSP's eMc),
//    ... residuals, views, tag, intrinsics, and (simulated) the errors against the truth}
// X_bc: the camera's pose in the robot base frame b (p_b = X_bc p_c). Translations in
// metres, numbers written with 17 significant digits (they round-trip). Only "format",
// "version", "X_bc", "X_b_table" and "X_e_tip" are read; the other keys document how the
// file was obtained (docs/commands.md#calibrate). Each calibration step of `softservo
// calibrate` owns its entries and merges them into the file (MergeCalibrationFile): the
// hand-eye step X_bc (kEyeToHandEntries), --table-points X_b_table, --pivot X_e_tip; a
// step never drops another's.
#pragma once

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace softservo::io {

struct Calibration {
  std::string path;                            // the file it was read from
  Eigen::Isometry3d X_bc = Eigen::Isometry3d::Identity();  // the camera in the robot base b
  std::optional<Eigen::Isometry3d> X_b_table;  // the table frame in b (absent: b is the table frame)
  std::optional<Eigen::Isometry3d> X_e_tip;    // the stick's tip in the end-effector frame (eMc)

  // The camera's pose in the table frame (the loop's control frame): X_b_table^-1 X_bc,
  // or X_bc without a table pose.
  Eigen::Isometry3d CameraInTable() const;
};

// The file's required part for X_bc; callers add their own keys.
nlohmann::json CalibrationDocument(const Eigen::Isometry3d& X_bc);

// The entries each step owns: what it writes, and what an earlier run of it may have
// written (removed before the new ones go in, so no stale residual survives its pose).
extern const std::vector<std::string> kEyeToHandEntries;  // X_bc and how it was obtained
extern const std::vector<std::string> kTablePointsEntries;  // X_b_table, table_points
extern const std::vector<std::string> kPivotEntries;        // X_e_tip, pivot

// Writes `entries` (a JSON object) into the calibration file at `path`: an existing file is
// read (it must be a softservo-calibration, version 1, else nothing is written), the keys
// in `owned` are removed from it, `entries` are set, and the whole is written atomically
// (every other key kept as it was: doubles round-trip). A missing file is created with
// "format" and "version". Throws std::runtime_error naming the file and what is wrong
// (io::IoError when the write fails).
void MergeCalibrationFile(const std::string& path, const nlohmann::json& entries, const std::vector<std::string>& owned);
// The file MergeCalibrationFile would merge into: its JSON (an empty object when it does
// not exist), or the same error (a step that takes poses from an arm checks it first).
nlohmann::json ReadCalibrationToMerge(const std::string& path);

// A rigid transform at `pointer` of `doc` (4 rows of 4 numbers; checks as below). Throws
// std::runtime_error "path: pointer: expected ..., got ...".
Eigen::Isometry3d ReadPose(const nlohmann::json& doc, const std::string& path, const std::string& pointer);

// Reads and checks a calibration file: each pose a 4 x 4 rigid transform (rotation
// orthonormal within 1e-6, det +1, last row 0 0 0 1). Throws std::runtime_error naming
// the file, the JSON pointer, what was expected and what came.
Calibration ReadCalibrationFile(const std::string& path);

}  // namespace softservo::io

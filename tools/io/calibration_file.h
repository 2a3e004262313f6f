// The eye-to-hand calibration file (written by `softservo calibrate`, read by the
// scenario key /camera/calibration_file and the rig): JSON,
//   {"format": "softservo-calibration", "version": 1,
//    "X_bc": [[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz], [0, 0, 0, 1]],
//    ... residuals, views, tag, intrinsics, and (simulated) the errors against the truth}
// X_bc: the camera's pose in the robot base frame (p_b = X_bc p_c), translation in metres,
// numbers written with 17 significant digits (they round-trip). Only "format",
// "version" and "X_bc" are read; the rest documents how it was obtained
// (docs/commands.md#calibrate).
#pragma once

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <string>

namespace softservo::io {

// The file's required part for X_bc; callers add their own keys.
nlohmann::json CalibrationDocument(const Eigen::Isometry3d& X_bc);

// A rigid transform at `pointer` of `doc` (4 rows of 4 numbers; checks as below). Throws
// std::runtime_error "path: pointer: expected ..., got ...".
Eigen::Isometry3d ReadPose(const nlohmann::json& doc, const std::string& path, const std::string& pointer);

// Reads and checks a calibration file: X_bc a 4 x 4 rigid transform (rotation orthonormal
// within 1e-6, det +1, last row 0 0 0 1). Throws std::runtime_error naming the file, the
// JSON pointer, what was expected and what came.
Eigen::Isometry3d ReadCalibrationFile(const std::string& path);

}  // namespace softservo::io

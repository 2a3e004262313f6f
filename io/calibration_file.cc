#include "io/calibration_file.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "io/atomic_file.h"
#include "io/eigen_json.h"

namespace softservo::io {
namespace {

[[noreturn]] void Fail(const std::string& path, const std::string& pointer, const std::string& message) {
  throw std::runtime_error(path + ": " + pointer + ": " + message);
}

std::string Got(const nlohmann::json& v) {
  std::string text = v.dump();
  if (text.size() > 60) text = text.substr(0, 57) + "...";
  return std::string(v.type_name()) + " " + text;
}

}  // namespace

nlohmann::json CalibrationDocument(const Eigen::Isometry3d& X_bc) {
  return {{"format", "softservo-calibration"}, {"version", 1}, {"X_bc", PoseRows(X_bc)}};
}

// calibrate_command.cc's CalibrationJson, AddSimulated and RunViewsCalibration write these
const std::vector<std::string> kEyeToHandEntries = {
    "kind", "X_bc", "camera_position_mm", "views", "residual_translation_mm", "residual_rotation_deg",
    "max_residual_translation_mm", "max_residual_rotation_deg", "tag", "intrinsics", "source", "simulated",
    "translation_error_mm", "rotation_error_deg", "note"};
const std::vector<std::string> kTablePointsEntries = {"X_b_table", "table_points"};
const std::vector<std::string> kPivotEntries = {"X_e_tip", "pivot"};

nlohmann::json ReadCalibrationToMerge(const std::string& path) {
  nlohmann::json doc = nlohmann::json::object();
  std::error_code ec;
  if (std::filesystem::exists(path, ec)) {
    std::ifstream in(path);
    if (!in) Fail(path, "", "cannot read the calibration file to merge into (nothing written)");
    std::stringstream text;
    text << in.rdbuf();
    try {
      doc = nlohmann::json::parse(text.str());
    } catch (const nlohmann::json::parse_error& e) {
      Fail(path, "", std::string("not valid JSON (nothing written; remove it or choose another --out): ") + e.what());
    }
    if (!doc.is_object() || doc.value("format", nlohmann::json()) != "softservo-calibration" ||
        doc.value("version", nlohmann::json()) != 1)
      Fail(path, "", "not a softservo-calibration file of version 1 (nothing written; remove it or choose another --out)");
  }
  return doc;
}

void MergeCalibrationFile(const std::string& path, const nlohmann::json& entries, const std::vector<std::string>& owned) {
  nlohmann::json doc = ReadCalibrationToMerge(path);
  for (const std::string& key : owned) doc.erase(key);
  for (const auto& [key, value] : entries.items()) doc[key] = value;
  doc["format"] = "softservo-calibration";
  doc["version"] = 1;
  WriteFileAtomic(path, doc.dump(2) + "\n");
}

Eigen::Isometry3d ReadPose(const nlohmann::json& doc, const std::string& path, const std::string& pointer) {
  Eigen::Matrix4d M;
  const nlohmann::json m = doc.contains(nlohmann::json::json_pointer(pointer)) ? doc.at(nlohmann::json::json_pointer(pointer)) : nlohmann::json();
  if (m.is_null() && !doc.contains(nlohmann::json::json_pointer(pointer)))
    Fail(path, pointer, "required key missing (expected 4 rows of 4 numbers, a rigid transform)");
  if (!m.is_array() || m.size() != 4) Fail(path, pointer, "expected 4 rows of 4 numbers, got " + Got(m));
  for (int r = 0; r < 4; ++r) {
    if (!m[r].is_array() || m[r].size() != 4)
      Fail(path, pointer + "/" + std::to_string(r), "expected 4 numbers, got " + Got(m[r]));
    for (int c = 0; c < 4; ++c) {
      if (!m[r][c].is_number() || !std::isfinite(m[r][c].get<double>()))
        Fail(path, pointer + "/" + std::to_string(r) + "/" + std::to_string(c), "expected a finite number, got " + Got(m[r][c]));
      M(r, c) = m[r][c].get<double>();
    }
  }
  if (M.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) Fail(path, pointer + "/3", "expected [0, 0, 0, 1], got " + Got(m[3]));
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  const double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orth > 1e-6 || R.determinant() < 0) {
    std::ostringstream why;
    why << "expected a rotation (orthonormal within 1e-6, det +1), got |R^T R - I| = " << orth << ", det "
        << R.determinant();
    Fail(path, pointer, why.str());
  }
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  X.translation() = M.topRightCorner<3, 1>();
  return X;
}

Eigen::Isometry3d Calibration::CameraInTable() const { return X_b_table ? X_b_table->inverse() * X_bc : X_bc; }

Calibration ReadCalibrationFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) Fail(path, "", "cannot open the calibration file");
  std::stringstream text;
  text << in.rdbuf();
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(text.str());
  } catch (const nlohmann::json::parse_error& e) {
    Fail(path, "", std::string("not valid JSON: ") + e.what());
  }
  if (!doc.is_object()) Fail(path, "", "expected a JSON object, got " + Got(doc));
  if (doc.value("format", nlohmann::json()) != "softservo-calibration")
    Fail(path, "/format", "expected \"softservo-calibration\", got " + Got(doc.value("format", nlohmann::json())));
  if (doc.value("version", nlohmann::json()) != 1)
    Fail(path, "/version", "expected 1, got " + Got(doc.value("version", nlohmann::json())));
  Calibration c;
  c.path = path;
  c.X_bc = ReadPose(doc, path, "/X_bc");
  if (doc.contains("X_b_table")) c.X_b_table = ReadPose(doc, path, "/X_b_table");
  if (doc.contains("X_e_tip")) c.X_e_tip = ReadPose(doc, path, "/X_e_tip");
  return c;
}

}  // namespace softservo::io

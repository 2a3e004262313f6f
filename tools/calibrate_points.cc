#include "tools/calibrate_points.h"

#include <cmath>
#include <cstdio>
#include <iostream>
#include <set>
#include <stdexcept>
#include <vector>

#include "rig/tool_calibration.h"
#include "tools/io/atomic_file.h"
#include "tools/io/calibration_file.h"
#include "tools/io/eigen_json.h"
#include "tools/io/json_file.h"

namespace softservo {
namespace {

using nlohmann::json;

// Bad input (exit 2): the message names the file, the key, what was expected and what came.
struct BadInput : std::runtime_error {
  using std::runtime_error::runtime_error;
};

json ReadInput(const std::string& path, const std::string& flag, const std::set<std::string>& keys) {
  json doc;
  try {
    doc = io::ReadJsonFile(path);
  } catch (const std::exception& e) {
    throw BadInput(flag + " " + e.what());
  }
  if (!doc.is_object()) throw BadInput(flag + " " + path + ": expected a JSON object, got " + doc.type_name());
  for (const auto& [key, value] : doc.items())
    if (!keys.count(key)) {
      std::string known;
      for (const std::string& k : keys) known += (known.empty() ? "" : ", ") + k;
      throw BadInput(flag + " " + path + ": /" + key + ": unknown key (expected " + known + ")");
    }
  return doc;
}

// The flange poses at /X_be: an array of `count` (or at least `min_count`) 4 x 4 rigid transforms.
std::vector<Eigen::Isometry3d> ReadPoses(const json& doc, const std::string& path, const std::string& flag) {
  if (!doc["X_be"].is_array())
    throw BadInput(flag + " " + path + ": /X_be: expected an array of 4 x 4 flange poses, got " + doc["X_be"].type_name());
  std::vector<Eigen::Isometry3d> poses;
  for (size_t i = 0; i < doc["X_be"].size(); ++i) {
    try {
      poses.push_back(io::ReadPose(doc, path, "/X_be/" + std::to_string(i)));
    } catch (const std::runtime_error& e) {
      throw BadInput(flag + " " + e.what());
    }
  }
  return poses;
}

Eigen::Vector3d ReadPointMm(const json& v, const std::string& where) {
  if (!v.is_array() || v.size() != 3) throw BadInput(where + ": expected [x, y, z] in mm, got " + v.dump());
  Eigen::Vector3d p;
  for (int c = 0; c < 3; ++c) {
    if (!v[c].is_number() || !std::isfinite(v[c].get<double>()))
      throw BadInput(where + "/" + std::to_string(c) + ": expected a finite number (mm), got " + v[c].dump());
    p[c] = 1e-3 * v[c].get<double>();
  }
  return p;
}


// The tip positions of --table-points: given in mm, or the flange poses through X_e_tip.
std::vector<Eigen::Vector3d> TablePoints(const json& doc, const std::string& path, const std::string& out,
                                         std::string& source) {
  const std::string flag = "--table-points";
  if (doc.contains("points_mm") == doc.contains("X_be"))
    throw BadInput(flag + " " + path + ": expected exactly one of /points_mm (the tip's positions) and /X_be (the "
                   "flange poses), got " + (doc.contains("X_be") ? "both" : "neither"));
  std::vector<Eigen::Vector3d> points;
  if (doc.contains("points_mm")) {
    const json& p = doc["points_mm"];
    if (!p.is_array() || p.size() != 3)
      throw BadInput(flag + " " + path + ": /points_mm: expected 3 points [x, y, z] (mm), got " + p.dump());
    for (size_t i = 0; i < 3; ++i) points.push_back(ReadPointMm(p[i], flag + " " + path + ": /points_mm/" + std::to_string(i)));
    source = "points_mm";
    return points;
  }
  const std::vector<Eigen::Isometry3d> X_be = ReadPoses(doc, path, flag);
  if (X_be.size() != 3)
    throw BadInput(flag + " " + path + ": /X_be: expected 3 flange poses, got " + std::to_string(X_be.size()));
  // the tip on the flange: calib.json's X_e_tip (calibrate --pivot)
  json calib;
  try {
    calib = io::ReadJsonFile(out);
  } catch (const std::exception& e) {
    throw BadInput(flag + " with /X_be needs X_e_tip in --out (run calibrate --pivot first): " + e.what());
  }
  if (!calib.is_object() || !calib.contains("X_e_tip"))
    throw BadInput(flag + " " + path + ": /X_be needs the tip on the flange: " + out +
                   ": /X_e_tip: required key missing (run calibrate --pivot --out " + out + " first, or give /points_mm)");
  Eigen::Isometry3d X_e_tip;
  try {
    X_e_tip = io::ReadPose(calib, out, "/X_e_tip");
  } catch (const std::runtime_error& e) {
    throw BadInput(e.what());
  }
  for (const Eigen::Isometry3d& X : X_be) points.push_back(X * X_e_tip.translation());
  source = "X_be through " + out + "'s X_e_tip";
  return points;
}

int RunTablePoints(const CalibratePointsOptions& opt, const std::string& out, bool quiet) {
  const std::string& path = opt.table_points;
  const json doc = ReadInput(path, "--table-points", {"points_mm", "X_be", "first_point_in_table_mm"});
  std::string source;
  const std::vector<Eigen::Vector3d> p = TablePoints(doc, path, out, source);
  Eigen::Vector2d first = Eigen::Vector2d::Zero();
  if (doc.contains("first_point_in_table_mm")) {
    const json& f = doc["first_point_in_table_mm"];
    if (!f.is_array() || f.size() != 2 || !f[0].is_number() || !f[1].is_number() ||
        !std::isfinite(f[0].get<double>()) || !std::isfinite(f[1].get<double>()))
      throw BadInput("--table-points " + path + ": /first_point_in_table_mm: expected [x, y] (mm), got " + f.dump());
    first = 1e-3 * Eigen::Vector2d(f[0].get<double>(), f[1].get<double>());
  }
  const rig::TableFrameResult r = rig::TableFrameFromPoints(p[0], p[1], p[2], first);
  if (!r.ok) {
    std::cerr << "softservo calibrate --table-points: " << path << ": " << r.reason << "; nothing written\n";
    return 3;
  }
  json points = json::array();
  for (const Eigen::Vector3d& q : p) points.push_back(io::JsonArray(q, 1e3));
  const json entries = {
      {"X_b_table", io::PoseRows(r.X_b_table)},
      {"table_points",
       {{"file", path},
        {"source", source},
        {"points_mm", points},
        {"first_point_in_table_mm", {1e3 * first.x(), 1e3 * first.y()}},
        {"smallest_angle_deg", r.smallest_angle_deg},
        {"shortest_side_mm", r.shortest_side_mm},
        {"tilt_deg", r.tilt_deg},
        {"rule", "origin: the first point (at first_point_in_table_mm); x: toward the second point; z: the plane's "
                 "normal on the robot base's +z side"}}}};
  io::MergeCalibrationFile(out, entries, io::kTablePointsEntries);
  if (!quiet)
    std::printf("calibrate --table-points: table tilted %.2f deg from the base's horizontal, smallest angle %.1f deg -> "
                "%s (X_b_table)\n",
                r.tilt_deg, r.smallest_angle_deg, out.c_str());
  return 0;
}

int RunPivot(const CalibratePointsOptions& opt, const std::string& out, bool quiet) {
  const std::string& path = opt.pivot;
  const json doc = ReadInput(path, "--pivot", {"X_be"});
  if (!doc.contains("X_be")) throw BadInput("--pivot " + path + ": /X_be: required key missing (the flange poses)");
  const std::vector<Eigen::Isometry3d> X_be = ReadPoses(doc, path, "--pivot");
  const rig::PivotResult r = rig::SolvePivot(X_be, 1e-3 * opt.max_rms_mm);
  if (!r.ok) {
    std::cerr << "softservo calibrate --pivot: " << path << ": " << r.reason << "; nothing written\n";
    return 3;
  }
  const json entries = {{"X_e_tip", io::PoseRows(r.X_e_tip)},
                        {"pivot",
                         {{"file", path},
                          {"poses", r.poses},
                          {"tip_in_flange_mm", io::JsonArray(r.p_e, 1e3)},
                          {"pivot_point_mm", io::JsonArray(r.p_b, 1e3)},
                          {"rms_residual_mm", r.rms_residual_mm},
                          {"max_residual_mm", r.max_residual_mm},
                          {"max_rms_mm", opt.max_rms_mm},
                          {"singular_ratio", r.singular_ratio},
                          {"rotation_spread_deg", r.rotation_spread_deg}}}};
  io::MergeCalibrationFile(out, entries, io::kPivotEntries);
  if (!quiet)
    std::printf("calibrate --pivot: %d poses, tip at (%.3f, %.3f, %.3f) mm on the flange (%.1f mm from it), residual "
                "%.3f mm RMS -> %s (X_e_tip)\n",
                r.poses, 1e3 * r.p_e.x(), 1e3 * r.p_e.y(), 1e3 * r.p_e.z(), 1e3 * r.p_e.norm(), r.rms_residual_mm,
                out.c_str());
  return 0;
}

}  // namespace

std::shared_ptr<CalibratePointsOptions> AddCalibratePointsOptions(CLI::App& cmd) {
  auto opt = std::make_shared<CalibratePointsOptions>();
  opt->table_option =
      cmd.add_option("--table-points", opt->table_points,
                     "X_b_table from three touched table points (JSON: points_mm, or X_be through --out's X_e_tip), "
                     "merged into --out")
          ->check(CLI::ExistingFile);
  opt->pivot_option = cmd.add_option("--pivot", opt->pivot,
                                     "X_e_tip from a pivot (JSON: X_be, >= 4 flange poses with the tip on one point), "
                                     "merged into --out")
                          ->check(CLI::ExistingFile);
  opt->table_option->excludes(opt->pivot_option);
  cmd.add_option("--max-rms-mm", opt->max_rms_mm, "With --pivot: refuse above this RMS residual [mm]")
      ->check(CLI::Range(0.01, 10.0))
      ->needs(opt->pivot_option);
  return opt;
}

int RunCalibratePoints(const CalibratePointsOptions& opt, const std::string& out, bool quiet) {
  try {
    return opt.pivot.empty() ? RunTablePoints(opt, out, quiet) : RunPivot(opt, out, quiet);
  } catch (const BadInput& e) {
    std::cerr << "softservo calibrate: " << e.what() << "; nothing written\n";
    return 2;
  } catch (const io::IoError& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 3;
  } catch (const std::exception& e) {  // MergeCalibrationFile: --out is not a calibration file
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 2;
  }
}

}  // namespace softservo

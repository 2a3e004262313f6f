#include "tools/calibrate_points.h"

#include <unistd.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>
#include <stdexcept>
#include <vector>

#include "rig/tool_calibration.h"
#include "tools/devices.h"
#include "io/atomic_file.h"
#include "io/calibration_file.h"
#include "io/eigen_json.h"
#include "io/json_file.h"
#include "tools/signals.h"
#include "tools/test_seams.h"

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

// The poses a step read from the arm, written beside calib.json just before the merge.
struct PosesFile {
  std::string path;
  json doc;
};

// --table-points from its document (a FILE's, or the poses read from the arm): `label`
// names the input in messages, `file` is recorded as where it is.
int SolveTableDocument(const json& doc, const std::string& label, const std::string& file, const std::string& out,
                       bool quiet, const PosesFile* poses = nullptr) {
  std::string source;
  const std::vector<Eigen::Vector3d> p = TablePoints(doc, label, out, source);
  Eigen::Vector2d first = Eigen::Vector2d::Zero();
  if (doc.contains("first_point_in_table_mm")) {
    const json& f = doc["first_point_in_table_mm"];
    if (!f.is_array() || f.size() != 2 || !f[0].is_number() || !f[1].is_number() ||
        !std::isfinite(f[0].get<double>()) || !std::isfinite(f[1].get<double>()))
      throw BadInput("--table-points " + label + ": /first_point_in_table_mm: expected [x, y] (mm), got " + f.dump());
    first = 1e-3 * Eigen::Vector2d(f[0].get<double>(), f[1].get<double>());
  }
  const rig::TableFrameResult r = rig::TableFrameFromPoints(p[0], p[1], p[2], first);
  if (!r.ok) {
    std::cerr << "softservo calibrate --table-points: " << label << ": " << r.reason << "; nothing written\n";
    return 3;
  }
  json points = json::array();
  for (const Eigen::Vector3d& q : p) points.push_back(io::JsonArray(q, 1e3));
  json entries = {
      {"X_b_table", io::PoseRows(r.X_b_table)},
      {"table_points",
       {{"file", file},
        {"source", source},
        {"points_mm", points},
        {"first_point_in_table_mm", {1e3 * first.x(), 1e3 * first.y()}},
        {"smallest_angle_deg", r.smallest_angle_deg},
        {"shortest_side_mm", r.shortest_side_mm},
        {"tilt_deg", r.tilt_deg},
        {"rule", "origin: the first point (at first_point_in_table_mm); x: toward the second point; z: the plane's "
                 "normal on the robot base's +z side"}}}};
  if (doc.contains("capture")) entries["table_points"]["capture"] = doc["capture"];
  if (poses) io::WriteFileAtomic(poses->path, poses->doc.dump(2) + "\n");
  io::MergeCalibrationFile(out, entries, io::kTablePointsEntries);
  if (!quiet)
    std::printf("calibrate --table-points: table tilted %.2f deg from the base's horizontal, smallest angle %.1f deg -> "
                "%s (X_b_table)\n",
                r.tilt_deg, r.smallest_angle_deg, out.c_str());
  return 0;
}

int RunTablePoints(const CalibratePointsOptions& opt, const std::string& out, bool quiet) {
  const std::string& path = opt.table_points;
  const json doc = ReadInput(path, "--table-points", {"points_mm", "X_be", "first_point_in_table_mm", "capture"});
  return SolveTableDocument(doc, path, path, out, quiet);
}

int SolvePivotDocument(const json& doc, const std::string& label, const std::string& file, const std::string& out,
                       double max_rms_mm, bool quiet, const PosesFile* poses = nullptr) {
  if (!doc.contains("X_be")) throw BadInput("--pivot " + label + ": /X_be: required key missing (the flange poses)");
  const std::vector<Eigen::Isometry3d> X_be = ReadPoses(doc, label, "--pivot");
  const rig::PivotResult r = rig::SolvePivot(X_be, 1e-3 * max_rms_mm);
  if (!r.ok) {
    std::cerr << "softservo calibrate --pivot: " << label << ": " << r.reason << "; nothing written\n";
    return 3;
  }
  json entries = {{"X_e_tip", io::PoseRows(r.X_e_tip)},
                  {"pivot",
                   {{"file", file},
                    {"poses", r.poses},
                    {"tip_in_flange_mm", io::JsonArray(r.p_e, 1e3)},
                    {"pivot_point_mm", io::JsonArray(r.p_b, 1e3)},
                    {"rms_residual_mm", r.rms_residual_mm},
                    {"max_residual_mm", r.max_residual_mm},
                    {"max_rms_mm", max_rms_mm},
                    {"singular_ratio", r.singular_ratio},
                    {"rotation_spread_deg", r.rotation_spread_deg}}}};
  if (doc.contains("capture")) entries["pivot"]["capture"] = doc["capture"];
  if (poses) io::WriteFileAtomic(poses->path, poses->doc.dump(2) + "\n");
  io::MergeCalibrationFile(out, entries, io::kPivotEntries);
  if (!quiet)
    std::printf("calibrate --pivot: %d poses, tip at (%.3f, %.3f, %.3f) mm on the flange (%.1f mm from it), residual "
                "%.3f mm RMS -> %s (X_e_tip)\n",
                r.poses, 1e3 * r.p_e.x(), 1e3 * r.p_e.y(), 1e3 * r.p_e.z(), 1e3 * r.p_e.norm(), r.rms_residual_mm,
                out.c_str());
  return 0;
}

int RunPivot(const CalibratePointsOptions& opt, const std::string& out, bool quiet) {
  const std::string& path = opt.pivot;
  const json doc = ReadInput(path, "--pivot", {"X_be", "capture"});
  return SolvePivotDocument(doc, path, path, out, opt.max_rms_mm, quiet);
}

// --- the poses read from the arm (docs/commands.md#calibrate-live) ----------------------

constexpr int kRefusedOnArm = 4;
constexpr int kTablePointPoses = 3;
constexpr int kDefaultPivotPoses = 6;

// What the operator is asked to do for pose k (0-based) of n.
std::string PosePrompt(bool table, int k, int n) {
  char s[400];
  if (table) {
    static const char* const what[] = {
        "touch the table's origin (or the point --first-point-in-table-mm names) with the tip",
        "touch a point along the table's +x (the object's long axis), 20 mm or more from the first",
        "touch a third point off that line (the triangle's angles 15 deg or more)"};
    std::snprintf(s, sizeof s, "point %d of %d: %s, then press Enter (q quits): ", k + 1, n, what[k]);
  } else {
    std::snprintf(s, sizeof s,
                  "pose %d of %d: the tip on the pivot point, the flange turned (over the poses, +-10 deg or more about "
                  "two axes), then press Enter (q quits): ",
                  k + 1, n);
  }
  return s;
}

// The pose just taken, as the operator sees it.
std::string PoseShown(bool table, int k, const std::vector<Eigen::Isometry3d>& X_be, const Eigen::Isometry3d& X_e_tip) {
  const Eigen::Isometry3d& X = X_be[k];
  const Eigen::Vector3d f = 1e3 * X.translation();
  char s[300];
  if (table) {
    const Eigen::Vector3d tip = 1e3 * (X * X_e_tip.translation());
    const double from_first = (tip - 1e3 * (X_be[0] * X_e_tip.translation())).norm();
    std::snprintf(s, sizeof s, "  point %d: tip at (%.2f, %.2f, %.2f) mm, %.1f mm from the first (flange at (%.2f, "
                  "%.2f, %.2f) mm)", k + 1, tip.x(), tip.y(), tip.z(), from_first, f.x(), f.y(), f.z());
  } else {
    const double turned = Eigen::AngleAxisd(X.linear() * X_be[0].linear().transpose()).angle() * 180 / M_PI;
    std::snprintf(s, sizeof s, "  pose %d: flange at (%.2f, %.2f, %.2f) mm, turned %.2f deg from pose 1", k + 1, f.x(),
                  f.y(), f.z(), turned);
  }
  return s;
}

// A line of the operator's, trimmed, in lower case; false at the end of the input.
bool ReadAnswer(std::string& answer) {
  if (!std::getline(std::cin, answer)) return false;
  const size_t b = answer.find_first_not_of(" \t\r"), e = answer.find_last_not_of(" \t\r");
  answer = b == std::string::npos ? "" : answer.substr(b, e - b + 1);
  for (char& c : answer) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return true;
}

// <stem>.table-points-poses.json / <stem>.pivot-poses.json beside calib.json.
std::string PosesPath(const std::string& out, bool table) {
  const std::filesystem::path p(out);
  return (p.parent_path() / (p.stem().string() + (table ? ".table-points-poses.json" : ".pivot-poses.json"))).string();
}

int OnArmRefused(const std::string& flag, const std::string& why, int code) {
  std::cerr << "softservo calibrate " << flag << ": " << why << "; nothing written\n";
  return code;
}

int RunOnArm(const CalibratePointsOptions& opt, const std::string& out, const std::string& arm_name, bool quiet) {
  const bool table = opt.table_option->count() > 0;
  const std::string flag = table ? "--table-points" : "--pivot";
  // the options, before anything is opened
  if (arm_name.empty())
    throw BadInput(flag + " without a FILE reads the poses from the arm: expected --arm " +
                   devices::Choices(devices::Arms()) + ", got none (or give the poses: " + flag + " FILE)");
  const int n = opt.capture_poses > 0 ? opt.capture_poses : table ? kTablePointPoses : kDefaultPivotPoses;
  if (table && n != kTablePointPoses)
    throw BadInput("--capture-poses " + std::to_string(n) + ": expected 3 with --table-points (the three table "
                   "points), got " + std::to_string(n));
  if (!table && n < rig::kPivotMinPoses)
    throw BadInput("--capture-poses " + std::to_string(n) + ": expected at least " +
                   std::to_string(rig::kPivotMinPoses) + " with --pivot (the pivot's least squares), got " +
                   std::to_string(n));
  if (!opt.first_point_mm.empty() && !table)
    throw BadInput("--first-point-in-table-mm: expected with --table-points, got --pivot");
  // calib.json to merge into, and the tip on the flange that turns table poses into points
  json calib;
  try {
    calib = io::ReadCalibrationToMerge(out);
  } catch (const std::runtime_error& e) {
    throw BadInput(e.what());
  }
  Eigen::Isometry3d X_e_tip = Eigen::Isometry3d::Identity();
  if (table) {
    if (!calib.contains("X_e_tip"))
      throw BadInput("--table-points on the arm needs the tip on the flange: " + out +
                     ": /X_e_tip: required key missing (run calibrate --pivot --out " + out + " first)");
    try {
      X_e_tip = io::ReadPose(calib, out, "/X_e_tip");
    } catch (const std::runtime_error& e) {
      throw BadInput(e.what());
    }
  }
  // the arm, from the registry: refused before it is made
  devices::Choice<Arm> choice;
  try {
    choice = devices::Find(devices::Arms(), "--arm", arm_name);
  } catch (const devices::DeviceError& e) {
    throw BadInput(e.what());
  }
  if (const std::string why = devices::TestFaultRefusal(choice); !why.empty())
    return OnArmRefused(flag, why, kRefusedOnArm);
  if (!isatty(STDIN_FILENO))
    return OnArmRefused(flag, "--arm " + arm_name + ": each pose is taken when the operator presses Enter on a "
                              "terminal, and stdin is not one (expected a terminal, or the poses in a FILE: " +
                              flag + " FILE)", kRefusedOnArm);
  if (const std::string why = devices::BuildRefusal(choice, "--arm"); !why.empty())
    return OnArmRefused(flag, why, choice.real() ? kRefusedOnArm : 2);
  std::unique_ptr<Arm> arm;
  try {
    devices::Parts parts;
    parts.mount = devices::FlangeMount(/*read_only=*/true);  // (never moved: the operator jogs it)
    arm = devices::MakeArm(choice, parts);
  } catch (const std::exception& e) {
    return OnArmRefused(flag, "--arm " + arm_name + ": " + e.what(), 3);
  }
  signals::InstallFatalHandlers();  // (a driver may have installed its own: vpRobotViper850 does)
  std::cerr << "calibrate " << flag << ": reading " << n << " flange poses from --arm " << arm->Name()
            << " (poses only: this command never moves the arm; jog it with its pendant or free-drive)\n";
  std::vector<Eigen::Isometry3d> X_be;
  for (int k = 0; k < n; ++k) {
    try {
      test_seams::JogBeforePose(*arm, k);
    } catch (const std::exception& e) {
      return OnArmRefused(flag, e.what(), 3);
    }
    for (std::string answer;;) {
      std::cerr << PosePrompt(table, k, n) << std::flush;
      if (!ReadAnswer(answer) || answer == "q")
        return OnArmRefused(flag, std::string("the input ") + (answer == "q" ? "was q" : "ended") + " after " +
                                      std::to_string(k) + " of " + std::to_string(n) + " poses", 3);
      if (answer.empty()) break;
      std::cerr << "  expected Enter (take the pose) or q (quit), got '" << answer << "'\n";
    }
    try {
      X_be.push_back(arm->TipPose());
    } catch (const std::exception& e) {
      return OnArmRefused(flag, "--arm " + arm_name + ": the pose could not be read: " + e.what(), 3);
    }
    std::cerr << PoseShown(table, k, X_be, X_e_tip) << "\n";
  }
  arm.reset();
  // the poses as FILE holds them (re-solved by `calibrate FLAG FILE`)
  PosesFile poses{PosesPath(out, table), json::object()};
  json rows = json::array();
  for (const Eigen::Isometry3d& X : X_be) rows.push_back(io::PoseRows(X));
  poses.doc["X_be"] = rows;
  if (!opt.first_point_mm.empty()) poses.doc["first_point_in_table_mm"] = opt.first_point_mm;
  poses.doc["capture"] = {{"arm", std::string(choice.entry->name)}, {"poses", n},
                          {"note", "the flange poses the arm reported (ViSP's end-effector frame, eMc the identity) "
                                   "each time the operator pressed Enter"}};
  const std::string label = "the " + std::to_string(n) + " poses read from --arm " + arm_name;
  const int code = table ? SolveTableDocument(poses.doc, label, poses.path, out, quiet, &poses)
                         : SolvePivotDocument(poses.doc, label, poses.path, out, opt.max_rms_mm, quiet, &poses);
  if (code == 0 && !quiet) std::printf("calibrate %s: the poses read -> %s\n", flag.c_str(), poses.path.c_str());
  return code;
}

}  // namespace

std::shared_ptr<CalibratePointsOptions> AddCalibratePointsOptions(CLI::App& cmd) {
  auto opt = std::make_shared<CalibratePointsOptions>();
  opt->table_option =
      cmd.add_option("--table-points", opt->table_points,
                     "X_b_table from three touched table points (JSON FILE: points_mm, or X_be through --out's "
                     "X_e_tip; without FILE: read from --arm as the operator jogs it), merged into --out")
          ->expected(0, 1)
          ->check(CLI::ExistingFile);
  opt->pivot_option = cmd.add_option("--pivot", opt->pivot,
                                     "X_e_tip from a pivot (JSON FILE: X_be, >= 4 flange poses with the tip on one "
                                     "point; without FILE: read from --arm as the operator jogs it), merged into --out")
                          ->expected(0, 1)
                          ->check(CLI::ExistingFile);
  opt->table_option->excludes(opt->pivot_option);
  cmd.add_option("--max-rms-mm", opt->max_rms_mm, "With --pivot: refuse above this RMS residual [mm]")
      ->check(CLI::Range(0.01, 10.0))
      ->needs(opt->pivot_option);
  opt->capture_poses_option =
      cmd.add_option("--capture-poses", opt->capture_poses,
                     "With --table-points / --pivot on the arm: the poses to read (3 table points; a pivot's >= 4, "
                     "default 6)")
          ->check(CLI::Range(1, 100));
  opt->first_point_option =
      cmd.add_option("--first-point-in-table-mm", opt->first_point_mm,
                     "With --table-points on the arm: where the first point lies in the scenario's table frame X Y "
                     "[mm] (default 0 0)")
          ->expected(2)
          ->needs(opt->table_option);
  return opt;
}

int RunCalibratePoints(const CalibratePointsOptions& opt, const std::string& out, const std::string& arm, bool quiet) {
  try {
    if (opt.OnArm()) return RunOnArm(opt, out, arm, quiet);
    if (!arm.empty()) throw BadInput("--arm " + arm + ": expected with --capture, or with --table-points / --pivot "
                                     "without a FILE (the poses read from the arm), got a FILE of poses");
    for (CLI::Option* o : {opt.capture_poses_option, opt.first_point_option})
      if (o->count() > 0)
        throw BadInput(o->get_name() + ": expected with --table-points / --pivot without a FILE (the poses read "
                       "from the arm), got a FILE of poses");
    return opt.pivot_option->count() == 0 ? RunTablePoints(opt, out, quiet) : RunPivot(opt, out, quiet);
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

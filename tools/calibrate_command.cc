#include "tools/calibrate_command.h"

#include <algorithm>
#include <functional>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tools/calibrate_points.h"
#include "io/calibration_file.h"
#include "io/eigen_json.h"
#include "io/json_reader.h"
#include "io/run_output.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/signals.h"
#include "tools/tag_image.h"
#include "tools/devices.h"
#include "tools/test_seams.h"
#ifdef SOFTSERVO_HAVE_VISP
#include "core/devices/frame_source.h"
#include "rig/arm_guard.h"
#include "rig/calibration.h"
#include "sim/virtual_lab.h"
#endif

namespace softservo {
namespace {

struct CalibrateOptions {
  std::string simulate, views, save_views, out, cache_dir;
  // --capture: the arm moves the tag through `poses` poses in a box around its start
  bool capture = false, confirm_limits = false;
  std::string arm = "kinematic", camera = "virtual", scenario;
  // the force sensor whose rules guard the motion (empty: the virtual lab's with --camera
  // virtual), its web port, the cutoff [N]; the file with the stick's tip X_e_tip (real arm)
  std::string force, calibration;
  int force_http_port = 80;
  double force_cutoff_n = 10;
  double box_mm = 50, speed_mm_s = 20, turn_deg_s = 10, tilt_deg = 20;
  std::vector<std::string> overrides;
  int poses = 12;
  double pose_noise_mm = 0, pose_noise_deg = 0;  // std of the tool pose reported to the solver
  uint64_t seed = 1;
  double tag_size_mm = 120;
  int tag_id = 0;
  bool quiet = false;
};

#ifdef SOFTSERVO_HAVE_VISP

// The tag on the tool: 50 mm beyond the tool frame's origin, turned a quarter turn
// about its x axis (any fixed pose will do: the solver does not need it).
Eigen::Isometry3d TagOnTool() {
  Eigen::Isometry3d X_et = Eigen::Isometry3d::Identity();
  X_et.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  X_et.translation() = Eigen::Vector3d(0.01, 0.02, 0.05);
  return X_et;
}

// A small random rotation: axis uniform on the sphere, angle `deg` (or normal with std
// `deg` when `normal`).
Eigen::Matrix3d RandomRotation(std::mt19937_64& rng, double deg, bool normal) {
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::Vector3d axis(n01(rng), n01(rng), n01(rng));
  const double angle = (normal ? n01(rng) : 1.0) * deg * M_PI / 180.0;
  return Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
}

// N tag poses in the base frame, facing the camera within 15-35 deg, spread 50 mm around a
// point 0.35 m along the optical axis, each entirely in view (drawn again otherwise).
std::vector<Eigen::Isometry3d> TagPoses(const Eigen::Isometry3d& X_bc, const CameraIntrinsics& in, double size_m,
                                        int n, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> offset(-0.05, 0.05), angle(15.0, 35.0);
  std::vector<Eigen::Isometry3d> poses;
  RgbdFrame probe;
  probe.width = in.width;
  probe.height = in.height;
  probe.rgb.assign(3 * static_cast<size_t>(in.width) * in.height, 0);
  for (int tries = 0; static_cast<int>(poses.size()) < n && tries < 100 * n; ++tries) {
    Eigen::Isometry3d X_ct = Eigen::Isometry3d::Identity();
    // facing the camera (a half turn about x: the tag's z toward the camera), then tilted
    X_ct.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()) * RandomRotation(rng, angle(rng), false);
    X_ct.translation() = Eigen::Vector3d(offset(rng), offset(rng), 0.35 + offset(rng));
    if (DrawAprilTag(probe, in, X_ct, size_m, 0)) poses.push_back(X_bc * X_ct);
  }
  return poses;
}

// The pose the robot reports: the true one perturbed by its kinematic error.
Eigen::Isometry3d Reported(const Eigen::Isometry3d& X_be, const CalibrateOptions& opt, std::mt19937_64& rng) {
  if (opt.pose_noise_mm <= 0 && opt.pose_noise_deg <= 0) return X_be;
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::Isometry3d X = X_be;
  X.translation() += 1e-3 * opt.pose_noise_mm * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
  X.linear() = X_be.linear() * RandomRotation(rng, opt.pose_noise_deg, true);
  return X;
}

// The virtual camera's image of the scene with the tool at X_be and its tag drawn before
// the sensor model (so the tag gets the scenario's colour noise).
const RgbdFrame& RenderView(sim::VirtualCamera& camera, const sim::SensorModel& sensor, const SettledTruth& truth,
                            const Eigen::Isometry3d& X_be, const Eigen::Isometry3d& X_ct, double tag_size_m,
                            int tag_id, uint64_t frame_seed, RgbdFrame& out) {
  const Eigen::Vector3d stick = X_be.linear() * Eigen::Vector3d::UnitZ();
  camera.Capture(truth.state.x, X_be.translation(), stick, 0.0);
  RgbdFrame ideal = camera.ideal_frame();
  DrawAprilTag(ideal, camera.intrinsics(), X_ct, tag_size_m, tag_id);
  sensor.Apply(ideal, camera.view_cosine(), frame_seed, out);
  return out;
}

nlohmann::json IntrinsicsJson(const CameraIntrinsics& in) {
  return {{"width_px", in.width}, {"height_px", in.height}, {"fx_px", in.fx},
          {"fy_px", in.fy},       {"cx_px", in.cx},         {"cy_px", in.cy}};
}

// The file: X_bc, residuals, views, tag, intrinsics.
nlohmann::json CalibrationJson(const rig::EyeToHandResult& r, const CameraIntrinsics& in, const rig::TagSpec& tag) {
  nlohmann::json doc = io::CalibrationDocument(r.X_bc);
  const Eigen::Vector3d eye = r.X_bc.translation();
  doc["camera_position_mm"] = io::JsonArray(eye, 1e3);
  doc["views"] = r.views;
  doc["residual_translation_mm"] = r.residual_translation_mm;
  doc["residual_rotation_deg"] = r.residual_rotation_deg;
  doc["max_residual_translation_mm"] = r.max_residual_translation_mm;
  doc["max_residual_rotation_deg"] = r.max_residual_rotation_deg;
  doc["tag"] = {{"family", "tag36h11"}, {"id", tag.id}, {"size_mm", 1e3 * tag.size_m}};
  doc["intrinsics"] = IntrinsicsJson(in);
  return doc;
}

// ... and, simulated, the error against the camera's true pose.
void AddSimulated(nlohmann::json& doc, const rig::EyeToHandResult& r, const Eigen::Isometry3d& X_bc_true,
                  const CalibrateOptions& opt, int views_rendered) {
  const Eigen::Vector2d err = rig::PoseDifference(X_bc_true, r.X_bc);
  doc["translation_error_mm"] = err(0);
  doc["rotation_error_deg"] = err(1);
  doc["simulated"] = {{"scenario", opt.simulate},     {"poses", opt.poses},
                      {"views_rendered", views_rendered}, {"pose_noise_mm", opt.pose_noise_mm},
                      {"pose_noise_deg", opt.pose_noise_deg}, {"seed", opt.seed},
                      {"note", "translation_error_mm / rotation_error_deg: X_bc against the camera's true pose"}};
}

// --save-views: the views as `calibrate --views DIR` reads them (the rig's procedure).
struct SavedViews {
  std::string dir;
  nlohmann::json list = nlohmann::json::array();
  void Add(const RgbdFrame& image, const Eigen::Isometry3d& X_be) {
    if (dir.empty()) return;
    char name[32];
    std::snprintf(name, sizeof name, "view-%03zu.png", list.size());
    cv::Mat rgb(image.height, image.width, CV_8UC3, const_cast<uint8_t*>(image.rgb.data())), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    if (!cv::imwrite((std::filesystem::path(dir) / name).string(), bgr))
      throw std::runtime_error("--save-views: cannot write " + dir + "/" + name);
    list.push_back({{"image", name}, {"X_be", io::PoseRows(X_be)}});
  }
  void Finish(const CameraIntrinsics& in, const rig::TagSpec& tag, const nlohmann::json& capture = nullptr) const {
    if (dir.empty()) return;
    nlohmann::json doc = {{"intrinsics", IntrinsicsJson(in)},
                          {"tag", {{"id", tag.id}, {"size_mm", 1e3 * tag.size_m}}},
                          {"views", list}};
    if (!capture.is_null()) doc["capture"] = capture;
    io::WriteFileAtomic((std::filesystem::path(dir) / "views.json").string(), doc.dump(2) + "\n");
  }
};

// Solves, writes the file (with `extra` keys), prints the line. 0, or 3 (too few views).
int SolveAndWrite(const std::vector<Eigen::Isometry3d>& X_be, const std::vector<Eigen::Isometry3d>& X_ct,
                  int views_total, const CameraIntrinsics& in, const rig::TagSpec& tag, const CalibrateOptions& opt,
                  const std::function<void(nlohmann::json&, const rig::EyeToHandResult&)>& extra) {
  const rig::EyeToHandResult r = rig::SolveEyeToHand(X_be, X_ct);
  if (!r.ok) {
    std::cerr << "softservo calibrate: " << r.reason << " (" << X_ct.size() << " of " << views_total
              << " views with the tag); nothing written\n";
    return 3;
  }
  nlohmann::json doc = CalibrationJson(r, in, tag);
  if (extra) extra(doc, r);
  // merged: X_b_table, X_e_tip and any other step's entries already in the file stay
  try {
    io::MergeCalibrationFile(opt.out, doc, io::kEyeToHandEntries);
  } catch (const io::IoError&) {
    throw;
  } catch (const std::runtime_error& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 2;
  }
  if (!opt.quiet) {
    std::printf("calibrate: %d of %d views, residual %.3f mm / %.3f deg RMS", r.views, views_total,
                r.residual_translation_mm, r.residual_rotation_deg);
    if (doc.contains("translation_error_mm"))
      std::printf(", error %.3f mm / %.3f deg against the true pose", doc["translation_error_mm"].get<double>(),
                  doc["rotation_error_deg"].get<double>());
    std::printf(" -> %s\n", opt.out.c_str());
  }
  return 0;
}

// --views DIR: images and the tool poses the robot reported (DIR/views.json).
int RunViewsCalibration(const CalibrateOptions& opt) {
  const std::string path = (std::filesystem::path(opt.views) / "views.json").string();
  nlohmann::json doc;
  try {
    doc = io::LoadJsonWithBase(path);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 2;
  }
  CameraIntrinsics in;
  rig::TagSpec tag;
  std::vector<Eigen::Isometry3d> X_be, X_ct;
  int total = 0;
  try {
    io::JsonReader r(doc, path);
    in.width = r.Integer("/intrinsics/width_px", in.width, 16, 8192);
    in.height = r.Integer("/intrinsics/height_px", in.height, 16, 8192);
    in.fx = r.Number("/intrinsics/fx_px", in.fx, 1, 1e5, "px");
    in.fy = r.Number("/intrinsics/fy_px", in.fy, 1, 1e5, "px");
    in.cx = r.Number("/intrinsics/cx_px", 0.5 * in.width - 0.5, -1e5, 1e5, "px");
    in.cy = r.Number("/intrinsics/cy_px", 0.5 * in.height - 0.5, -1e5, 1e5, "px");
    tag.id = r.Integer("/tag/id", 0, 0, 586);
    tag.size_m = 1e-3 * r.Number("/tag/size_mm", 1e3 * tag.size_m, 5, 500, "mm");
    r.Ignore("/views");
    r.Ignore("/capture");  // how the views were taken (calibrate --capture); its X_bc_true is read below
    r.Finish();
    if (!doc.contains("views") || !doc["views"].is_array()) throw std::runtime_error(path + ": /views: expected an array");
    total = static_cast<int>(doc["views"].size());
    for (int i = 0; i < total; ++i) {
      const std::string at = "/views/" + std::to_string(i);
      const nlohmann::json& v = doc["views"][i];
      if (!v.is_object() || !v.contains("image") || !v["image"].is_string())
        throw std::runtime_error(path + ": " + at + "/image: expected a file name");
      const Eigen::Isometry3d pose = io::ReadPose(doc, path, at + "/X_be");
      const std::string image_path = (std::filesystem::path(opt.views) / v["image"].get<std::string>()).string();
      cv::Mat bgr = cv::imread(image_path, cv::IMREAD_COLOR);
      if (bgr.empty()) throw std::runtime_error(path + ": " + at + "/image: " + image_path + ": not a readable image");
      RgbdFrame frame;
      frame.width = bgr.cols;
      frame.height = bgr.rows;
      frame.rgb.resize(3 * static_cast<size_t>(bgr.cols) * bgr.rows);
      cv::Mat rgb(bgr.rows, bgr.cols, CV_8UC3, frame.rgb.data());
      cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
      const rig::TagDetection d = rig::DetectTag(frame, in, tag);
      if (!d.found) {
        if (!opt.quiet) std::cerr << "[calibrate] " << image_path << ": " << d.reason << " (view skipped)\n";
        continue;
      }
      X_be.push_back(pose);
      X_ct.push_back(d.X_ct);
    }
  } catch (const std::exception& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 2;
  }
  // views of the virtual camera (calibrate --capture) know the camera's true pose
  std::optional<Eigen::Isometry3d> X_bc_true;
  try {
    if (doc.contains("capture") && doc["capture"].is_object() && doc["capture"].contains("X_bc_true"))
      X_bc_true = io::ReadPose(doc, path, "/capture/X_bc_true");
  } catch (const std::exception& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 2;
  }
  return SolveAndWrite(X_be, X_ct, total, in, tag, opt, [&](nlohmann::json& out, const rig::EyeToHandResult& r) {
    out["source"] = {{"views", opt.views}};
    if (!X_bc_true) return;
    const Eigen::Vector2d err = rig::PoseDifference(*X_bc_true, r.X_bc);
    out["translation_error_mm"] = err(0);
    out["rotation_error_deg"] = err(1);
    out["note"] = "translation_error_mm / rotation_error_deg: X_bc against the virtual camera's true pose";
  });
}

int RunSimulatedCalibration(const CalibrateOptions& opt) {
  Scenario scenario;
  try {
    scenario = LoadScenario(opt.simulate, opt.overrides);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo calibrate: invalid scenario (nothing written):\n" << e.what() << "\n";
    return 2;
  }
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[calibrate] " << line << "\n";
  };
  // the scene only (the settled truth): the calibration has its own camera
  const SettledTruth truth = BuildSettledTruth(scenario, opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir, log);
  const CameraScenario& cam = scenario.camera;
  const Eigen::Isometry3d X_bc = sim::CameraLookAt(cam.eye, cam.target);
  const sim::SensorNoise noise = CameraImageNoise(cam);
  sim::VirtualCamera camera(cam.intrinsics, X_bc, sim::SensorNoise::None(), opt.seed, truth.mesh,
                            truth.state.x, SurfacePoint(scenario, scenario.feature_xy), cam.marker_radius);
  const sim::SensorModel sensor(noise);
  std::mt19937_64 rng(opt.seed * 0x9E3779B97F4A7C15ull + 7);
  const double tag_size = 1e-3 * opt.tag_size_mm;
  const std::vector<Eigen::Isometry3d> X_bt = TagPoses(X_bc, cam.intrinsics, tag_size, opt.poses, rng);
  const Eigen::Isometry3d X_et = TagOnTool();
  std::vector<Eigen::Isometry3d> X_be_reported, X_ct_measured;
  RgbdFrame image;
  SavedViews saved{opt.save_views};
  if (!opt.save_views.empty()) std::filesystem::create_directories(opt.save_views);
  for (size_t i = 0; i < X_bt.size(); ++i) {
    const Eigen::Isometry3d X_be = X_bt[i] * X_et.inverse();
    RenderView(camera, sensor, truth, X_be, X_bc.inverse() * X_bt[i], tag_size, opt.tag_id, rng(), image);
    const rig::TagDetection d = rig::DetectTag(image, cam.intrinsics, {opt.tag_id, tag_size});
    const Eigen::Isometry3d reported = Reported(X_be, opt, rng);
    saved.Add(image, reported);
    if (!d.found) {
      log("view " + std::to_string(i) + ": " + d.reason + " (view skipped)");
      continue;
    }
    X_be_reported.push_back(reported);
    X_ct_measured.push_back(d.X_ct);
  }
  const rig::TagSpec tag{opt.tag_id, tag_size};
  saved.Finish(cam.intrinsics, tag);
  const int views = static_cast<int>(X_bt.size());
  return SolveAndWrite(X_be_reported, X_ct_measured, views, cam.intrinsics, tag, opt,
                       [&](nlohmann::json& doc, const rig::EyeToHandResult& r) { AddSimulated(doc, r, X_bc, opt, views); });
}

// --capture: the arm carries the tag through N poses around its start, each image stored
// with the tip pose the robot reports (views.json, as --views reads it). The devices come
// from the registry (tools/devices.h); the arm moves under the rig's guards
// (rig/arm_guard.h: timed driver calls, the watchdog, the force rules on every sample, the
// workspace box at the stick's tip, joints off their limits, the stop on a signal).

constexpr double kCaptureDt = 1.0 / 30;   // [s] the motion's command period
constexpr double kReachedMm = 1.0;        // a pose is reached within this [mm] ...
constexpr double kReachedDeg = 0.3;       // ... and this [deg] (the reported pose is what counts)
constexpr double kPoseTimeout = 60;       // [s] of arm time to reach one pose
constexpr double kCaptureGain = 2.5;      // [1/s] proportional approach
constexpr double kCaptureLift = 0.08;     // [m] a simulated arm starts this far above the manipulated point
constexpr double kJointMarginRad = 2 * M_PI / 180;
constexpr int kRefusedCapture = 4;

// What a capture moves and sees. Destroyed in reverse: the frames (which read the guarded
// arm), the guards, then the devices.
struct Capture {
  devices::Choice<Arm> arm_choice;
  devices::Choice<FrameSource> camera_choice;
  devices::Choice<ForceSource> force_choice;
  std::unique_ptr<sim::VirtualLab> lab;           // --camera virtual: the scene
  std::unique_ptr<Arm> device;                    // the registry's arm
  std::unique_ptr<ForceSource> force;
  std::unique_ptr<rig::GuardedArm> arm;           // what the capture commands
  std::unique_ptr<FrameSource> frames;
  CameraIntrinsics intrinsics;
  Eigen::Isometry3d X_bc_true = Eigen::Isometry3d::Identity();  // (virtual) the camera's true pose
  Eigen::Isometry3d X_et = Eigen::Isometry3d::Identity();       // (virtual) the tag on the tool
  rig::SafetyLimits limits;
};

// The capture's target poses: the start moved by up to 0.6 x the box per axis and turned
// by tilt/2 .. tilt about a random axis through the tip.
std::vector<Eigen::Isometry3d> CapturePoses(const Eigen::Isometry3d& start, const CalibrateOptions& opt) {
  std::mt19937_64 rng(opt.seed * 0x9E3779B97F4A7C15ull + 13);
  std::uniform_real_distribution<double> offset(-0.6e-3 * opt.box_mm, 0.6e-3 * opt.box_mm);
  std::uniform_real_distribution<double> tilt(0.5 * opt.tilt_deg, opt.tilt_deg);
  std::vector<Eigen::Isometry3d> poses;
  for (int k = 0; k < opt.poses; ++k) {
    Eigen::Isometry3d X = start;
    X.translation() += Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
    X.linear() = RandomRotation(rng, tilt(rng), false) * start.linear();
    poses.push_back(X);
  }
  return poses;
}

// Moves the tip to `target` (speed and turn rate limited), then holds still. "" or why the
// motion ended; a guard's stop is thrown by the guarded arm (ArmError with its reason).
// `steps`: the commands sent so far (the tests' fault seam counts them).
std::string MoveTo(Arm& arm, const Eigen::Isometry3d& target, const CalibrateOptions& opt, int& steps) {
  const double v_max = 1e-3 * opt.speed_mm_s, w_max = opt.turn_deg_s * M_PI / 180;
  for (double t = 0; t < kPoseTimeout; t += kCaptureDt) {
    if (const int sig = signals::StopSignal(); sig != 0)
      return std::string("interrupted by ") + signals::StopSignalName(sig);
    const Eigen::Isometry3d X = arm.TipPose();
    const Eigen::Vector3d e_p = target.translation() - X.translation();
    const Eigen::AngleAxisd e_r(target.linear() * X.linear().transpose());
    if (1e3 * e_p.norm() < kReachedMm && e_r.angle() * 180 / M_PI < kReachedDeg) {
      arm.SetTipTwist(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
      return "";
    }
    Eigen::Vector3d v = kCaptureGain * e_p, w = kCaptureGain * e_r.angle() * e_r.axis();
    if (v.norm() > v_max) v *= v_max / v.norm();
    if (w.norm() > w_max) w *= w_max / w.norm();
    arm.SetTipTwist(v, w);  // (the guards: the box over the time the arm may hold it, the force, the joints)
    arm.Wait(kCaptureDt);
    test_seams::RigFrameTestFault(++steps, kCaptureDt);
  }
  return "pose not reached within " + std::to_string(static_cast<int>(kPoseTimeout)) + " s";
}

int CaptureRefused(const std::string& message, int code = 2) {
  std::cerr << "softservo calibrate --capture: " << message << "; nothing written\n";
  return code;
}

// The devices the options name (the registry; a capture sees the tag live: no recorded
// session) and the combinations that make sense: 0, or the exit code (message printed).
int ChooseCaptureDevices(const CalibrateOptions& opt, Capture& cap) {
  using devices::Source;
  try {
    cap.arm_choice = devices::Find(devices::Arms(), "--arm", opt.arm);
    cap.camera_choice = devices::Find(devices::Cameras(), "--camera", opt.camera,
                                      [](const devices::CameraEntry& e) { return e.source != Source::kRecorded; });
    devices::Filter<ForceSource> live = [](const devices::ForceEntry& e) { return e.source != Source::kRecorded; };
    if (!opt.force.empty()) cap.force_choice = devices::Find(devices::Forces(), "--force", opt.force, live);
  } catch (const devices::DeviceError& e) {
    return CaptureRefused(e.what());
  }
  const bool real_arm = cap.arm_choice.real();
  const devices::Choice<FrameSource>& camera = cap.camera_choice;
  const std::string arm = "--arm " + std::string(cap.arm_choice.entry->name);
  if (const std::string why = devices::TestFaultRefusal(cap.arm_choice); !why.empty())
    return CaptureRefused(why, kRefusedCapture);
  if (camera.from(Source::kLab) && real_arm)
    return CaptureRefused("--camera virtual renders a simulated scene: it needs a simulated arm (" +
                          devices::Choices(devices::Arms(), [](const devices::ArmEntry& e) { return !e.real(); }) +
                          ")");
  if (camera.from(Source::kLab) && opt.scenario.empty())
    return CaptureRefused("--camera virtual needs --scenario FILE (the scene and the camera it renders)");
  if (camera.real() && !real_arm)
    return CaptureRefused("--camera " + std::string(camera.entry->name) + " sees the real tag: it needs a real arm");
  if (cap.force_choice.from(Source::kLab) && !camera.from(Source::kLab))
    return CaptureRefused("--force virtual needs --camera virtual (the virtual sensor reads the simulated object)");
  if (!cap.force_choice && camera.from(Source::kLab))  // the lab's own sensor
    cap.force_choice = devices::Find(devices::Forces(), "--force", "virtual");
  if (real_arm && !opt.confirm_limits)
    return CaptureRefused(arm + " moves a real robot: check --box-mm, --speed-mm, --turn-deg, --tilt-deg and "
                          "--force-cutoff, then give --confirm-limits", kRefusedCapture);
  if (real_arm && !cap.force_choice.real())
    return CaptureRefused(arm + " needs a real force sensor (--force netft:HOST[:PORT]): its force rules stop the "
                          "arm on a collision", kRefusedCapture);
  if (real_arm && opt.calibration.empty())
    return CaptureRefused(arm + " needs --calibration FILE with X_e_tip (the stick's tip on the flange): the "
                          "workspace box is kept at the tip", kRefusedCapture);
  if (std::string why = devices::BuildRefusal(cap.arm_choice, "--arm"); !why.empty())
    return CaptureRefused(why, real_arm ? kRefusedCapture : 2);
  if (std::string why = devices::BuildRefusal(camera, "--camera"); !why.empty()) return CaptureRefused(why);
  return 0;
}

// The tip's box [m]: +- --box-mm around the start, within the scenario's workspace box
// (/robot/workspace_*_mm, table frame = the simulated arms' frame) and above its floor.
void CaptureBox(const CalibrateOptions& opt, const Eigen::Vector3d& start, const Scenario* scenario,
                rig::SafetyLimits& l) {
  l.box_min = start - Eigen::Vector3d::Constant(1e-3 * opt.box_mm);
  l.box_max = start + Eigen::Vector3d::Constant(1e-3 * opt.box_mm);
  if (!scenario) return;
  l.box_min = l.box_min.cwiseMax(scenario->robot.box_min);
  l.box_max = l.box_max.cwiseMin(scenario->robot.box_max);
  if (std::isfinite(scenario->robot.min_tip_z)) l.box_min.z() = std::max(l.box_min.z(), scenario->robot.min_tip_z);
}

// The devices, made (the registry's factories) and guarded (rig/arm_guard.h), or throws.
void MakeCaptureDevices(const CalibrateOptions& opt, Capture& cap) {
  devices::Parts parts;
  parts.netft.http_port = opt.force_http_port;
  std::optional<Scenario> scenario;
  if (cap.camera_choice.from(devices::Source::kLab)) {
    scenario = LoadScenario(opt.scenario, opt.overrides);
    auto log = [&](const std::string& line) {
      if (!opt.quiet) std::cerr << "[calibrate] " << line << "\n";
    };
    SettledTruth truth = BuildSettledTruth(*scenario, opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir, log);
    cap.lab = std::make_unique<sim::VirtualLab>(*scenario, std::move(truth), 1);
    parts.lab = cap.lab.get();
    // a simulated arm above the manipulated point, holding the scene's stick (/robot/stick_length_mm)
    const Eigen::Vector3d tip = cap.lab->ToolTip() + Eigen::Vector3d(0, 0, kCaptureLift);
    parts.mount = devices::PlaceArm(tip, cap.lab->StickDirection(), scenario->stick_length);
  } else {
    // the robot in its base frame, the stick's tip as its tool (the box is kept there)
    const nlohmann::json doc = io::LoadJsonWithBase(opt.calibration);
    parts.mount.eMc = io::ReadPose(doc, opt.calibration, "/X_e_tip");
  }
  // a real sensor answers (and is tared) before the arm is made
  cap.force = devices::MakeForce(cap.force_choice, parts);
  if (cap.force_choice.real()) {
    std::string why;
    if (!cap.force->Bias(&why)) throw std::runtime_error(why);
  }
  cap.device = devices::MakeArm(cap.arm_choice, parts);
  const Eigen::Vector3d start = cap.device->TipPose().translation();
  rig::SafetyLimits& l = cap.limits;
  CaptureBox(opt, start, scenario ? &*scenario : nullptr, l);
  l.force_cutoff_n = opt.force_cutoff_n;
  l.joint_margin_rad = kJointMarginRad;
  cap.arm = std::make_unique<rig::GuardedArm>(*cap.device, *cap.force, l, kCaptureDt);
  if (cap.lab) {
    // the tag on a bracket of the tool, facing the camera at the start 0.35 m along its
    // optical axis (in full view, as --simulate's tags are)
    cap.X_bc_true = cap.lab->CameraPoseTrue();
    cap.intrinsics = cap.lab->Intrinsics();
    Eigen::Isometry3d X_bt = Eigen::Isometry3d::Identity();
    X_bt.linear() = cap.X_bc_true.linear() * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
    X_bt.translation() = cap.X_bc_true * Eigen::Vector3d(0, 0, 0.35);
    cap.X_et = cap.arm->TipPose().inverse() * X_bt;
    const double size = 1e-3 * opt.tag_size_mm;
    auto draw = [&cap, size, id = opt.tag_id](RgbdFrame& ideal, const Eigen::Isometry3d& X_be) {
      DrawAprilTag(ideal, cap.intrinsics, cap.X_bc_true.inverse() * X_be * cap.X_et, size, id);
    };
    cap.frames = cap.lab->MakeViewFrames(*cap.arm, draw, opt.seed * 0x9E3779B97F4A7C15ull + 17);
  } else {
    parts.arm = cap.arm.get();
    cap.frames = devices::MakeCamera(cap.camera_choice, parts);
    cap.intrinsics = cap.frames->Intrinsics();
  }
}

// Every target's tip inside the box, before the arm moves: "" or the first one outside.
std::string TargetsOutsideBox(const std::vector<Eigen::Isometry3d>& targets, const rig::SafetyLimits& l) {
  for (size_t k = 0; k < targets.size(); ++k) {
    const Eigen::Vector3d p = targets[k].translation();
    if ((p.array() >= l.box_min.array()).all() && (p.array() <= l.box_max.array()).all()) continue;
    char s[400];
    std::snprintf(s, sizeof s, "capture pose %zu's tip (%.1f, %.1f, %.1f) mm is outside the workspace box "
                  "[%.1f, %.1f] x [%.1f, %.1f] x [%.1f, %.1f] mm (--box-mm around the start, within the scenario's "
                  "/robot/workspace_*_mm and floor); expected every pose inside it: the arm did not move",
                  k, 1e3 * p.x(), 1e3 * p.y(), 1e3 * p.z(), 1e3 * l.box_min.x(), 1e3 * l.box_max.x(),
                  1e3 * l.box_min.y(), 1e3 * l.box_max.y(), 1e3 * l.box_min.z(), 1e3 * l.box_max.z());
    return s;
  }
  return "";
}

// The capture's record in views.json (and, virtual, the camera's true pose for the error).
nlohmann::json CaptureJson(const CalibrateOptions& opt, const Capture& cap, const Eigen::Isometry3d& start) {
  const Eigen::Vector3d p = 1e3 * start.translation();
  nlohmann::json j = {{"arm", cap.arm->Name()},
                      {"camera", opt.camera},
                      {"poses", opt.poses},
                      {"box_mm", opt.box_mm},
                      {"speed_mm_per_s", opt.speed_mm_s},
                      {"turn_deg_per_s", opt.turn_deg_s},
                      {"tilt_deg", opt.tilt_deg},
                      {"seed", opt.seed},
                      {"start_tip_mm", io::JsonArray(p)}};
  if (cap.lab) {
    j["scenario"] = opt.scenario;
    j["X_bc_true"] = io::PoseRows(cap.X_bc_true);
  }
  return j;
}

// The stop hook (tools/signals.h): a stop signal stops the arm at once and latches.
void StopCaptureOnSignal(void* guard, int sig) {
  static_cast<rig::ArmGuard*>(guard)->Latch(
      {rig::SafetyStopKind::kSignal, std::string("interrupted by ") + signals::StopSignalName(sig)});
}

int RunCaptureCalibration(const CalibrateOptions& opt) {
  Capture cap;
  if (const int code = ChooseCaptureDevices(opt, cap); code != 0) return code;
  try {
    MakeCaptureDevices(opt, cap);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo calibrate --capture: invalid scenario (nothing written):\n" << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    return CaptureRefused(e.what(), 3);
  }
  // from here a stop signal stops the arm at once (the hook) and ends the capture
  const int hook = signals::AddStopHook(StopCaptureOnSignal, &cap.arm->guard());
  signals::ClearStopAction();
  const Eigen::Isometry3d start = cap.arm->TipPose();
  const std::vector<Eigen::Isometry3d> targets = CapturePoses(start, opt);
  if (const std::string why = TargetsOutsideBox(targets, cap.limits); !why.empty()) {
    signals::RemoveStopHook(hook);
    return CaptureRefused(why, kRefusedCapture);
  }
  std::filesystem::create_directories(opt.out);
  SavedViews saved{opt.out};
  RgbdFrame image;
  std::string why;
  int steps = 0;
  try {
    for (size_t k = 0; k < targets.size() && why.empty(); ++k) {
      why = MoveTo(*cap.arm, targets[k], opt, steps);
      if (!why.empty()) break;
      cap.arm->Wait(0.1);  // settle
      const Eigen::Isometry3d reported = cap.arm->TipPose();
      std::string grab_why;
      const GrabStatus status = cap.frames->Grab(image, 1.0, &grab_why);
      if (status != GrabStatus::kOk)
        throw std::runtime_error(cap.frames->Name() + ": grab " + GrabStatusName(status) +
                                 (grab_why.empty() ? "" : ": " + grab_why));
      saved.Add(image, reported);
      if (!opt.quiet) {
        const Eigen::Vector3d d = 1e3 * (reported.translation() - start.translation());
        std::fprintf(stderr, "[calibrate] pose %zu: tip %+.1f %+.1f %+.1f mm from the start, turned %.1f deg\n", k, d.x(),
                     d.y(), d.z(), Eigen::AngleAxisd(reported.linear() * start.linear().transpose()).angle() * 180 / M_PI);
      }
    }
  } catch (const std::exception& e) {
    why = e.what();
  }
  cap.arm->guard().Shutdown();  // zero velocity, the stopped state; the watchdog and the monitor end
  signals::RemoveStopHook(hook);
  const rig::SafetyStop stop = cap.arm->guard().stop();
  if (!why.empty()) {
    std::cerr << "softservo calibrate --capture: arm stopped after " << saved.list.size() << " of " << opt.poses
              << " poses: " << why;
    if (stop) std::cerr << " (stop: " << rig::SafetyStopName(stop.kind) << ")";
    std::cerr << "; views.json not written\n";
    return 3;
  }
  saved.Finish(cap.intrinsics, {opt.tag_id, 1e-3 * opt.tag_size_mm}, CaptureJson(opt, cap, start));
  if (!opt.quiet)
    std::printf("calibrate --capture: %zu views (arm %s, camera %s, force %s) -> %s/views.json\n", saved.list.size(),
                cap.arm->Name().c_str(), opt.camera.c_str(), cap.force->Name().c_str(), opt.out.c_str());
  return 0;
}

#endif  // SOFTSERVO_HAVE_VISP

int RunCalibrate(const CalibrateOptions& opt) {
#ifdef SOFTSERVO_HAVE_VISP
  try {
    if (!opt.views.empty()) return RunViewsCalibration(opt);
    if (opt.capture) return RunCaptureCalibration(opt);
    return RunSimulatedCalibration(opt);
  } catch (const std::exception& e) {
    std::cerr << "softservo calibrate: " << e.what() << "\n";
    return 3;
  }
#else
  (void)opt;
  std::cerr << "softservo calibrate: built without ViSP (libvisp-dev): no AprilTag detector, no hand-eye solver\n";
  return 4;
#endif
}

}  // namespace

void AddCalibrateCommand(CLI::App& app) {
  auto opt = std::make_shared<CalibrateOptions>();
  CLI::App* cmd = app.add_subcommand(
      "calibrate", "Eye-to-hand calibration from AprilTag views of the tool: --capture them with the arm, solve from --views DIR, or --simulate on the virtual camera");
  auto* simulate = cmd->add_option("--simulate", opt->simulate, "Scenario whose virtual camera renders the tag views (JSON)")
                       ->check(CLI::ExistingFile);
  auto* views = cmd->add_option("--views", opt->views,
                                "Folder of views.json (intrinsics, tag, views: image + the tool pose X_be) and its images")
                    ->check(CLI::ExistingDirectory);
  simulate->excludes(views);
  cmd->add_option("--save-views", opt->save_views, "With --simulate: also write the views as --views reads them")
      ->needs(simulate);
  auto* capture = cmd->add_flag("--capture", opt->capture,
                                "Move the arm through --poses poses in a box around its start and store each image with "
                                "the tool pose the robot reports in --out DIR (views.json, as --views reads it)");
  capture->excludes(simulate)->excludes(views);
  cmd->add_option("--out,-o", opt->out,
                  "Calibration file to write, merged into when it exists (JSON); with --capture the views' folder")
      ->required();
  // the arm-only steps, X_b_table and X_e_tip (tools/calibrate_points.h)
  const std::shared_ptr<CalibratePointsOptions> points = AddCalibratePointsOptions(*cmd);
  for (CLI::Option* step : {points->table_option, points->pivot_option}) step->excludes(simulate)->excludes(views)->excludes(capture);
  // (--arm also names the arm --table-points / --pivot read their poses from: checked there)
  CLI::Option* arm = cmd->add_option("--arm", opt->arm, "With --capture (which moves it) or --table-points / --pivot "
                                                        "without a FILE (which only read its poses), the arm: " +
                                                            devices::Help(devices::Arms()));
  const devices::Filter<FrameSource> live = [](const devices::CameraEntry& e) {
    return e.source != devices::Source::kRecorded;
  };
  cmd->add_option("--camera", opt->camera, "With --capture, the camera: " + devices::Help(devices::Cameras(), live) +
                                               " (virtual renders --scenario's scene)")
      ->needs(capture);
  cmd->add_option("--force", opt->force, "With --capture, the force sensor whose rules stop the arm: virtual (the "
                                         "default with --camera virtual) or netft:HOST[:PORT] (needed by a real arm)")
      ->needs(capture);
  cmd->add_option("--force-http-port", opt->force_http_port, "With --capture: the Net F/T's web server port "
                                                             "(netftapi2.xml)")
      ->check(CLI::Range(1, 65535))
      ->needs(capture);
  cmd->add_option("--force-cutoff", opt->force_cutoff_n, "With --capture: stop the arm above this force [N] (the tag "
                                                         "touches nothing)")
      ->check(CLI::Range(0.1, 1e3))
      ->needs(capture);
  cmd->add_option("--calibration", opt->calibration, "With --capture --arm viper850: the file whose X_e_tip (the "
                                                     "stick's tip on the flange) the workspace box is kept at")
      ->check(CLI::ExistingFile)
      ->needs(capture);
  cmd->add_option("--scenario", opt->scenario, "With --capture --camera virtual: the scene and camera (JSON)")
      ->check(CLI::ExistingFile)
      ->needs(capture);
  cmd->add_option("--box-mm", opt->box_mm, "With --capture: the tip stays within +- this of its start, per axis [mm]")
      ->check(CLI::Range(5.0, 300.0));
  cmd->add_option("--speed-mm", opt->speed_mm_s, "With --capture: the tip's top speed [mm/s]")->check(CLI::Range(1.0, 100.0));
  cmd->add_option("--turn-deg", opt->turn_deg_s, "With --capture: the tool's top turn rate [deg/s]")
      ->check(CLI::Range(1.0, 45.0));
  cmd->add_option("--tilt-deg", opt->tilt_deg, "With --capture: the poses turn the tool by tilt/2 .. tilt [deg]")
      ->check(CLI::Range(2.0, 45.0));
  cmd->add_flag("--confirm-limits", opt->confirm_limits, "With --capture --arm viper850: confirm the box and speeds");
  cmd->add_option("--poses", opt->poses, "Tool poses (views)")->check(CLI::Range(3, 1000));
  cmd->add_option("--pose-noise-mm", opt->pose_noise_mm, "Std of the tool position the robot reports, per axis [mm]")
      ->check(CLI::Range(0.0, 100.0));
  cmd->add_option("--pose-noise-deg", opt->pose_noise_deg, "Std of the tool rotation the robot reports [deg]")
      ->check(CLI::Range(0.0, 45.0));
  cmd->add_option("--seed", opt->seed, "Seed of the poses, the image noise and the pose noise");
  cmd->add_option("--tag-size-mm", opt->tag_size_mm, "Side of the tag's black square [mm]")->check(CLI::Range(5.0, 500.0));
  cmd->add_option("--tag-id", opt->tag_id, "tag36h11 id")->check(CLI::Range(0, 586));
  cmd->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  cmd->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  cmd->add_flag("--quiet,-q", opt->quiet, "No progress output");
  cmd->callback([opt, points, arm] {
    if (opt->simulate.empty() && opt->views.empty() && !opt->capture && !points->Given()) {
      std::cerr << "softservo calibrate: give --simulate SCENARIO, --views DIR, --capture, --table-points [FILE] or "
                   "--pivot [FILE]\n";
      throw CLI::RuntimeError(2);
    }
    if (arm->count() > 0 && !opt->capture && !points->Given()) {
      std::cerr << "softservo calibrate: --arm: expected with --capture, or with --table-points / --pivot (the poses "
                   "read from the arm)\n";
      throw CLI::RuntimeError(2);
    }
    const int code = points->Given() ? RunCalibratePoints(*points, opt->out, arm->count() > 0 ? opt->arm : "", opt->quiet)
                                     : RunCalibrate(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

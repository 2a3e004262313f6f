// Recorded sessions (docs/commands.md#record): every camera frame of a run — what perception saw
// — with what the loop needs to replay it offline, and the replay itself.
//
// A session folder:
//   session.json   {"format": "softservo-session", "version": 2, "source", "intrinsics",
//                   "X_bc_est" (4 x 4: the camera pose perception used), "desired_m",
//                   "stick_direction", "stick_radius_m", "frame_dt_s", "depth": "png16-units",
//                   "frames": N (null until the recording is finished)}
//   config.json    the resolved scenario of the run (softservo run / rig's config.json)
//   calibration.json  a copy of the calibration file, when the run had one
//   frames/NNNNNN.json        frame NNNNNN (loop frame b): t_s, image_index, stamp_s,
//                             width_px, height_px, depth_scale_m, tool_tip_m, force_n,
//                             tool_at_floor, sensing_valid, commanded_velocity_mps,
//                             tool_displacement_m
//   frames/NNNNNN-color.png   8-bit RGB
//   frames/NNNNNN-depth.png   16-bit grey: the sensor's raw depth units (0 = missing), of
//                             depth_scale_m metres each (a RealSense's Z16 stream and its
//                             depth scale; the virtual camera's mm and 0.001)
// Numbers in JSON with 17 significant digits (they round-trip).
//
// Depth: a frame is stored as the raw units its depth was made from (rig/depth_units.h:
// depth_m = float(units * depth_scale_m)), and a replayed frame's depth_m and depth_mm
// are made from them by that same conversion: a replay perceives bit for bit the frame
// the run perceived (a D435 at 0.001f or 0.0001 m per unit, the virtual camera at 1 mm),
// and a replayed simulated run's commands are bit-identical. A frame whose depth is not
// whole units at its scale (a simulated camera without the 1 mm quantisation) cannot be
// recorded losslessly and is refused (SessionWriter::Add throws). Version 1 sessions
// (depth "png16-mm", no depth_scale_m) are read as units of 1 mm, as they were written.
//
// OpenCV (PNG) and nlohmann/json only in session.cc.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/loop/camera_sensing.h"
#include "core/loop/closed_loop.h"
#include "core/perception/rgbd.h"
#include "core/devices/force_source.h"
#include "core/devices/frame_source.h"

namespace softservo::rig {

// A bad session: the message names the frame and the file.
class SessionError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// What a session says about its camera and task (session.json).
inline constexpr int kSessionVersion = 2;  // the version SessionWriter writes

struct SessionInfo {
  int version = kSessionVersion;        // as read (1: depth in mm; 2: raw units + scale)
  std::string source;                   // "run" (simulated) or "rig"
  CameraIntrinsics intrinsics;
  Eigen::Isometry3d X_bc_est = Eigen::Isometry3d::Identity();  // the camera pose perception used
  Eigen::Vector3d desired = Eigen::Vector3d::Zero();           // [m] x_f^des in the control frame
  Eigen::Vector3d stick_direction = Eigen::Vector3d::UnitZ();  // the stick's axis (b), tip -> robot
  double stick_radius_m = 0.004;
  double frame_dt = 1.0 / 30;           // [s]
  int frames = -1;                      // -1: the recording was not finished
};

// One frame's record besides its images.
struct SessionFrameMeta {
  int frame = 0;                        // loop frame b
  double t_s = 0;                       // [s] b * frame_dt
  int64_t image_index = -1;             // the camera's frame index (repeats on a stale frame)
  double stamp_s = 0;                   // the camera's time stamp [s]
  int width = 0, height = 0;            // [px]
  double depth_scale_m = 0.001;         // [m] per unit of the depth PNG (1 mm in a version 1 session)
  Eigen::Vector3d tool_tip = Eigen::Vector3d::Zero();      // [m] (b) when sensed
  double force_n = 0;                   // |F| [N] when sensed
  bool tool_at_floor = false;
  bool sensing_valid = false;           // the run's observation was valid
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();      // [m/s] commanded
  Eigen::Vector3d displacement = Eigen::Vector3d::Zero();  // [m] the tool's measured displacement
};

class SessionWriter {
 public:
  // Creates dir (and dir/frames), writes config.json, calibration.json (a copy of
  // `calibration_file` when not empty) and session.json with frames = null. Throws
  // std::runtime_error naming the path.
  SessionWriter(const std::string& dir, const SessionInfo& info, const std::string& config_json,
                const std::string& calibration_file = {});
  // Writes frame `meta.frame`'s images and record. Throws (naming the frame and the
  // first pixel) when the frame's depth is not whole units at its depth_scale_m (see the
  // header comment).
  void Add(const RgbdFrame& frame, const SessionFrameMeta& meta);
  // The desired point, when it is known only once the run has seen the feature (a rig's
  // task); written by Finish.
  void SetDesired(const Eigen::Vector3d& desired) { info_.desired = desired; }
  // session.json with the frame count (call once, at the run's end).
  void Finish();
  int frames() const { return frames_; }
  double seconds() const { return seconds_; }  // [s] wall time spent writing

 private:
  std::string dir_;
  SessionInfo info_;
  int frames_ = 0;
  double seconds_ = 0;
  std::vector<uint16_t> units_;  // scratch: a frame's raw depth
};

class SessionReader {
 public:
  // Reads session.json; throws SessionError (naming the file and the key).
  explicit SessionReader(const std::string& dir);
  // Reads every frame's record and decodes its images (sizes and types checked); throws
  // SessionError naming the first bad frame and file.
  void Validate() const;
  const SessionInfo& info() const { return info_; }
  const std::string& dir() const { return dir_; }
  std::string ConfigPath() const;
  SessionFrameMeta Meta(int frame) const;                 // throws SessionError
  void LoadFrame(int frame, RgbdFrame& out) const;        // images + index/stamp; throws SessionError

 private:
  std::string dir_;
  SessionInfo info_;
};

// The frames of a session, in order (`--camera SESSION`, and the replay).
class SessionFrameSource final : public FrameSource {
 public:
  explicit SessionFrameSource(const SessionReader& reader) : reader_(reader) {}
  std::string Name() const override { return reader_.dir(); }
  CameraIntrinsics Intrinsics() const override { return reader_.info().intrinsics; }
  bool Paced() const override { return false; }
  GrabStatus Grab(RgbdFrame& frame, double timeout_s, std::string* why) override;
  int next() const { return next_; }

 private:
  const SessionReader& reader_;
  int next_ = 0;
};

// The forces of a session, in step with its frames (`--camera SESSION` without a live
// sensor): the |F| recorded with the frame `frames` delivered last, along z (a session
// keeps the magnitude only); no reading before the first frame.
class SessionForceSource final : public ForceSource {
 public:
  SessionForceSource(const SessionReader& reader, const SessionFrameSource& frames) : reader_(reader), frames_(frames) {}
  std::string Name() const override { return "session"; }
  ForceReading Latest() override;
  bool Bias(std::string*) override { return true; }  // recorded tared

 private:
  const SessionReader& reader_;
  const SessionFrameSource& frames_;
};

// What a recording backend asks of the one it wraps after each Sense: the frame
// perception saw (valid until the next Sense) and the tool tip it was perceived with.
struct SensedFrame {
  const RgbdFrame* frame = nullptr;
  Eigen::Vector3d tool_tip = Eigen::Vector3d::Zero();  // [m] (b)
};

// A Backend that records every frame of the one it wraps (the simulated world, the rig):
// Sense, then Act, then the frame is written with the command and the displacement.
class RecordingBackend final : public Backend {
 public:
  RecordingBackend(Backend& inner, std::function<SensedFrame()> probe, SessionWriter& writer, double frame_dt);
  Observation Sense() override;
  Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) override;
  std::string Fault() const override { return inner_.Fault(); }
  bool SafetyStopped() const override { return inner_.SafetyStopped(); }
  std::vector<std::pair<std::string, double>> StageTimes() const override;
  void SetThreads(int threads) override { inner_.SetThreads(threads); }

 private:
  Backend& inner_;
  std::function<SensedFrame()> probe_;
  SessionWriter& writer_;
  double frame_dt_;
  int frame_ = 0;
  SensedFrame sensed_;
  Observation last_;
  double record_ms_ = 0;
};

// The replay: frames from the session through the same camera sensing; Act returns the
// recorded tool displacement and keeps the command. Past the session's end the
// observation is invalid and Fault() says so.
class ReplayBackend final : public Backend {
 public:
  ReplayBackend(const SessionReader& reader, PerceptionConfig perception);
  Observation Sense() override;
  Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) override;
  std::string Fault() const override { return fault_; }
  // the command the replay sent at each frame [m/s]
  const std::vector<Eigen::Vector3d>& commands() const { return commands_; }

 private:
  const SessionReader& reader_;
  SessionFrameSource source_;
  CameraSensing sensing_;
  RgbdFrame frame_;
  SessionFrameMeta meta_;
  std::vector<Eigen::Vector3d> commands_;
  std::string fault_;
};

}  // namespace softservo::rig

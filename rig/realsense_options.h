// What `rig --camera realsense` asks of a D435 (rig/realsense_frames.h), checked without
// librealsense2 (always built, so the checks are tested here): the device by its serial
// number, the stream size and rate, the depth visual preset, the warm-up frames; and the
// frame timing every camera's frames are counted by (early / late against 1 / fps).
#pragma once

#include <string>
#include <vector>

namespace softservo::rig {

struct RealSenseOptions {
  std::string serial;            // the device's serial number (RS2_CAMERA_INFO_SERIAL_NUMBER); "": the first found
  int width = 640, height = 480;  // [px] colour and depth (depth aligned to colour)
  int fps = 30;                  // [Hz] both streams: the scenario's /frame_rate_hz
  std::string preset;            // a D400 visual preset's name (RealSensePresetNames); "": the device's as it is
  int warmup_frames = 30;        // framesets grabbed and discarded after start (auto-exposure settles)
  std::string rate_source = "fps";  // where fps came from, as the messages name it ("/frame_rate_hz = 25")
};

// The rates [Hz] at which a D435 streams depth (Z16) and colour (RGB8) together at
// width x height, ascending; empty when it has no such pair of streams: both streams at
// 1280x720 (6, 15, 30); 848x480, 640x480, 640x360, 424x240 (6, 15, 30, 60) — depth alone
// would go to 90 Hz at these, the colour sensor stops at 60; 480x270 is depth's only,
// 1920x1080, 960x540, 320x240, 320x180 colour's only. The modes are the ones the device
// reports, as librealsense's unit-tests/dds/d435i.py lists them (depth_stream_profiles,
// color_stream_profiles: the D435i's stereo module and RGB camera, the D435's own; its
// RGB8 is converted from the colour sensor's YUYV at the same size and rate,
// src/ds5/ds5-color.cpp), and the D400 series datasheet's image format tables (337029,
// USB 3; USB 2 offers fewer).
std::vector<int> D435Rates(int width, int height);

// The D400 visual presets (RS2_OPTION_VISUAL_PRESET, rs2_rs400_visual_preset in
// librealsense's rs_option.h) by name, in the enum's order (index = the option's value):
// custom, default, hand, high-accuracy, high-density, medium-density, remove-ir-pattern.
const std::vector<std::string>& RealSensePresetNames();
// The preset's value, or -1 when `name` is none of them.
int RealSensePresetValue(const std::string& name);
// The presets a D435 takes: all but remove-ir-pattern, which librealsense applies only on
// the D400, D410, D415 and D460 (ds_advanced_mode_base::apply_preset throws "doesn't
// support Remove IR Pattern Preset" on others; a D435i reports the option's range as 0-5).
bool D435TakesPreset(const std::string& name);

// Every problem with the options, "; "-separated ("" when none), each naming what was
// expected and what came: a rate the D435 does not offer at the size (with the ones it
// does), a size it has no streams for, a preset a D435 does not take (with those it
// does), warm-up
// frames outside [0, 300], a serial number that is not 1-32 letters or digits.
// The rate is named by options.rate_source.
std::string CheckRealSenseOptions(const RealSenseOptions& options);

// A scenario's rate as a whole number of Hz (the D435 offers no fractional rate): the
// rate, or 0 when frame_rate_hz is not within 1e-9 of an integer.
int WholeRateHz(double frame_rate_hz);

// Early and late frames from their stamps: each frame's interval to the previous one
// against the period 1 / fps. A frame more than `tolerance` x the period early (interval
// < (1 - tolerance) / fps, a repeated or backward stamp included) counts early; more
// than `tolerance` x late (interval > (1 + tolerance) / fps) counts late, and the frames
// its gap skipped (round(interval x fps) - 1) count missed. The default tolerance, a
// quarter of the period (8.3 ms at 30 Hz), is far above a D435's stamp jitter (its
// hardware clock: well under a millisecond) and far below one missed frame (a whole
// period). The first frame has no interval.
struct FrameTimingCounts {
  long long frames = 0, early = 0, late = 0, missed = 0;
  double min_interval_s = 0, max_interval_s = 0;  // [s] over the intervals (0 when none)
};

class FrameTiming {
 public:
  explicit FrameTiming(double fps, double tolerance = 0.25);
  // One frame's stamp [s]; returns -1 early, +1 late, 0 on time (or the first frame).
  int Add(double stamp_s);
  const FrameTimingCounts& counts() const { return counts_; }
  double period_s() const { return period_s_; }
  double tolerance() const { return tolerance_; }

 private:
  double period_s_, tolerance_;
  bool have_previous_ = false;
  double previous_s_ = 0;
  FrameTimingCounts counts_;
};

}  // namespace softservo::rig

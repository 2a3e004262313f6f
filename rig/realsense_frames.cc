// librealsense2 frames (rig/realsense_frames.h). Compiled only with librealsense2.
#include "rig/realsense_frames.h"

#include <cstring>
#include <librealsense2/rs.hpp>
#include <stdexcept>
#include <string>

#include "rig/depth_units.h"

namespace softservo::rig {
namespace {

// RealSensePresetNames' order is rs2_rs400_visual_preset's (rig/realsense_options.h)
static_assert(RS2_RS400_VISUAL_PRESET_CUSTOM == 0 && RS2_RS400_VISUAL_PRESET_DEFAULT == 1 &&
              RS2_RS400_VISUAL_PRESET_HAND == 2 && RS2_RS400_VISUAL_PRESET_HIGH_ACCURACY == 3 &&
              RS2_RS400_VISUAL_PRESET_HIGH_DENSITY == 4 && RS2_RS400_VISUAL_PRESET_MEDIUM_DENSITY == 5 &&
              RS2_RS400_VISUAL_PRESET_REMOVE_IR_PATTERN == 6 && RS2_RS400_VISUAL_PRESET_COUNT == 7);

class RealSenseFrames final : public FrameSource {
 public:
  explicit RealSenseFrames(const RealSenseOptions& o) : align_(RS2_STREAM_COLOR) {
    rs2::config config;
    if (!o.serial.empty()) config.enable_device(o.serial);
    config.enable_stream(RS2_STREAM_COLOR, o.width, o.height, RS2_FORMAT_RGB8, o.fps);
    config.enable_stream(RS2_STREAM_DEPTH, o.width, o.height, RS2_FORMAT_Z16, o.fps);
    const rs2::pipeline_profile profile = pipe_.start(config);
    device_ = profile.get_device();
    name_ = "realsense";
    if (device_.supports(RS2_CAMERA_INFO_SERIAL_NUMBER))
      name_ += std::string(":") + device_.get_info(RS2_CAMERA_INFO_SERIAL_NUMBER);
    if (!o.preset.empty()) SetPreset(o.preset);
    const rs2_intrinsics in =
        profile.get_stream(RS2_STREAM_COLOR).as<rs2::video_stream_profile>().get_intrinsics();
    intrinsics_.width = in.width;
    intrinsics_.height = in.height;
    intrinsics_.fx = in.fx, intrinsics_.fy = in.fy, intrinsics_.cx = in.ppx, intrinsics_.cy = in.ppy;
    // the first framesets (auto-exposure settling, the preset taking effect) are not used
    for (int k = 0; k < o.warmup_frames; ++k) pipe_.wait_for_frames();
  }
  ~RealSenseFrames() override { pipe_.stop(); }
  std::string Name() const override { return name_; }
  CameraIntrinsics Intrinsics() const override { return intrinsics_; }
  bool Paced() const override { return true; }
  GrabStatus Grab(RgbdFrame& frame, double timeout_s, std::string* why) override {
    rs2::frameset set;
    if (!pipe_.try_wait_for_frames(&set, static_cast<unsigned>(1e3 * timeout_s))) return GrabStatus::kTimeout;
    set = align_.process(set);
    const rs2::video_frame color = set.get_color_frame();
    const rs2::depth_frame depth = set.get_depth_frame();
    if (!color || !depth) {
      if (why) *why = "a frameset without colour or depth";
      return GrabStatus::kError;
    }
    const int w = color.get_width(), h = color.get_height();
    frame.width = w, frame.height = h;
    frame.rgb.resize(static_cast<size_t>(3) * w * h);
    std::memcpy(frame.rgb.data(), color.get_data(), frame.rgb.size());
    if (depth.get_width() != w || depth.get_height() != h) {
      if (why) *why = "aligned depth of " + std::to_string(depth.get_width()) + " x " + std::to_string(depth.get_height()) +
                      " px beside colour of " + std::to_string(w) + " x " + std::to_string(h);
      return GrabStatus::kError;
    }
    // the sensor's raw Z16 units and the frame's own scale (the depth sensor's depth
    // scale: 0.001 m on a D435 by default), converted as the recorder and the replay do
    SetDepthFromUnits(static_cast<const uint16_t*>(depth.get_data()), static_cast<double>(depth.get_units()), frame);
    frame.index = static_cast<int64_t>(color.get_frame_number());
    frame.stamp_s = 1e-3 * color.get_timestamp();  // [ms] the device's clock (hardware stamps where the kernel has them)
    return GrabStatus::kOk;
  }

 private:
  void SetPreset(const std::string& preset) {
    rs2::depth_sensor depth = device_.first<rs2::depth_sensor>();
    if (!depth.supports(RS2_OPTION_VISUAL_PRESET))
      throw std::runtime_error("realsense " + name_ + ": the depth sensor has no visual preset (RS2_OPTION_VISUAL_PRESET); "
                               "expected a D400 camera, or no --realsense-preset");
    depth.set_option(RS2_OPTION_VISUAL_PRESET, static_cast<float>(RealSensePresetValue(preset)));
  }

  rs2::pipeline pipe_;
  rs2::align align_;
  rs2::device device_;
  std::string name_;
  CameraIntrinsics intrinsics_;
};

}  // namespace

std::unique_ptr<FrameSource> MakeRealSenseFrames(const RealSenseOptions& options) {
  if (const std::string errors = CheckRealSenseOptions(options); !errors.empty()) throw std::runtime_error(errors);
  try {
    return std::make_unique<RealSenseFrames>(options);
  } catch (const rs2::error& e) {
    throw std::runtime_error(std::string("realsense: ") + e.what());
  }
}

}  // namespace softservo::rig

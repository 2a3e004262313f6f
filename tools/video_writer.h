// video.mp4 of a camera run (`softservo run ... --video`): what the camera saw, frame by
// frame, with what perception and the controller made of it — the first thing to watch.
//
// Frame layout (video of 2 W x H for a W x H camera, H padded to even for H.264):
//   left:  the colour image, with
//          * the measured marker: green circle + cross at perception's sub-pixel centre;
//          * the desired point x_f^des: white circle where the calibrated camera would
//            see it (DesiredPixel), and a yellow line from the marker to it (the error
//            as the image shows it);
//          * text: title, t, |e| [mm], |F| [N]; the sensing note, red when the frame was
//            invalid (no command was sent), grey when it only corrected nothing;
//   right: the depth image, Turbo colour map over a fixed range [kVideoDepthMinM,
//          kVideoDepthMaxM] (clamped outside it), missing pixels black, with the marker
//          cross and a colour bar with its range.
// Content is a function of the frame and the overlay only (no wall clock), and the
// encoder (x264 through FFmpeg) is deterministic, so a run's video is reproducible.
//
// Codec: H.264 (fourcc avc1) when OpenCV's FFmpeg backend can encode it, else MPEG-4
// Part 2 (mp4v); codec() says which. The file is written under a temporary name next to
// `path` and renamed to `path` by Close() (also called by the destructor), so a reader
// never sees a half-written video and a run stopped early still leaves a playable file.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/perception/rgbd.h"

namespace softservo {

// What is drawn on one frame.
struct VideoOverlay {
  std::string title;                                    // top-left, e.g. the scenario name
  double t_s = 0;                                       // [s] simulation time of the frame
  double error_mm = 0;                                  // |e| [mm] as the loop measured it
  double force_n = 0;                                   // |F| at the tool [N]
  bool marker_found = false;                            // perception found the marker
  Eigen::Vector2d marker_px = Eigen::Vector2d::Zero();  // [px] its sub-pixel centre (u, v)
  std::optional<Eigen::Vector2d> desired_px;            // [px] the desired point; none if behind the camera
  bool sensing_valid = true;                            // the frame gave a valid observation
  std::string note;                                     // sensing note (invalid: why; else may be empty)
};

// Pixel (u, v) where a camera at pose X_bc_est (control frame <- camera, the calibrated
// pose) with these intrinsics sees the point p_control [m]: p_c = X_bc_est^-1 p_control,
// then the pinhole projection of rgbd.h. Empty if p_c is not in front of the camera (z <= 0).
std::optional<Eigen::Vector2d> ProjectToPixel(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_bc_est,
                                              const Eigen::Vector3d& p_control);

// One frame of the video (layout above): 8-bit BGR interleaved, row-major, top row
// first, width = 2 W and height = H rounded up to even for a W x H camera frame.
struct VideoImage {
  int width = 0, height = 0;
  std::vector<uint8_t> bgr;  // 3 * width * height
};

// Composes the video frame of `frame` with `overlay` into `out` (resized as needed, so
// no allocation of it when reused). Depth range [kVideoDepthMinM, kVideoDepthMaxM].
// Throws std::invalid_argument if the frame's buffers do not match its size.
constexpr double kVideoDepthMinM = 0.3;  // [m] depth shown blue (nearer: clamped)
constexpr double kVideoDepthMaxM = 0.9;  // [m] depth shown red (farther: clamped)
void ComposeVideoFrame(const RgbdFrame& frame, const VideoOverlay& overlay, VideoImage& out);

class VideoWriter {
 public:
  // `width` x `height`: the camera image's size (the video is 2 width x height, even);
  // fps > 0. Opens the encoder at once; throws std::runtime_error naming the path and
  // the codecs tried if none can be opened.
  VideoWriter(const std::string& path, int width, int height, double fps);
  ~VideoWriter();  // Close(), errors swallowed
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  // Appends one frame. Throws std::invalid_argument if the frame's size is not the
  // size given at construction, std::logic_error after Close().
  void AddFrame(const RgbdFrame& frame, const VideoOverlay& overlay);
  // Finishes the file and renames it to `path`; with no frame written, removes it and
  // writes nothing. Idempotent. Throws std::runtime_error if the rename fails.
  void Close();

  const std::string& codec() const { return codec_; }  // "avc1 (H.264)" or "mp4v (MPEG-4 Part 2)"
  bool h264() const { return h264_; }
  int frames() const { return frames_; }
  int video_width() const { return video_width_; }
  int video_height() const { return video_height_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, temp_path_, codec_;
  bool h264_ = false, closed_ = false;
  int width_, height_, video_width_, video_height_;
  int frames_ = 0;
};

}  // namespace softservo

#include "tools/video_writer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <stdexcept>

namespace softservo {
namespace {

// BGR colours (OpenCV's order)
const cv::Scalar kGreen(60, 230, 40), kWhite(255, 255, 255), kYellow(0, 230, 255), kRed(60, 60, 255),
    kGrey(200, 200, 200), kBlack(0, 0, 0);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// Darkens a band of the image (text background) by half.
void ShadeRows(cv::Mat& image, int y0, int y1) {
  y0 = std::clamp(y0, 0, image.rows);
  y1 = std::clamp(y1, 0, image.rows);
  if (y1 <= y0) return;
  cv::Mat band = image.rowRange(y0, y1);
  band *= 0.45;
}

void Text(cv::Mat& image, const std::string& text, int x, int y, const cv::Scalar& color, double scale = 0.5) {
  cv::putText(image, text, cv::Point(x, y), kFont, scale, color, 1, cv::LINE_AA);
}

// Rounds a sub-pixel position for drawing with 4 fractional bits (cv::circle's shift).
constexpr int kShift = 4;
cv::Point Fixed(const Eigen::Vector2d& px) {
  return {static_cast<int>(std::lround(px.x() * (1 << kShift))), static_cast<int>(std::lround(px.y() * (1 << kShift)))};
}

void MarkerCross(cv::Mat& image, const Eigen::Vector2d& px, const cv::Scalar& color, int radius) {
  const cv::Point c = Fixed(px);
  const int r = radius << kShift, arm = (radius + 6) << kShift;
  cv::circle(image, c, r, color, 2, cv::LINE_AA, kShift);
  cv::line(image, c - cv::Point(arm, 0), c + cv::Point(arm, 0), color, 1, cv::LINE_AA, kShift);
  cv::line(image, c - cv::Point(0, arm), c + cv::Point(0, arm), color, 1, cv::LINE_AA, kShift);
}

// Cuts a note to what fits the panel's width.
std::string Fit(const std::string& s, size_t max_chars) {
  return s.size() <= max_chars ? s : s.substr(0, max_chars - 3) + "...";
}

}  // namespace

std::optional<Eigen::Vector2d> ProjectToPixel(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_bc_est,
                                              const Eigen::Vector3d& p_control) {
  const Eigen::Vector3d p_c = X_bc_est.inverse() * p_control;
  if (!(p_c.z() > 0)) return std::nullopt;
  return intrinsics.Project(p_c);
}

void ComposeVideoFrame(const RgbdFrame& frame, const VideoOverlay& o, VideoImage& out) {
  const int W = frame.width, H = frame.height;
  const size_t n = static_cast<size_t>(std::max(W, 0)) * std::max(H, 0);
  if (W < 1 || H < 1 || frame.rgb.size() != 3 * n || frame.depth_m.size() != n)
    throw std::invalid_argument("ComposeVideoFrame: expected a frame with 3 * width * height rgb bytes and width * "
                                "height depths, got " + std::to_string(W) + " x " + std::to_string(H) + " with " +
                                std::to_string(frame.rgb.size()) + " rgb bytes and " +
                                std::to_string(frame.depth_m.size()) + " depths");
  out.width = 2 * W;
  out.height = H + (H & 1);  // H.264 (4:2:0) needs even dimensions
  out.bgr.resize(3 * static_cast<size_t>(out.width) * out.height);
  cv::Mat canvas(out.height, out.width, CV_8UC3, out.bgr.data());
  if (out.height != H) canvas.row(H).setTo(cv::Scalar::all(0));
  cv::Mat left = canvas(cv::Rect(0, 0, W, H));
  cv::Mat right = canvas(cv::Rect(W, 0, W, H));

  // left: colour (RGB -> BGR)
  const cv::Mat rgb(H, W, CV_8UC3, const_cast<uint8_t*>(frame.rgb.data()));
  cv::cvtColor(rgb, left, cv::COLOR_RGB2BGR);

  // right: depth, linear over [min, max] -> Turbo (through its 256-entry table), missing black
  static const cv::Mat turbo = [] {
    cv::Mat ramp(1, 256, CV_8UC1), lut;
    for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = static_cast<uint8_t>(i);
    cv::applyColorMap(ramp, lut, cv::COLORMAP_TURBO);
    return lut;
  }();
  const cv::Vec3b* lut = turbo.ptr<cv::Vec3b>(0);
  const float scale = static_cast<float>(255.0 / (kVideoDepthMaxM - kVideoDepthMinM));
  const float z0 = static_cast<float>(kVideoDepthMinM);
  for (int v = 0; v < H; ++v) {
    const float* z = frame.depth_m.data() + static_cast<size_t>(v) * W;
    cv::Vec3b* d = right.ptr<cv::Vec3b>(v);
    for (int u = 0; u < W; ++u) {
      if (!(z[u] > 0) || !std::isfinite(z[u])) {  // NaN, 0, inf: missing
        d[u] = cv::Vec3b(0, 0, 0);
        continue;
      }
      const float level = std::clamp((z[u] - z0) * scale, 0.0f, 255.0f);
      d[u] = lut[static_cast<int>(level + 0.5f)];
    }
  }

  // overlays on the colour image: desired point, marker, the error between them
  const int r = std::max(6, W / 80);
  if (o.desired_px) {
    const cv::Point c = Fixed(*o.desired_px);
    cv::circle(left, c, r << kShift, kBlack, 4, cv::LINE_AA, kShift);  // dark rim: visible on the beige object
    cv::circle(left, c, r << kShift, kWhite, 2, cv::LINE_AA, kShift);
  }
  if (o.marker_found) {
    if (o.desired_px) cv::line(left, Fixed(o.marker_px), Fixed(*o.desired_px), kYellow, 1, cv::LINE_AA, kShift);
    MarkerCross(left, o.marker_px, kGreen, r);
    MarkerCross(right, o.marker_px, kWhite, r);
  }

  // text: a shaded band at the top of both panels, the note at the bottom of the colour one
  ShadeRows(canvas, 0, std::min(44, H));
  Text(left, o.title, 8, 17, kWhite);
  char line[160];
  std::snprintf(line, sizeof line, "t = %6.2f s   |e| = %6.2f mm   |F| = %5.2f N", o.t_s, o.error_mm, o.force_n);
  Text(left, line, 8, 37, kWhite);
  if (W >= 600) Text(left, "green: measured marker   white: desired", W - 300, 17, kGrey, 0.4);
  std::snprintf(line, sizeof line, "depth %.1f - %.1f m (black: missing)", kVideoDepthMinM, kVideoDepthMaxM);
  Text(right, line, 8, 17, kWhite);
  if (!o.note.empty() || !o.sensing_valid) {
    ShadeRows(left, H - 26, H);
    const std::string note = o.sensing_valid ? o.note : "NO COMMAND: " + (o.note.empty() ? "invalid frame" : o.note);
    Text(left, Fit(note, static_cast<size_t>(std::max(10, (W - 16) / 9))), 8, H - 9, o.sensing_valid ? kGrey : kRed);
  }
  // colour bar of the depth panel, right edge (far at the top)
  if (W >= 200 && H >= 120) {
    const int bar_h = std::min(256, H / 2), bar_w = 12;
    const cv::Rect bar(W - bar_w - 50, H - bar_h - 16, bar_w, bar_h);
    for (int y = 0; y < bar_h; ++y) {
      const cv::Vec3b c = lut[255 - (255 * y) / std::max(1, bar_h - 1)];
      right(bar).row(y).setTo(cv::Scalar(c[0], c[1], c[2]));
    }
    cv::rectangle(right, bar, kWhite, 1);
    std::snprintf(line, sizeof line, "%.1f m", kVideoDepthMaxM);
    Text(right, line, bar.x + bar_w + 4, bar.y + 8, kWhite, 0.4);
    std::snprintf(line, sizeof line, "%.1f m", kVideoDepthMinM);
    Text(right, line, bar.x + bar_w + 4, bar.y + bar_h, kWhite, 0.4);
  }
}

struct VideoWriter::Impl {
  cv::VideoWriter writer;
  VideoImage image;  // the frame being written (reused)
};

VideoWriter::VideoWriter(const std::string& path, int width, int height, double fps)
    : impl_(std::make_unique<Impl>()), path_(path), width_(width), height_(height) {
  if (width < 16 || height < 16 || !(fps > 0))
    throw std::invalid_argument("VideoWriter: expected an image of at least 16 x 16 px and fps > 0, got " +
                                std::to_string(width) + " x " + std::to_string(height) + " at " +
                                std::to_string(fps) + " fps");
  video_width_ = 2 * width;
  video_height_ = height + (height & 1);
  const std::filesystem::path p(path);
  std::string temp_name = ".";  // (built piecewise: GCC 12 warns falsely on "." + string)
  temp_name += p.stem().string();
  temp_name += ".partial";
  temp_name += p.extension().string();
  temp_path_ = (p.parent_path() / temp_name).string();
  const cv::Size size(video_width_, video_height_);
  // H.264 first; Debian's OpenCV goes through FFmpeg, whose libx264 encodes it
  if (impl_->writer.open(temp_path_, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('a', 'v', 'c', '1'), fps, size)) {
    codec_ = "avc1 (H.264)";
    h264_ = true;
  } else if (impl_->writer.open(temp_path_, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, size)) {
    codec_ = "mp4v (MPEG-4 Part 2)";
  } else {
    std::error_code ec;
    std::filesystem::remove(temp_path_, ec);
    throw std::runtime_error("VideoWriter: cannot open " + temp_path_ + " for " + std::to_string(video_width_) + " x " +
                             std::to_string(video_height_) +
                             " video: neither avc1 (H.264) nor mp4v encodes through OpenCV's FFmpeg backend");
  }
}

VideoWriter::~VideoWriter() {
  try {
    Close();
  } catch (...) {
  }
}

void VideoWriter::AddFrame(const RgbdFrame& frame, const VideoOverlay& overlay) {
  if (closed_) throw std::logic_error("VideoWriter::AddFrame after Close (" + path_ + ")");
  if (frame.width != width_ || frame.height != height_)
    throw std::invalid_argument("VideoWriter::AddFrame: expected a " + std::to_string(width_) + " x " +
                                std::to_string(height_) + " frame, got " + std::to_string(frame.width) + " x " +
                                std::to_string(frame.height));
  VideoImage& image = impl_->image;
  ComposeVideoFrame(frame, overlay, image);
  impl_->writer.write(cv::Mat(image.height, image.width, CV_8UC3, image.bgr.data()));
  ++frames_;
}

void VideoWriter::Close() {
  if (closed_) return;
  closed_ = true;
  impl_->writer.release();  // writes the trailer (moov)
  std::error_code ec;
  if (frames_ == 0) {
    std::filesystem::remove(temp_path_, ec);
    return;
  }
  std::filesystem::rename(temp_path_, path_, ec);
  if (ec) throw std::runtime_error("VideoWriter: cannot rename " + temp_path_ + " to " + path_ + ": " + ec.message());
}

}  // namespace softservo

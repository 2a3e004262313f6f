// tools/video_writer: the projection of the desired point, and a round trip through the
// encoder read back with cv::VideoCapture (frame count, size, the overlays' colours,
// the depth panel's colour map and missing pixels, the atomic rename).
#include "tools/video_writer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace softservo {
namespace {

namespace fs = std::filesystem;

TEST(ProjectToPixel, CameraOnTheAxis) {
  // camera at z = -1 looking along +z: (0.1, 0.2, 1) is at depth 2,
  // u = 615 * 0.1 / 2 + 319.5 = 350.25, v = 615 * 0.2 / 2 + 239.5 = 301
  CameraIntrinsics in;
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.translation() = Eigen::Vector3d(0, 0, -1);
  const auto px = ProjectToPixel(in, X, Eigen::Vector3d(0.1, 0.2, 1.0));
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR(px->x(), 350.25, 1e-9);
  EXPECT_NEAR(px->y(), 301.0, 1e-9);
  EXPECT_FALSE(ProjectToPixel(in, X, Eigen::Vector3d(0, 0, -2)).has_value());  // behind the camera
}

TEST(ProjectToPixel, InvertsUnprojectThroughARotatedPose) {
  CameraIntrinsics in;
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = (Eigen::AngleAxisd(2.1, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()))
                   .toRotationMatrix();
  X.translation() = Eigen::Vector3d(0.0, -0.25, 0.45);
  const Eigen::Vector3d p = X * in.Unproject(123.4, 345.6, 0.55);
  const auto px = ProjectToPixel(in, X, p);
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR(px->x(), 123.4, 1e-9);
  EXPECT_NEAR(px->y(), 345.6, 1e-9);
}

// A 640 x 480 grey frame, depth 0.6 m except a missing (NaN) block.
RgbdFrame TestFrame() {
  RgbdFrame f;
  f.width = 640;
  f.height = 480;
  f.rgb.assign(3 * 640 * 480, 110);
  f.depth_m.assign(640 * 480, 0.6f);
  f.depth_mm.assign(640 * 480, 600);
  for (int v = 300; v < 400; ++v)
    for (int u = 50; u < 200; ++u) {
      f.depth_m[v * 640 + u] = std::numeric_limits<float>::quiet_NaN();
      f.depth_mm[v * 640 + u] = 0;
    }
  return f;
}

cv::Vec3b At(const VideoImage& im, int x, int y) {
  const uint8_t* p = &im.bgr[3 * (static_cast<size_t>(y) * im.width + x)];
  return {p[0], p[1], p[2]};
}

// The colour map the depth panel should use: OpenCV's Turbo at level round(255 (z - 0.3) / 0.6).
cv::Vec3b Turbo(int level) {
  cv::Mat one(1, 1, CV_8UC1, cv::Scalar(level)), bgr;
  cv::applyColorMap(one, bgr, cv::COLORMAP_TURBO);
  return bgr.at<cv::Vec3b>(0, 0);
}

TEST(ComposeVideoFrame, LayoutColourDepthAndOverlays) {
  RgbdFrame f = TestFrame();
  for (size_t k = 0; k < f.rgb.size(); k += 3) f.rgb[k] = 10, f.rgb[k + 1] = 20, f.rgb[k + 2] = 30;
  f.depth_m[200 * 640 + 300] = 0.3f;   // nearest of the range
  f.depth_m[200 * 640 + 301] = 0.9f;   // farthest
  f.depth_m[200 * 640 + 302] = 2.0f;   // beyond: clamped to the farthest
  f.depth_m[200 * 640 + 303] = 0.0f;   // zero: missing
  VideoOverlay o;
  o.marker_found = true;
  o.marker_px = Eigen::Vector2d(200, 150);
  o.desired_px = Eigen::Vector2d(400, 300);
  VideoImage im;
  ComposeVideoFrame(f, o, im);
  ASSERT_EQ(im.width, 1280);
  ASSERT_EQ(im.height, 480);
  ASSERT_EQ(im.bgr.size(), 3u * 1280 * 480);
  EXPECT_EQ(At(im, 500, 100), cv::Vec3b(30, 20, 10)) << "colour copied RGB -> BGR away from the overlays";
  EXPECT_EQ(At(im, 640 + 500, 100), Turbo(128)) << "0.6 m is the middle of the map";
  EXPECT_EQ(At(im, 640 + 300, 200), Turbo(0));
  EXPECT_EQ(At(im, 640 + 301, 200), Turbo(255));
  EXPECT_EQ(At(im, 640 + 302, 200), Turbo(255));
  EXPECT_EQ(At(im, 640 + 303, 200), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(At(im, 640 + 100, 350), cv::Vec3b(0, 0, 0)) << "NaN depth is black";
  const cv::Vec3b c = At(im, 200, 150);  // the marker's cross, green (60, 230, 40)
  EXPECT_GT(c[1], 200) << c;
  EXPECT_LT(c[0], 80) << c;
  EXPECT_LT(c[2], 80) << c;
  const cv::Vec3b w = At(im, 408, 300);  // the desired point's white ring, radius 8 px
  EXPECT_GT(std::min({w[0], w[1], w[2]}), 200) << w;
  // no note on a valid frame: the bottom band is the image
  for (int x = 0; x < 640; x += 7) ASSERT_EQ(At(im, x, 470), cv::Vec3b(30, 20, 10)) << x;
  // an invalid frame says so in red at the bottom
  o.sensing_valid = false;
  o.note = "marker not found";
  ComposeVideoFrame(f, o, im);
  int red = 0;
  for (int y = 454; y < 480; ++y)
    for (int x = 0; x < 640; ++x) {
      const cv::Vec3b p = At(im, x, y);
      red += p[2] > 200 && p[1] < 100 && p[0] < 100;
    }
  EXPECT_GT(red, 100) << "red text expected in the bottom band";
  // the same input composes the same image (no clock, no state)
  VideoImage again;
  ComposeVideoFrame(f, o, again);
  EXPECT_EQ(again.bgr, im.bgr);
}

TEST(ComposeVideoFrame, OddHeightPadsABlackRowAndBadBuffersThrow) {
  RgbdFrame f;
  f.width = 64;
  f.height = 33;
  f.rgb.assign(3 * 64 * 33, 200);
  f.depth_m.assign(64 * 33, 0.5f);
  VideoImage im;
  ComposeVideoFrame(f, VideoOverlay{}, im);
  EXPECT_EQ(im.width, 128);
  EXPECT_EQ(im.height, 34);
  for (int x = 0; x < 128; ++x) ASSERT_EQ(At(im, x, 33), cv::Vec3b(0, 0, 0));
  f.depth_m.pop_back();
  EXPECT_THROW(ComposeVideoFrame(f, VideoOverlay{}, im), std::invalid_argument);
}

class VideoWriterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("video_writer_test_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(VideoWriterTest, RoundTrip) {
  const fs::path path = dir_ / "video.mp4";
  const RgbdFrame frame = TestFrame();
  VideoOverlay o;
  o.title = "test";
  o.marker_found = true;
  o.marker_px = Eigen::Vector2d(200.3, 150.7);
  o.desired_px = Eigen::Vector2d(400.0, 300.0);
  {
    VideoWriter w(path.string(), 640, 480, 30.0);
    EXPECT_EQ(w.video_width(), 1280);
    EXPECT_EQ(w.video_height(), 480);
    std::printf("codec: %s\n", w.codec().c_str());
    for (int k = 0; k < 12; ++k) {
      o.t_s = k / 30.0;
      o.error_mm = 10.0 - k;
      o.sensing_valid = k != 5;
      o.note = k == 5 ? "marker not found" : "";
      w.AddFrame(frame, o);
    }
    EXPECT_FALSE(fs::exists(path)) << "the video appears under its name only when closed";
    w.Close();
    EXPECT_EQ(w.frames(), 12);
    EXPECT_THROW(w.AddFrame(frame, o), std::logic_error);
  }
  ASSERT_TRUE(fs::exists(path));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator{}), 1) << "temporary file left";

  cv::VideoCapture cap(path.string(), cv::CAP_FFMPEG);
  ASSERT_TRUE(cap.isOpened());
  cv::Mat first, m;
  int n = 0;
  while (cap.read(m)) {
    if (n == 0) first = m.clone();
    ++n;
  }
  EXPECT_EQ(n, 12);
  ASSERT_FALSE(first.empty());
  EXPECT_EQ(first.cols, 1280);
  EXPECT_EQ(first.rows, 480);
  auto bgr = [&](int x, int y) { return first.at<cv::Vec3b>(y, x); };
  // the marker's cross (green, BGR (60, 230, 40)) through its centre
  const cv::Vec3b c = bgr(200, 151);
  EXPECT_GT(c[1], 150) << c;
  EXPECT_LT(c[0], 140) << c;
  EXPECT_LT(c[2], 140) << c;
  // the grey image away from the overlays keeps its level (110 +- codec error)
  const cv::Vec3b g = bgr(500, 100);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(g[k], 110, 12) << g;
  // the white ring of the desired point, radius 8 px around (400, 300)
  const cv::Vec3b w = bgr(408, 300);
  EXPECT_GT(std::min({w[0], w[1], w[2]}), 150) << w;
  // depth panel: missing pixels black; 0.6 m = the middle of [0.3, 0.9] m, Turbo there
  // is green-yellow (BGR about (80, 240, 160)), not black
  const cv::Vec3b hole = bgr(640 + 120, 350), depth = bgr(640 + 400, 200);
  EXPECT_LT(std::max({hole[0], hole[1], hole[2]}), 30) << hole;
  EXPECT_GT(depth[1], 180) << depth;
  EXPECT_LT(depth[0], 140) << depth;
}

TEST_F(VideoWriterTest, NoFrameNoFile) {
  const fs::path path = dir_ / "video.mp4";
  { VideoWriter w(path.string(), 640, 480, 30.0); }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(VideoWriterTest, RefusesAFrameOfAnotherSize) {
  VideoWriter w((dir_ / "video.mp4").string(), 320, 240, 30.0);
  EXPECT_THROW(w.AddFrame(TestFrame(), VideoOverlay{}), std::invalid_argument);
  EXPECT_THROW(VideoWriter((dir_ / "x.mp4").string(), 320, 240, 0.0), std::invalid_argument);
}

TEST_F(VideoWriterTest, OddHeightIsPadded) {
  VideoWriter w((dir_ / "video.mp4").string(), 320, 241, 30.0);
  EXPECT_EQ(w.video_width(), 640);
  EXPECT_EQ(w.video_height(), 242);
}

}  // namespace
}  // namespace softservo

#include "tools/tag_image.h"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

#include <cmath>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace softservo {
namespace {

constexpr int kUpscale = 32;  // bitmap cells -> warp source pixels

// tag36h11 #id as an 8-bit grey bitmap, one pixel per cell (10 x 10: white border,
// black border, 6 x 6 data), upscaled by kUpscale (nearest: sharp cells).
cv::Mat TagBitmap(int id, int* cells_total, int* cells_black) {
  apriltag_family_t* family = tag36h11_create();
  if (id < 0 || static_cast<uint32_t>(id) >= family->ncodes) {
    const uint32_t n = family->ncodes;
    tag36h11_destroy(family);
    throw std::invalid_argument("tag36h11 has ids 0.." + std::to_string(n - 1) + ", got " + std::to_string(id));
  }
  image_u8_t* image = apriltag_to_image(family, id);
  *cells_total = family->total_width;
  *cells_black = family->width_at_border;
  cv::Mat cells(image->height, image->width, CV_8U);
  for (int r = 0; r < image->height; ++r)
    for (int c = 0; c < image->width; ++c) cells.at<uint8_t>(r, c) = image->buf[r * image->stride + c];
  // (libapriltag does not export image_u8_destroy: what it does)
  std::free(image->buf);
  std::free(image);
  tag36h11_destroy(family);
  cv::Mat big;
  cv::resize(cells, big, cv::Size(), kUpscale, kUpscale, cv::INTER_NEAREST);
  return big;
}

}  // namespace

bool DrawAprilTag(RgbdFrame& frame, const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_ct, double size_m,
                  int id) {
  int total = 0, black = 0;
  const cv::Mat bitmap = TagBitmap(id, &total, &black);
  // the plate's corners (tag frame: y up on the face), clockwise from top left as seen
  const double h = 0.5 * size_m * total / black;
  const Eigen::Vector3d corners_t[4] = {{-h, h, 0}, {h, h, 0}, {h, -h, 0}, {-h, -h, 0}};
  const float e = static_cast<float>(bitmap.cols) - 0.5f;  // the bitmap's far edge (pixel centres at integers)
  const cv::Point2f src[4] = {{-0.5f, -0.5f}, {e, -0.5f}, {e, e}, {-0.5f, e}};
  cv::Point2f dst[4];
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector3d p = X_ct * corners_t[k];
    if (p.z() <= intrinsics.z_near) return false;
    const Eigen::Vector2d uv = intrinsics.Project(p);
    if (uv.x() < 0 || uv.y() < 0 || uv.x() > frame.width - 1 || uv.y() > frame.height - 1) return false;
    dst[k] = cv::Point2f(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
  }
  const cv::Mat H = cv::getPerspectiveTransform(src, dst);
  const cv::Size size(frame.width, frame.height);
  cv::Mat tag, coverage;
  cv::warpPerspective(bitmap, tag, H, size, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::warpPerspective(cv::Mat(bitmap.size(), CV_8U, cv::Scalar(255)), coverage, H, size, cv::INTER_LINEAR,
                      cv::BORDER_CONSTANT, cv::Scalar(0));
  for (int v = 0; v < frame.height; ++v) {
    const uint8_t* t = tag.ptr<uint8_t>(v);
    const uint8_t* a = coverage.ptr<uint8_t>(v);
    for (int u = 0; u < frame.width; ++u) {
      if (a[u] == 0) continue;
      const float w = a[u] / 255.0f;
      // the warped bitmap is premultiplied by its coverage at the edges (black outside)
      uint8_t* px = &frame.rgb[3 * (static_cast<size_t>(v) * frame.width + u)];
      for (int c = 0; c < 3; ++c) px[c] = static_cast<uint8_t>(std::lround((1.0f - w) * px[c] + t[u]));
    }
  }
  return true;
}

}  // namespace softservo

// Marker detection, tracking and lifting to 3-D (stage 6 of perception.h).
#include "core/perception/marker.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include <Eigen/Cholesky>

namespace softservo::internal {

namespace {

std::string Fmt(const char* format, double a, double b = 0, double c = 0) {
  char buffer[256];
  std::snprintf(buffer, sizeof(buffer), format, a, b, c);
  return buffer;
}

struct Component {
  int label = 0;
  int area = 0;
  Eigen::Vector2d centre;  // [px] full-image coordinates
  cv::Rect box;            // in ROI coordinates
};

// Ranking: larger area first, then smaller v, then smaller u (never the label, whose
// numbering may depend on OpenCV's parallel labelling).
bool Better(const Component& a, const Component& b) {
  if (a.area != b.area) return a.area > b.area;
  if (a.centre.y() != b.centre.y()) return a.centre.y() < b.centre.y();
  return a.centre.x() < b.centre.x();
}

}  // namespace

struct MarkerDetector::Scratch {
  cv::Mat hsv, mask, mask2, labels, stats, centroids, kernel;
  cv::Rect roi;  // region of the last FindComponents call
  int kernel_size = -1;
  std::vector<double> z, inv_z, residual;
  std::vector<Eigen::Vector2d> uv;

  // Green (marker-coloured) connected components of the image inside `roi`, at least
  // min_area pixels each.
  std::vector<Component> FindComponents(const RgbdFrame& frame, const PerceptionConfig& c,
                                        cv::Rect region) {
    roi = region;
    const cv::Mat rgb(frame.height, frame.width, CV_8UC3,
                      const_cast<uint8_t*>(frame.rgb.data()));
    cv::cvtColor(rgb(roi), hsv, cv::COLOR_RGB2HSV);
    if (c.marker_h_min <= c.marker_h_max) {
      cv::inRange(hsv, cv::Scalar(c.marker_h_min, c.marker_s_min, c.marker_v_min),
                  cv::Scalar(c.marker_h_max, c.marker_s_max, c.marker_v_max), mask);
    } else {  // hue band wraps around 180 (red)
      cv::inRange(hsv, cv::Scalar(c.marker_h_min, c.marker_s_min, c.marker_v_min),
                  cv::Scalar(180, c.marker_s_max, c.marker_v_max), mask);
      cv::inRange(hsv, cv::Scalar(0, c.marker_s_min, c.marker_v_min),
                  cv::Scalar(c.marker_h_max, c.marker_s_max, c.marker_v_max), mask2);
      cv::bitwise_or(mask, mask2, mask);
    }
    if (c.marker_open_px > 1) {
      if (kernel_size != c.marker_open_px) {
        kernel = cv::getStructuringElement(cv::MORPH_RECT,
                                           cv::Size(c.marker_open_px, c.marker_open_px));
        kernel_size = c.marker_open_px;
      }
      cv::morphologyEx(mask, mask, cv::MORPH_OPEN, kernel);
    }
    const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
    std::vector<Component> out;
    for (int label = 1; label < n; ++label) {
      const int area = stats.at<int>(label, cv::CC_STAT_AREA);
      if (area < c.marker_min_area_px) continue;
      Component comp;
      comp.label = label;
      comp.area = area;
      comp.box = cv::Rect(stats.at<int>(label, cv::CC_STAT_LEFT), stats.at<int>(label, cv::CC_STAT_TOP),
                          stats.at<int>(label, cv::CC_STAT_WIDTH), stats.at<int>(label, cv::CC_STAT_HEIGHT));
      // first image moments of the component, in a fixed raster order
      double su = 0, sv = 0;
      for (int v = comp.box.y; v < comp.box.y + comp.box.height; ++v) {
        const int* row = labels.ptr<int>(v);
        for (int u = comp.box.x; u < comp.box.x + comp.box.width; ++u) {
          if (row[u] == label) {
            su += u;
            sv += v;
          }
        }
      }
      comp.centre = {su / area + roi.x, sv / area + roi.y};
      out.push_back(comp);
    }
    std::sort(out.begin(), out.end(), Better);
    return out;
  }

  // Robust depth of a component of the last FindComponents call, lifted to 3-D at its
  // centre (perception.h, stage 6). Returns false with a reason.
  bool Lift(const Component& comp, const float* depth_z, int stride, int width,
            const CameraIntrinsics& K, const PerceptionConfig& c, MarkerDetection& out) {
    z.clear();
    uv.clear();
    for (int v = comp.box.y; v < comp.box.y + comp.box.height; ++v) {
      const int* row = labels.ptr<int>(v);
      for (int u = comp.box.x; u < comp.box.x + comp.box.width; ++u) {
        if (row[u] != comp.label) continue;
        const int img_u = u + roi.x, img_v = v + roi.y;
        const float d = depth_z[(static_cast<size_t>(img_v) * width + img_u) * stride];
        if (!std::isfinite(d)) continue;
        z.push_back(d);
        uv.emplace_back(img_u - comp.centre.x(), img_v - comp.centre.y());
      }
    }
    const int n_valid = static_cast<int>(z.size());
    if (n_valid < c.marker_min_depth_points) {
      out.reason = Fmt("marker: %.0f valid depths on its %.0f pixels (need >= %.0f)", n_valid,
                       comp.area, c.marker_min_depth_points);
      return false;
    }
    // median and MAD gate
    residual = z;
    auto median = [](std::vector<double>& values) {
      const size_t mid = values.size() / 2;
      std::nth_element(values.begin(), values.begin() + mid, values.end());
      double m = values[mid];
      if (values.size() % 2 == 0) {
        m = 0.5 * (m + *std::max_element(values.begin(), values.begin() + mid));
      }
      return m;
    };
    const double z_median = median(residual);
    for (size_t i = 0; i < z.size(); ++i) residual[i] = std::abs(z[i] - z_median);
    const double mad = median(residual);
    const double gate = std::max(3.0 * 1.4826 * mad, c.marker_depth_outlier_m);
    // least squares 1/z = a + b du + c dv over the inliers (du, dv from the centre)
    Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
    Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
    int kept = 0;
    double sum_inv = 0;
    for (size_t i = 0; i < z.size(); ++i) {
      if (std::abs(z[i] - z_median) > gate) continue;
      const Eigen::Vector3d row(1.0, uv[i].x(), uv[i].y());
      const double w = 1.0 / z[i];
      normal += row * row.transpose();
      rhs += row * w;
      sum_inv += w;
      ++kept;
    }
    out.depth_points = kept;
    if (kept < c.marker_min_depth_points) {
      out.reason = Fmt("marker: %.0f depths left after outlier rejection (need >= %.0f)", kept,
                       c.marker_min_depth_points);
      return false;
    }
    double inv_z_centre = sum_inv / kept;  // fallback: mean inverse depth
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(normal);
    // a well-spread disc has a full-rank normal matrix; a degenerate one (a line of
    // pixels) keeps the mean
    Eigen::Vector3d fit = Eigen::Vector3d::Zero();  // (a, b, c) of 1/z = a + b du + c dv
    bool plane = false;
    if (ldlt.info() == Eigen::Success && ldlt.isPositive() &&
        normal(1, 1) * normal(2, 2) - normal(1, 2) * normal(1, 2) > 1e-6 * kept * kept) {
      fit = ldlt.solve(rhs);
      inv_z_centre = fit(0);
      plane = true;
    }
    if (!(inv_z_centre > 0) || !std::isfinite(inv_z_centre)) {
      out.reason = "marker: depth fit failed";
      return false;
    }
    out.cam = K.Unproject(comp.centre.x(), comp.centre.y(), 1.0 / inv_z_centre);
    // The area a whole disc of radius r would have on the fitted plane, seen from here.
    // With the ray d = ((u - cx)/fx, (v - cy)/fy, 1), a plane n.X = delta has
    // 1/z = m.d, m = n/delta; matching 1/z = a + b du + c dv (du = u - u_c) gives
    // m = (b fx, c fy, a - b (u_c - cx) - c (v_c - cy)). A small patch dA at the centre
    // P = z_c d_c images to dA |n.P| / z_c^3 in normalised coordinates, |n.P| = 1/|m|:
    //   A = pi r^2 fx fy / (|m| z_c^3)   (fronto-parallel: pi r^2 fx fy / z^2).
    out.expected_area_px = 0;
    if (plane && c.marker_radius_m > 0) {
      const Eigen::Vector3d m(fit(1) * K.fx, fit(2) * K.fy,
                              fit(0) - fit(1) * (comp.centre.x() - K.cx) - fit(2) * (comp.centre.y() - K.cy));
      const double z_c = 1.0 / inv_z_centre;
      const double a = std::numbers::pi * c.marker_radius_m * c.marker_radius_m * K.fx * K.fy / (m.norm() * z_c * z_c * z_c);
      if (std::isfinite(a)) out.expected_area_px = a;
    }
    return true;
  }
};

MarkerDetector::MarkerDetector() : scratch_(std::make_unique<Scratch>()) {}
MarkerDetector::~MarkerDetector() = default;
MarkerDetector::MarkerDetector(MarkerDetector&&) noexcept = default;
MarkerDetector& MarkerDetector::operator=(MarkerDetector&&) noexcept = default;

MarkerDetection MarkerDetector::Detect(const RgbdFrame& frame, const float* depth_z,
                                       int depth_stride, const CameraIntrinsics& K,
                                       const PerceptionConfig& c, MarkerTrack& track) {
  MarkerDetection out;
  Scratch& s = *scratch_;
  const cv::Rect full(0, 0, frame.width, frame.height);

  // search the window around the track first, the whole image if nothing acceptable there
  std::vector<Component> comps;
  bool searched_full = false;
  if (track.tracking && c.marker_search_radius_px > 0) {
    const int r = c.marker_search_radius_px;
    const int u0 = static_cast<int>(std::lround(track.px.x())) - r;
    const int v0 = static_cast<int>(std::lround(track.px.y())) - r;
    const cv::Rect window = cv::Rect(u0, v0, 2 * r + 1, 2 * r + 1) & full;
    if (window.area() > 0) {
      comps = s.FindComponents(frame, c, window);
      searched_full = window == full;
    }
  }

  auto near_track = [&](const Component& comp) {
    return (comp.centre - track.px).norm() <= c.marker_max_jump_px;
  };
  const Component* chosen = nullptr;
  if (track.tracking) {
    for (const Component& comp : comps) {  // sorted best first
      if (near_track(comp)) {
        chosen = &comp;
        break;
      }
    }
    if (!chosen && !searched_full) {
      comps = s.FindComponents(frame, c, full);
      searched_full = true;
      for (const Component& comp : comps) {
        if (near_track(comp)) {
          chosen = &comp;
          break;
        }
      }
    }
  } else {
    comps = s.FindComponents(frame, c, full);
    if (!comps.empty()) chosen = &comps.front();
  }

  if (!chosen) {
    if (comps.empty()) {
      out.reason = Fmt("marker not found (no marker-coloured component of >= %.0f px)",
                       c.marker_min_area_px);
      track.pending = false;
      return out;
    }
    // tracking, and the best component is far from the track: a jump
    const Component& far = comps.front();
    const double jump = (far.centre - track.px).norm();
    out.area_px = far.area;
    out.px = far.centre;
    if (track.pending && (far.centre - track.pending_px).norm() <= c.marker_max_jump_px) {
      ++track.pending_frames;
    } else {
      track.pending = true;
      track.pending_frames = 1;
    }
    track.pending_px = far.centre;
    if (track.pending_frames < c.marker_reacquire_frames) {
      out.reason = Fmt("marker jumped %.1f px from the track (> %.1f px); re-acquired after %.0f "
                       "consistent frames",
                       jump, c.marker_max_jump_px, c.marker_reacquire_frames);
      return out;
    }
    chosen = &far;  // persisted long enough: re-acquire there
  }

  out.area_px = chosen->area;
  out.px = chosen->centre;
  if (track.tracking && chosen->area < c.marker_min_area_ratio * track.area_px) {
    out.reason = Fmt("marker partly occluded (area %.0f px < %.2f x tracked %.0f px)",
                     chosen->area, c.marker_min_area_ratio, track.area_px);
    return out;
  }
  if (!s.Lift(*chosen, depth_z, depth_stride, frame.width, K, c, out)) return out;
  if (c.marker_min_expected_area_ratio > 0 && out.expected_area_px > 0 &&
      chosen->area < c.marker_min_expected_area_ratio * out.expected_area_px) {
    // hidden a little more each frame (the stick, a dent's rim) passes the test above,
    // which compares with the last frame only (docs/findings.md#robustness)
    out.reason = Fmt("marker partly hidden (area %.0f px < %.2f x %.0f px, a whole disc on its fitted plane)",
                     chosen->area, c.marker_min_expected_area_ratio, out.expected_area_px);
    return out;
  }
  out.found = true;
  track.tracking = true;
  track.px = chosen->centre;
  track.area_px = chosen->area;
  track.pending = false;
  track.pending_frames = 0;
  return out;
}

}  // namespace softservo::internal

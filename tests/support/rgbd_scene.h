// Analytic RGB-D frames for perception tests and benchmarks (no renderer): every pixel's
// ray is intersected exactly with a table rectangle (z = 0), a floor below it, a half
// ellipsoid lying on the table with a green disc painted on it, a stick (capped
// cylinder) from a tool tip upward, and an optional distractor sphere beside the table.
// World frame: z up, table top z = 0 (rgbd.h); depth = camera z of the nearest hit.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "core/perception/rgbd.h"

namespace softservo::testing {

// Pose of a camera at `eye` looking at `target` (OpenCV axes: x right, y down, z forward),
// with world `up` appearing upward in the image.
inline Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ()) {
  const Eigen::Vector3d z = (target - eye).normalized();  // optical axis
  const Eigen::Vector3d x = z.cross(up).normalized();     // image right
  const Eigen::Vector3d y = z.cross(x);                   // image down
  Eigen::Isometry3d T_world_cam = Eigen::Isometry3d::Identity();
  T_world_cam.linear().col(0) = x;
  T_world_cam.linear().col(1) = y;
  T_world_cam.linear().col(2) = z;
  T_world_cam.translation() = eye;
  return T_world_cam;
}

struct SyntheticScene {
  CameraIntrinsics intrinsics;  // D435-like 640 x 480 by default
  Eigen::Isometry3d T_world_cam = LookAt({0, -0.25, 0.45}, {0, 0, 0.02});

  double table_half_x = 0.2, table_half_y = 0.4;  // [m] table rectangle, centred at 0
  double floor_z = -0.7;                          // [m]

  bool object = true;
  Eigen::Vector3d semi_axes{0.10, 0.07, 0.06};    // [m] half ellipsoid centred at 0, z >= 0

  bool marker = true;
  Eigen::Vector3d marker_world{-0.02, -0.04, 0};  // [m] disc centre; z set on the surface by Place()
  double marker_radius = 0.006;                   // [m]
  // paint only the part of the disc with (p - centre) . x_world <= marker_cut * radius
  // (1: whole disc; -0.4: about a quarter) - a partial occlusion
  double marker_cut = 1.0;

  bool stick = true;
  Eigen::Vector3d stick_tip_world{0.03, 0.0, 0};  // [m] tip; z set on the surface by Place()
  Eigen::Vector3d stick_direction_world{0, 0, 1};
  double stick_radius = 0.004, stick_length = 0.3;  // [m]

  bool distractor = false;                        // a sphere beside the table, above its plane
  Eigen::Vector3d distractor_centre{0.24, 0.0, 0.03};
  double distractor_radius = 0.02;

  // sensor noise
  double depth_noise_k = 0;    // [1/m] depth std = k z^2 (0.006: 1.5 mm at 0.5 m)
  bool quantize_mm = false;    // round depth to 1 mm
  double colour_noise = 0;     // std of additive colour noise per channel [0..255]
  bool all_nan = false;        // every depth missing

  double SurfaceZ(double x, double y) const {
    const double s = 1 - std::pow(x / semi_axes.x(), 2) - std::pow(y / semi_axes.y(), 2);
    return s > 0 ? semi_axes.z() * std::sqrt(s) : 0.0;
  }
  // puts the marker and the stick tip on the ellipsoid's surface
  void Place() {
    marker_world.z() = SurfaceZ(marker_world.x(), marker_world.y());
    stick_tip_world.z() = SurfaceZ(stick_tip_world.x(), stick_tip_world.y());
  }
  // signed distance estimate to the ellipsoid surface, first order: (F - 1) / |grad F|
  double EllipsoidDistance(const Eigen::Vector3d& p) const {
    const Eigen::Vector3d q = p.cwiseQuotient(semi_axes);
    const Eigen::Vector3d grad = 2 * q.cwiseQuotient(semi_axes);
    return (q.squaredNorm() - 1) / grad.norm();
  }
  Eigen::Vector4d PlaneCam() const {  // truth table plane in the camera frame, n toward the camera
    const Eigen::Matrix3d R = T_world_cam.linear();
    const Eigen::Vector3d n = R.transpose() * Eigen::Vector3d::UnitZ();
    return {n.x(), n.y(), n.z(), T_world_cam.translation().z()};
  }
};

namespace detail {

constexpr double kNoHit = std::numeric_limits<double>::infinity();

// smallest t > 0 with |o + t d - c|^2 = r^2 (sphere)
inline double HitSphere(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& c,
                        double r) {
  const Eigen::Vector3d oc = o - c;
  const double a = d.squaredNorm(), b = oc.dot(d), cc = oc.squaredNorm() - r * r;
  const double disc = b * b - a * cc;
  if (disc < 0) return kNoHit;
  const double t = (-b - std::sqrt(disc)) / a;
  return t > 0 ? t : kNoHit;
}

}  // namespace detail

// Clean frame, then the scene's noise from `rng`.
inline RgbdFrame RenderScene(const SyntheticScene& s, std::mt19937_64* rng = nullptr) {
  using detail::kNoHit;
  const CameraIntrinsics& K = s.intrinsics;
  RgbdFrame f;
  f.width = K.width;
  f.height = K.height;
  f.rgb.assign(3 * static_cast<size_t>(K.width) * K.height, 0);
  f.depth_m.assign(static_cast<size_t>(K.width) * K.height, std::numeric_limits<float>::quiet_NaN());
  f.depth_mm.assign(static_cast<size_t>(K.width) * K.height, 0);
  const Eigen::Matrix3d R = s.T_world_cam.linear();
  const Eigen::Vector3d o = s.T_world_cam.translation();
  const Eigen::Vector3d a = s.stick_direction_world.normalized();
  std::normal_distribution<double> normal(0.0, 1.0);

  for (int v = 0; v < K.height; ++v) {
    for (int u = 0; u < K.width; ++u) {
      // ray with camera-z component 1: its parameter t is the depth
      const Eigen::Vector3d d = R * Eigen::Vector3d((u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0);
      double t_best = kNoHit;
      Eigen::Vector3d normal_w = Eigen::Vector3d::UnitZ(), albedo(0, 0, 0);
      auto take = [&](double t, const Eigen::Vector3d& n, const Eigen::Vector3d& colour) {
        if (t > 0 && t < t_best) {
          t_best = t;
          normal_w = n;
          albedo = colour;
        }
      };
      // table and floor
      if (d.z() != 0) {
        const double t = -o.z() / d.z();
        const Eigen::Vector3d p = o + t * d;
        if (std::abs(p.x()) <= s.table_half_x && std::abs(p.y()) <= s.table_half_y) {
          take(t, Eigen::Vector3d::UnitZ(), {150, 140, 120});
        }
        take((s.floor_z - o.z()) / d.z(), Eigen::Vector3d::UnitZ(), {90, 90, 95});
      }
      // half ellipsoid: first root of |(o + t d) / abc|^2 = 1 with z >= 0
      if (s.object) {
        const Eigen::Vector3d os = o.cwiseQuotient(s.semi_axes), ds = d.cwiseQuotient(s.semi_axes);
        const double qa = ds.squaredNorm(), qb = os.dot(ds), qc = os.squaredNorm() - 1;
        const double disc = qb * qb - qa * qc;
        if (disc >= 0) {
          const double t = (-qb - std::sqrt(disc)) / qa;
          const Eigen::Vector3d p = o + t * d;
          if (t > 0 && p.z() >= 0) {
            const Eigen::Vector3d n =
                p.cwiseQuotient(s.semi_axes.cwiseProduct(s.semi_axes)).normalized();
            Eigen::Vector3d colour(210, 150, 130);
            const Eigen::Vector3d rel = p - s.marker_world;
            if (s.marker && rel.norm() <= s.marker_radius &&
                rel.x() <= s.marker_cut * s.marker_radius) {
              colour = {40, 190, 60};
            }
            take(t, n, colour);
          }
        }
      }
      // stick: lateral surface for axial s in [0, L], and both caps
      if (s.stick) {
        const Eigen::Vector3d w = o - s.stick_tip_world;
        const Eigen::Vector3d dp = d - d.dot(a) * a, wp = w - w.dot(a) * a;
        const double qa = dp.squaredNorm(), qb = wp.dot(dp),
                     qc = wp.squaredNorm() - s.stick_radius * s.stick_radius;
        const double disc = qb * qb - qa * qc;
        if (qa > 0 && disc >= 0) {
          for (double sign : {-1.0, 1.0}) {
            const double t = (-qb + sign * std::sqrt(disc)) / qa;
            const Eigen::Vector3d p = o + t * d;
            const double axial = (p - s.stick_tip_world).dot(a);
            if (axial >= 0 && axial <= s.stick_length) {
              const Eigen::Vector3d rel = p - s.stick_tip_world;
              take(t, (rel - axial * a).normalized(), {35, 35, 40});
            }
          }
        }
        for (double cap : {0.0, s.stick_length}) {
          const double da = d.dot(a);
          if (da == 0) continue;
          const double t = (cap - w.dot(a)) / da;
          const Eigen::Vector3d rel = o + t * d - s.stick_tip_world;
          if ((rel - cap * a).norm() <= s.stick_radius) take(t, cap == 0 ? -a : a, {35, 35, 40});
        }
      }
      if (s.distractor) {
        const double t = detail::HitSphere(o, d, s.distractor_centre, s.distractor_radius);
        if (t != kNoHit) {
          take(t, (o + t * d - s.distractor_centre).normalized(), {200, 60, 60});
        }
      }
      if (t_best == kNoHit) continue;
      const size_t i = static_cast<size_t>(v) * K.width + u;
      // headlight Lambertian shading
      const double shade = 0.35 + 0.65 * std::max(0.0, -normal_w.dot(d.normalized()));
      for (int c = 0; c < 3; ++c) {
        double value = albedo(c) * shade;
        if (rng && s.colour_noise > 0) value += s.colour_noise * normal(*rng);
        f.rgb[3 * i + c] = static_cast<uint8_t>(std::clamp(std::lround(value), 0L, 255L));
      }
      double z = t_best;
      if (rng && s.depth_noise_k > 0) z += s.depth_noise_k * z * z * normal(*rng);
      if (s.quantize_mm) z = std::round(z * 1000.0) / 1000.0;
      if (s.all_nan) continue;
      f.depth_m[i] = static_cast<float>(z);
      f.depth_mm[i] = static_cast<uint16_t>(std::clamp(std::lround(z * 1000.0), 0L, 65535L));
    }
  }
  return f;
}

}  // namespace softservo::testing

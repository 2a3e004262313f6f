// Small scenes and a reference ray caster for the renderer and camera tests.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <map>
#include <utility>

#include "render/offscreen_renderer.h"

namespace softservo::render::testing {

// Quad a-b-c-d (in order around it) as two triangles.
inline SceneMesh Quad(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
                      const Eigen::Vector3f& d, const Eigen::Vector3f& color = {0.8f, 0.8f, 0.8f}) {
  SceneMesh m;
  m.vertices.resize(3, 4);
  m.vertices << a, b, c, d;
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  m.color = color;
  return m;
}

// Icosphere: icosahedron subdivided `levels` times, vertices on the sphere.
inline SceneMesh Icosphere(const Eigen::Vector3d& center, double radius, int levels,
                           const Eigen::Vector3f& color = {0.8f, 0.3f, 0.2f}) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  for (auto& p : v) p.normalize();
  std::vector<std::array<int32_t, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                           {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                           {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                           {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      const int i = static_cast<int>(v.size()) - 1;
      mid.emplace(key, i);
      return i;
    };
    std::vector<std::array<int32_t, 3>> g;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, c});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], c, b});
      g.push_back({a, b, c});
    }
    f = std::move(g);
  }
  SceneMesh m;
  m.vertices.resize(3, static_cast<int>(v.size()));
  for (size_t i = 0; i < v.size(); ++i) m.vertices.col(i) = (center + radius * v[i]).cast<float>();
  m.triangles = std::move(f);
  m.color = color;
  return m;
}

// Camera-frame z of the nearest intersection of the ray through pixel centre (u, v)
// with any triangle of the scene (Moller-Trumbore in double), NaN if none.
inline double RayCastDepth(const Scene& scene, const Eigen::Isometry3d& T_world_cam, const CameraIntrinsics& k,
                           double u, double v) {
  const Eigen::Isometry3d T_cam_world = T_world_cam.inverse();
  const Eigen::Vector3d d((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);  // z component 1: t = z
  double best = std::numeric_limits<double>::infinity();
  for (const SceneMesh& m : scene.meshes) {
    for (const auto& tri : m.triangles) {
      const Eigen::Vector3d a = T_cam_world * m.vertices.col(tri[0]).cast<double>();
      const Eigen::Vector3d b = T_cam_world * m.vertices.col(tri[1]).cast<double>();
      const Eigen::Vector3d c = T_cam_world * m.vertices.col(tri[2]).cast<double>();
      const Eigen::Vector3d e1 = b - a, e2 = c - a, p = d.cross(e2);
      const double det = e1.dot(p);
      if (std::abs(det) < 1e-300) continue;
      const double inv = 1.0 / det;
      const Eigen::Vector3d s = -a;
      const double bu = s.dot(p) * inv;
      if (bu < 0 || bu > 1) continue;
      const Eigen::Vector3d q = s.cross(e1);
      const double bv = d.dot(q) * inv;
      if (bv < 0 || bu + bv > 1) continue;
      const double t = e2.dot(q) * inv;
      if (t > k.z_near && t < k.z_far && t < best) best = t;
    }
  }
  return std::isfinite(best) ? best : std::numeric_limits<double>::quiet_NaN();
}

// A fixed small scene for the golden image and determinism tests: a table with
// per-vertex colours, a red sphere on it and a blue tilted square, seen obliquely.
inline Scene GoldenScene() {
  Scene scene;
  scene.background = {0.1f, 0.2f, 0.3f};
  SceneMesh table;
  const int n = 8;
  table.vertices.resize(3, (n + 1) * (n + 1));
  table.colors.resize(3, (n + 1) * (n + 1));
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const int idx = j * (n + 1) + i;
      table.vertices.col(idx) = Eigen::Vector3f(-0.4f + 0.8f * i / n, -0.4f + 0.8f * j / n, 0.0f);
      const float shade = ((i + j) % 2 == 0) ? 0.7f : 0.5f;
      table.colors.col(idx) = Eigen::Vector3f(shade, shade, 0.9f * shade);
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i;
      table.triangles.push_back({a, a + 1, a + n + 2});
      table.triangles.push_back({a, a + n + 2, a + n + 1});
    }
  scene.meshes.push_back(std::move(table));
  scene.meshes.push_back(Icosphere({0.02, 0.03, 0.05}, 0.05, 3, {0.9f, 0.2f, 0.15f}));
  scene.meshes.push_back(Quad({-0.12f, -0.06f, 0.0f}, {-0.04f, -0.06f, 0.0f}, {-0.04f, -0.02f, 0.08f},
                              {-0.12f, -0.02f, 0.08f}, {0.15f, 0.3f, 0.9f}));
  return scene;
}

inline CameraIntrinsics GoldenIntrinsics() {
  CameraIntrinsics k;
  k.width = 160;
  k.height = 120;
  k.fx = k.fy = 160.0;
  k.cx = 79.5;
  k.cy = 59.5;
  return k;
}

// Camera at eye looking at target, image y down (same as sim::CameraLookAt).
inline Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ()) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = eye;
  return T;
}

inline Eigen::Isometry3d GoldenPose() { return LookAt({0.0, -0.3, 0.35}, {0.0, 0.0, 0.03}); }

}  // namespace softservo::render::testing

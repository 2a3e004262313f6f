#include "core/mesh/closed_surface.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <utility>

namespace softservo {
namespace {

std::string Fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), format, v);
  return buf;
}

}  // namespace

double ClosedSurfaceVolume(const ClosedSurface& surface) {
  double six_v = 0.0;
  for (const auto& t : surface.triangles) {
    const Eigen::Vector3d a = surface.vertices.col(t[0]), b = surface.vertices.col(t[1]),
                          c = surface.vertices.col(t[2]);
    six_v += a.dot(b.cross(c));
  }
  return six_v / 6.0;
}

double ClosedSurfaceArea(const ClosedSurface& surface) {
  double twice_area = 0.0;
  for (const auto& t : surface.triangles) {
    const Eigen::Vector3d a = surface.vertices.col(t[0]), b = surface.vertices.col(t[1]),
                          c = surface.vertices.col(t[2]);
    twice_area += (b - a).cross(c - a).norm();
  }
  return 0.5 * twice_area;
}

void ValidateClosedSurface(const ClosedSurface& surface) {
  const int64_t n = surface.vertices.cols();
  if (surface.triangles.size() < 4)
    throw std::invalid_argument("closed surface: expected at least 4 triangles, got " +
                                std::to_string(surface.triangles.size()));
  if (!surface.vertices.allFinite()) throw std::invalid_argument("closed surface: a vertex is not finite");
  // directed edges (a, b), sorted: a closed consistently oriented 2-manifold has each
  // directed edge once and its reverse once
  std::vector<std::pair<int32_t, int32_t>> directed;
  directed.reserve(3 * surface.triangles.size());
  for (size_t k = 0; k < surface.triangles.size(); ++k) {
    const auto& t = surface.triangles[k];
    for (int i = 0; i < 3; ++i) {
      if (t[i] < 0 || t[i] >= n)
        throw std::invalid_argument("closed surface: triangle " + std::to_string(k) + " has vertex index " +
                                    std::to_string(t[i]) + ", expected 0.." + std::to_string(n - 1));
    }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
      throw std::invalid_argument("closed surface: triangle " + std::to_string(k) + " repeats a vertex");
    for (int i = 0; i < 3; ++i) directed.emplace_back(t[i], t[(i + 1) % 3]);
  }
  std::sort(directed.begin(), directed.end());
  for (size_t i = 0; i < directed.size(); ++i) {
    const auto& [a, b] = directed[i];
    auto edge_text = [&] { return "edge (" + std::to_string(a) + ", " + std::to_string(b) + ")"; };
    if (i + 1 < directed.size() && directed[i + 1] == directed[i])
      throw std::invalid_argument("closed surface: " + edge_text() +
                                  " is traversed twice in the same direction (non-manifold or inconsistently "
                                  "oriented)");
    if (!std::binary_search(directed.begin(), directed.end(), std::make_pair(b, a)))
      throw std::invalid_argument("closed surface: " + edge_text() +
                                  " has no opposite triangle (the surface is open there)");
  }
  const double volume = ClosedSurfaceVolume(surface);
  if (!(volume > 0.0))
    throw std::invalid_argument("closed surface: enclosed volume is " + Fmt("%.6g", volume * 1e6) +
                                " cm^3, expected > 0 (normals must point outward)");
}

}  // namespace softservo

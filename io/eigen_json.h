// Eigen values as JSON, the one home of how the tools write vectors, matrices and poses
// (summary.json, probe.json, calibration files, the scan's cache key): plain arrays of
// numbers, a matrix as its rows, a pose as the 4 rows of its 4 x 4 matrix [m]. (rig/
// writes its sessions' poses itself: it includes nothing of tools/.)
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

namespace softservo::io {

// [scale * v(0), ..., scale * v(n - 1)] of a vector (fixed or dynamic size, a Map).
template <typename Derived>
nlohmann::json JsonArray(const Eigen::DenseBase<Derived>& v, double scale = 1.0) {
  static_assert(Derived::IsVectorAtCompileTime, "JsonArray takes a vector; a matrix is JsonRows");
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(scale * v.derived()(i));
  return a;
}

// [[scale * m(0, 0), ...], ...]: the rows of a matrix.
template <typename Derived>
nlohmann::json JsonRows(const Eigen::DenseBase<Derived>& m, double scale = 1.0) {
  nlohmann::json rows = nlohmann::json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) rows.push_back(JsonArray(m.derived().row(r), scale));
  return rows;
}

// A pose as the files write it: the 4 rows of its 4 x 4 matrix (translation in metres).
inline nlohmann::json PoseRows(const Eigen::Isometry3d& X) { return JsonRows(X.matrix()); }

}  // namespace softservo::io

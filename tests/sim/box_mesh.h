// A structured tetrahedral box for camera tests (no mesh generator needed).
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "core/mesh/tet_mesh.h"

namespace softservo::testing {

// Box [-ax, ax] x [-ay, ay] x [0, h] with n = (nx, ny, nz) cells, each cube split into
// the six tets of its Kuhn subdivision (conforming across cubes).
inline TetMesh MakeBoxMesh(double ax, double ay, double h, int nx, int ny, int nz) {
  Eigen::Matrix3Xd nodes(3, (nx + 1) * (ny + 1) * (nz + 1));
  auto id = [&](int i, int j, int k) { return i + (nx + 1) * (j + (ny + 1) * k); };
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i)
        nodes.col(id(i, j, k)) = Eigen::Vector3d(-ax + 2 * ax * i / nx, -ay + 2 * ay * j / ny, h * k / nz);
  std::vector<std::array<int32_t, 4>> tets;
  // Kuhn: paths from corner 000 to 111 through the 6 axis orderings
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        for (const auto& p : perms) {
          int c[3] = {i, j, k};
          std::array<int32_t, 4> t;
          t[0] = id(c[0], c[1], c[2]);
          for (int s = 0; s < 3; ++s) {
            ++c[p[s]];
            t[s + 1] = id(c[0], c[1], c[2]);
          }
          tets.push_back(t);
        }
  return BuildTetMesh(std::move(nodes), std::move(tets));
}

}  // namespace softservo::testing

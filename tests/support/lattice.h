// Small hand-built spring lattices for tests (no mesh generator needed).
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

namespace softservo::testing {

struct Lattice {
  Eigen::Matrix3Xd nodes;
  std::vector<std::array<int32_t, 2>> springs;
  Eigen::VectorXd volume;
  int Index(int i, int j, int k) const { return i + nx * (j + ny * k); }
  int nx = 0, ny = 0, nz = 0;
};

// nx x ny x nz grid of spacing h with axis and face-diagonal springs, z from 0 up.
inline Lattice MakeLattice(int nx, int ny, int nz, double h) {
  Lattice l;
  l.nx = nx, l.ny = ny, l.nz = nz;
  l.nodes.resize(3, nx * ny * nz);
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) l.nodes.col(l.Index(i, j, k)) = Eigen::Vector3d(i * h, j * h, k * h);
  const int offsets[9][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}, {1, -1, 0},
                             {1, 0, 1}, {1, 0, -1}, {0, 1, 1}, {0, 1, -1}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        for (const auto& o : offsets) {
          const int a = i + o[0], b = j + o[1], c = k + o[2];
          if (a < 0 || b < 0 || c < 0 || a >= nx || b >= ny || c >= nz) continue;
          l.springs.push_back({l.Index(i, j, k), l.Index(a, b, c)});
        }
  l.volume = Eigen::VectorXd::Constant(nx * ny * nz, h * h * h);
  return l;
}

}  // namespace softservo::testing

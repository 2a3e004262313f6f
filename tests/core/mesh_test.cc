#include "core/mesh/tet_mesh.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

namespace softservo {
namespace {

using ::testing::HasSubstr;
using Tets = std::vector<std::array<int32_t, 4>>;

Eigen::Matrix3Xd Nodes(std::initializer_list<std::array<double, 3>> points) {
  Eigen::Matrix3Xd m(3, static_cast<Eigen::Index>(points.size()));
  Eigen::Index i = 0;
  for (const auto& p : points) m.col(i++) = Eigen::Vector3d(p[0], p[1], p[2]);
  return m;
}

// Unit cube corners, index = x + 2y + 4z.
Eigen::Matrix3Xd CubeNodes(double side = 1.0) {
  Eigen::Matrix3Xd m(3, 8);
  for (int i = 0; i < 8; ++i) m.col(i) = side * Eigen::Vector3d(i & 1, (i >> 1) & 1, (i >> 2) & 1);
  return m;
}

// 5-tet decomposition: a central tet and four corner tets (orientation mixed on purpose).
Tets CubeFiveTets() { return {{1, 2, 4, 7}, {0, 1, 2, 4}, {3, 1, 2, 7}, {5, 1, 4, 7}, {6, 2, 4, 7}}; }

// 6-tet (Kuhn) decomposition around the diagonal 0-7.
Tets CubeSixTets() {
  return {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7}, {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
}

// An n x n x n grid of cubes, each split into 6 Kuhn tets (conforming).
TetMesh GridMesh(int n, double h) {
  const int p = n + 1;
  Eigen::Matrix3Xd nodes(3, p * p * p);
  auto id = [p](int i, int j, int k) { return i + p * (j + p * k); };
  for (int k = 0; k < p; ++k)
    for (int j = 0; j < p; ++j)
      for (int i = 0; i < p; ++i) nodes.col(id(i, j, k)) = h * Eigen::Vector3d(i, j, k);
  Tets tets;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        std::array<int32_t, 8> c;
        for (int b = 0; b < 8; ++b) c[b] = id(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
        for (const auto& t : CubeSixTets()) tets.push_back({c[t[0]], c[t[1]], c[t[2]], c[t[3]]});
      }
  return BuildTetMesh(std::move(nodes), std::move(tets));
}

void ExpectOutwardBoundary(const TetMesh& mesh) {
  const Eigen::Vector3d centre = mesh.nodes.rowwise().mean();
  for (size_t f = 0; f < mesh.boundary_triangles.size(); ++f) {
    const auto& t = mesh.boundary_triangles[f];
    const Eigen::Vector3d a = mesh.nodes.col(t[0]), b = mesh.nodes.col(t[1]), c = mesh.nodes.col(t[2]);
    const Eigen::Vector3d normal = (b - a).cross(c - a);
    EXPECT_GT(normal.dot((a + b + c) / 3.0 - centre), 0.0) << "boundary triangle " << f << " points inward";
  }
}

void ExpectValidInvariants(const TetMesh& mesh) {
  for (int t = 0; t < mesh.num_tets(); ++t) EXPECT_GT(TetSignedVolume(mesh.nodes, mesh.tets[t]), 0.0) << "tet " << t;
  EXPECT_TRUE(std::is_sorted(mesh.edges.begin(), mesh.edges.end()));
  for (const auto& e : mesh.edges) EXPECT_LT(e[0], e[1]);
  EXPECT_TRUE(std::adjacent_find(mesh.edges.begin(), mesh.edges.end()) == mesh.edges.end());
  EXPECT_TRUE(std::is_sorted(mesh.boundary_nodes.begin(), mesh.boundary_nodes.end()));
  EXPECT_EQ(mesh.node_volume.size(), mesh.num_nodes());
  EXPECT_TRUE((mesh.node_volume.array() > 0).all());
}

std::string BuildError(Eigen::Matrix3Xd nodes, Tets tets, double tolerance = 1e-9) {
  try {
    BuildTetMesh(std::move(nodes), std::move(tets), tolerance);
  } catch (const MeshError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(BuildTetMesh, SingleTet) {
  const TetMesh mesh = BuildTetMesh(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {{0, 1, 2, 3}});
  EXPECT_EQ(mesh.num_nodes(), 4);
  EXPECT_EQ(mesh.num_tets(), 1);
  EXPECT_EQ(mesh.num_edges(), 6);
  EXPECT_EQ(mesh.boundary_triangles.size(), 4u);
  EXPECT_EQ(mesh.boundary_nodes, (std::vector<int32_t>{0, 1, 2, 3}));
  EXPECT_NEAR(mesh.volume(), 1.0 / 6.0, 1e-15);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(mesh.node_volume[i], 1.0 / 24.0, 1e-15);
  ExpectOutwardBoundary(mesh);
  ExpectValidInvariants(mesh);
}

TEST(BuildTetMesh, FlipsNegativelyOrientedTet) {
  const TetMesh mesh = BuildTetMesh(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {{0, 2, 1, 3}});
  EXPECT_GT(TetSignedVolume(mesh.nodes, mesh.tets[0]), 0.0);
  EXPECT_NEAR(mesh.volume(), 1.0 / 6.0, 1e-15);
  ExpectOutwardBoundary(mesh);
}

TEST(BuildTetMesh, CubeOfFiveTets) {
  const TetMesh mesh = BuildTetMesh(CubeNodes(), CubeFiveTets());
  EXPECT_EQ(mesh.num_nodes(), 8);
  EXPECT_EQ(mesh.num_edges(), 18);  // 12 cube edges + 6 face diagonals
  EXPECT_EQ(mesh.boundary_triangles.size(), 12u);
  EXPECT_EQ(mesh.boundary_nodes.size(), 8u);
  EXPECT_NEAR(mesh.volume(), 1.0, 1e-14);
  ExpectOutwardBoundary(mesh);
  ExpectValidInvariants(mesh);
}

TEST(BuildTetMesh, CubeOfSixTets) {
  const TetMesh mesh = BuildTetMesh(CubeNodes(0.01), CubeSixTets());
  EXPECT_EQ(mesh.num_edges(), 19);  // + the body diagonal
  EXPECT_EQ(mesh.boundary_triangles.size(), 12u);
  EXPECT_NEAR(mesh.volume(), 1e-6, 1e-20);
  EXPECT_NEAR(mesh.node_volume.sum(), 1e-6, 1e-20);
  ExpectOutwardBoundary(mesh);
  ExpectValidInvariants(mesh);
}

TEST(BuildTetMesh, GridBoundaryAndVolume) {
  const TetMesh mesh = GridMesh(6, 0.01);
  EXPECT_EQ(mesh.num_nodes(), 343);
  EXPECT_EQ(mesh.boundary_triangles.size(), 6u * 36u * 2u);
  EXPECT_EQ(mesh.boundary_nodes.size(), 343u - 125u);
  EXPECT_NEAR(mesh.volume(), 0.06 * 0.06 * 0.06, 1e-15);
  ExpectOutwardBoundary(mesh);
  ExpectValidInvariants(mesh);
}

TEST(BuildTetMesh, RejectsZeroVolumeTet) {
  // Tet 1 is flat: all four nodes on z = 0.
  const std::string error = BuildError(
      Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}}), {{0, 1, 2, 3}, {0, 1, 4, 2}});
  EXPECT_THAT(error, HasSubstr("tet 1 has zero volume"));
}

TEST(BuildTetMesh, RejectsNearlyZeroVolumeTet) {
  const std::string error =
      BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0.3, 0.3, 1e-13}}), {{0, 1, 2, 3}});
  EXPECT_THAT(error, HasSubstr("tet 0 has zero volume"));
}

TEST(BuildTetMesh, RejectsOutOfRangeIndex) {
  const std::string error = BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}}),
                                       {{0, 1, 2, 3}, {1, 2, 3, 99}});
  EXPECT_THAT(error, HasSubstr("tet 1 references node 99, mesh has 5 nodes"));
  const std::string negative =
      BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {{0, 1, -1, 3}});
  EXPECT_THAT(negative, HasSubstr("tet 0 references node -1"));
}

TEST(BuildTetMesh, RejectsRepeatedIndex) {
  const std::string error = BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {{0, 1, 1, 3}});
  EXPECT_THAT(error, HasSubstr("tet 0 repeats node 1"));
}

TEST(BuildTetMesh, RejectsDuplicateNodes) {
  // Node 5 is node 1 moved by 5e-10 m (< 1e-9 m tolerance).
  const std::string error =
      BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}, {1 + 5e-10, 0, 0}}),
                 {{0, 1, 2, 3}, {5, 2, 3, 4}});
  EXPECT_THAT(error, HasSubstr("node 5 duplicates node 1"));
  EXPECT_THAT(error, HasSubstr("distance"));
  // Exactly coincident nodes with tolerance 0.
  const std::string exact = BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}, {1, 0, 0}}),
                                       {{0, 1, 2, 3}, {5, 2, 3, 4}}, 0.0);
  EXPECT_THAT(exact, HasSubstr("node 5 duplicates node 1"));
  // 2e-9 m apart is fine with the default tolerance.
  EXPECT_NO_THROW(BuildTetMesh(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}, {1 + 2e-9, 0, 0}}),
                               {{0, 1, 2, 3}, {5, 2, 3, 4}, {1, 2, 3, 4}}));
}

TEST(BuildTetMesh, RejectsUnusedNode) {
  const std::string error =
      BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {5, 5, 5}}), {{0, 1, 2, 3}});
  EXPECT_THAT(error, HasSubstr("node 4 is used by no tet"));
}

TEST(BuildTetMesh, RejectsDisconnectedMesh) {
  const std::string error = BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1},  //
                                              {5, 0, 0}, {6, 0, 0}, {5, 1, 0}, {5, 0, 1}}),
                                       {{0, 1, 2, 3}, {4, 5, 6, 7}});
  EXPECT_THAT(error, HasSubstr("mesh has 2 connected components; node 4 is not connected to node 0"));
}

TEST(BuildTetMesh, RejectsFaceSharedByThreeTets) {
  const std::string error = BuildError(
      Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.2, 0.2, -1}, {0.3, 0.3, 2}}),
      {{0, 1, 2, 3}, {0, 1, 2, 4}, {0, 1, 2, 5}});
  EXPECT_THAT(error, HasSubstr("face (0, 1, 2) is shared by 3 tets"));
}

TEST(BuildTetMesh, RejectsEmptyAndNonFinite) {
  EXPECT_THAT(BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {}), HasSubstr("no tets"));
  EXPECT_THAT(BuildError(Nodes({{0, 0, 0}, {1, 0, 0}, {0, NAN, 0}, {0, 0, 1}}), {{0, 1, 2, 3}}),
              HasSubstr("node 2 has a non-finite coordinate"));
}

TEST(BuildTetMesh, DuplicateCheckScalesToLargeMeshes) {
  const TetMesh mesh = GridMesh(30, 0.001);  // 29791 nodes, 162000 tets
  EXPECT_EQ(mesh.num_nodes(), 31 * 31 * 31);
}

int Bandwidth(const TetMesh& mesh) {
  int b = 0;
  for (const auto& e : mesh.edges) b = std::max(b, e[1] - e[0]);
  return b;
}

TetMesh Shuffled(const TetMesh& mesh, uint32_t seed) {
  std::vector<int32_t> perm(mesh.num_nodes());
  std::iota(perm.begin(), perm.end(), 0);
  std::mt19937 rng(seed);
  for (size_t i = perm.size() - 1; i > 0; --i) std::swap(perm[i], perm[rng() % (i + 1)]);
  Eigen::Matrix3Xd nodes(3, mesh.num_nodes());
  for (int i = 0; i < mesh.num_nodes(); ++i) nodes.col(perm[i]) = mesh.nodes.col(i);
  Tets tets = mesh.tets;
  for (auto& t : tets)
    for (auto& v : t) v = perm[v];
  return BuildTetMesh(std::move(nodes), std::move(tets));
}

TEST(ReorderNodesForLocality, KeepsMeshAndReducesBandwidth) {
  const TetMesh shuffled = Shuffled(GridMesh(10, 0.01), 42);
  const TetMesh reordered = ReorderNodesForLocality(shuffled);
  EXPECT_EQ(reordered.num_nodes(), shuffled.num_nodes());
  EXPECT_EQ(reordered.num_tets(), shuffled.num_tets());
  EXPECT_EQ(reordered.num_edges(), shuffled.num_edges());
  EXPECT_EQ(reordered.boundary_triangles.size(), shuffled.boundary_triangles.size());
  EXPECT_EQ(reordered.boundary_nodes.size(), shuffled.boundary_nodes.size());
  EXPECT_NEAR(reordered.volume(), shuffled.volume(), 1e-15);
  ExpectOutwardBoundary(reordered);
  ExpectValidInvariants(reordered);
  // Same point set.
  auto sorted_columns = [](const Eigen::Matrix3Xd& m) {
    std::vector<std::array<double, 3>> v(m.cols());
    for (Eigen::Index i = 0; i < m.cols(); ++i) v[i] = {m(0, i), m(1, i), m(2, i)};
    std::sort(v.begin(), v.end());
    return v;
  };
  EXPECT_EQ(sorted_columns(reordered.nodes), sorted_columns(shuffled.nodes));
  EXPECT_GT(Bandwidth(shuffled), shuffled.num_nodes() / 2);
  EXPECT_LT(Bandwidth(reordered), shuffled.num_nodes() / 4) << "RCM bandwidth " << Bandwidth(reordered);
}

TEST(ReorderNodesForLocality, Deterministic) {
  const TetMesh shuffled = Shuffled(GridMesh(5, 0.01), 7);
  const TetMesh a = ReorderNodesForLocality(shuffled);
  const TetMesh b = ReorderNodesForLocality(shuffled);
  EXPECT_EQ(a.nodes, b.nodes);
  EXPECT_EQ(a.tets, b.tets);
  EXPECT_EQ(a.edges, b.edges);
}

TEST(ReorderNodesForLocality, SmallMeshes) {
  const TetMesh one =
      ReorderNodesForLocality(BuildTetMesh(Nodes({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}}), {{0, 1, 2, 3}}));
  EXPECT_EQ(one.num_nodes(), 4);
  EXPECT_NEAR(one.volume(), 1.0 / 6.0, 1e-15);
  const TetMesh cube = ReorderNodesForLocality(BuildTetMesh(CubeNodes(), CubeFiveTets()));
  EXPECT_EQ(cube.num_edges(), 18);
  EXPECT_NEAR(cube.volume(), 1.0, 1e-14);
}

}  // namespace
}  // namespace softservo

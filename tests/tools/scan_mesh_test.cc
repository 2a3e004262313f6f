// The height-field reconstruction and the meshing of closed surfaces (core/perception/height_field.h,
// GenerateMeshFromSurface in io/gmsh_io.h), on synthetic clouds of an analytic half
// ellipsoid: no camera, exact reference volumes.
#include "core/perception/height_field.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "io/gmsh_io.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;

constexpr double kA = 0.10, kB = 0.07, kC = 0.06;  // [m] the paper's half ball
const double kVolume = 2.0 / 3.0 * std::numbers::pi * kA * kB * kC;
const double kFootprint = std::numbers::pi * kA * kB;

// Points of the half ellipsoid's dome above z_min on a jittered 1 mm grid in (x, y)
// (seeded), plus its side band below 20 mm sampled in angle and height: what several
// views around the object see; z noise of sigma [m].
Eigen::Matrix3Xd DomeCloud(double sigma, uint64_t seed, double z_min = 0.005) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.4e-3, 0.4e-3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Eigen::Vector3d> points;
  for (double x = -kA; x <= kA; x += 1e-3) {
    for (double y = -kB; y <= kB; y += 1e-3) {
      const double px = x + jitter(rng), py = y + jitter(rng);
      const double q = 1.0 - (px / kA) * (px / kA) - (py / kB) * (py / kB);
      if (q <= 0) continue;
      const double z = kC * std::sqrt(q) + sigma * noise(rng);
      if (z > z_min) points.emplace_back(px, py, z);
    }
  }
  for (int k = 0; k < 4000; ++k) {
    const double t = 2.0 * std::numbers::pi * k / 4000.0;
    for (double z = z_min; z < 0.02; z += 1e-3) {
      const double r = std::sqrt(1.0 - (z / kC) * (z / kC));
      points.emplace_back(kA * r * std::cos(t), kB * r * std::sin(t), z + sigma * noise(rng));
    }
  }
  Eigen::Matrix3Xd cloud(3, static_cast<Eigen::Index>(points.size()));
  for (size_t i = 0; i < points.size(); ++i) cloud.col(static_cast<Eigen::Index>(i)) = points[i];
  return cloud;
}

TEST(HeightField, HalfEllipsoidIsClosedWithTheRightVolumeAndFootprint) {
  HeightFieldStats stats;
  const ClosedSurface surface = ReconstructHeightField({DomeCloud(0.0, 1)}, {}, &stats);
  EXPECT_NO_THROW(ValidateClosedSurface(surface));
  // errors: half a cell along the rim (~2.5 mm x 0.54 m perimeter x ~10 mm / 2) and
  // the cells' linear interpolation of a curved dome; both well under 2 %
  EXPECT_NEAR(stats.volume_m3 / kVolume, 1.0, 0.02) << stats.volume_m3 * 1e6 << " cm^3";
  EXPECT_NEAR(ClosedSurfaceVolume(surface), stats.volume_m3, 1e-12);
  EXPECT_NEAR(stats.footprint_area_m2 / kFootprint, 1.0, 0.02);
  EXPECT_NEAR(stats.max_height_m, kC, 1.5e-3);
  EXPECT_EQ(stats.cells_dropped, 0);
  EXPECT_GE(stats.wall_rows, 1);
  // flat bottom on the table, nothing below it
  EXPECT_DOUBLE_EQ(surface.vertices.row(2).minCoeff(), 0.0);
}

TEST(HeightField, NoisyViewsIslandsAndAnUnseenHoleAreHandled) {
  // two noisy "views" (1.5 mm, a D435 at 0.5 m), a cluster of noise points 5 cm beside
  // the object, and a disc of 15 mm radius on the dome that no view saw
  Eigen::Matrix3Xd a = DomeCloud(0.0015, 2), b = DomeCloud(0.0015, 3);
  std::vector<int> keep;
  for (Eigen::Index k = 0; k < a.cols(); ++k)
    if (a.col(k).head<2>().norm() > 0.015) keep.push_back(static_cast<int>(k));
  Eigen::Matrix3Xd holed(3, static_cast<Eigen::Index>(keep.size()));
  for (size_t k = 0; k < keep.size(); ++k) holed.col(static_cast<Eigen::Index>(k)) = a.col(keep[k]);
  for (Eigen::Index k = 0; k < b.cols(); ++k)
    if (b.col(k).head<2>().norm() <= 0.015) b.col(k).z() = NAN;  // missing pixels
  Eigen::Matrix3Xd island(3, 40);
  for (int k = 0; k < 40; ++k) island.col(k) = Eigen::Vector3d(0.15 + 1e-4 * k, 0.0, 0.008);
  HeightFieldStats stats;
  const ClosedSurface surface = ReconstructHeightField({holed, b, island}, {}, &stats);
  EXPECT_NO_THROW(ValidateClosedSurface(surface));
  EXPECT_GT(stats.cells_dropped, 0) << "the island must not be part of the object";
  EXPECT_GT(stats.cells_added, 100) << "the unseen disc (~113 cells) must be filled";
  EXPECT_NEAR(stats.volume_m3 / kVolume, 1.0, 0.02);
  EXPECT_LT(surface.vertices.row(0).maxCoeff(), kA + 0.005) << "the island left a trace";
}

TEST(HeightField, ThinSpursAreOpenedAwaySoTheOutlineIsFullySmoothed) {
  // a 1-cell-wide, 20 mm long spur of 10 mm height off the rim (a cable, a seam of
  // mixed pixels): the opening removes it instead of the outline folding around it
  Eigen::Matrix3Xd spur(3, 2000);
  for (int k = 0; k < 2000; ++k) spur.col(k) = Eigen::Vector3d(kA - 0.002 + 4e-5 * (k / 4), 0.0011 + 1e-4 * (k % 4), 0.01);
  HeightFieldStats stats;
  const ClosedSurface surface = ReconstructHeightField({DomeCloud(0.0, 1), spur}, {}, &stats);
  EXPECT_NO_THROW(ValidateClosedSurface(surface));
  EXPECT_GE(stats.cells_removed, 6);
  EXPECT_EQ(stats.outline_smooth_iterations, HeightFieldParams{}.boundary_smooth_iterations);
  EXPECT_GT(stats.outline_inset_m, 0.0);
  EXPECT_LT(surface.vertices.row(0).maxCoeff(), kA + 0.003) << "the spur is still there";
}

TEST(HeightField, DeterministicAndIndependentOfPointOrder) {
  const Eigen::Matrix3Xd cloud = DomeCloud(0.001, 4);
  const Eigen::Matrix3Xd reversed = cloud.rowwise().reverse();
  const ClosedSurface a = ReconstructHeightField({cloud});
  const ClosedSurface b = ReconstructHeightField({reversed});
  ASSERT_EQ(a.vertices.cols(), b.vertices.cols());
  EXPECT_TRUE((a.vertices.array() == b.vertices.array()).all());
  EXPECT_EQ(a.triangles, b.triangles);
}

TEST(HeightField, BadInputIsNamed) {
  HeightFieldParams p;
  p.cell_m = 0;
  p.height_quantile = 1.5;
  try {
    ReconstructHeightField({DomeCloud(0, 1)}, p);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("cell_m: expected [0.0002, 0.05] m, got 0"));
    EXPECT_THAT(e.what(), HasSubstr("height_quantile: expected [0, 1], got 1.5"));
  }
  Eigen::Matrix3Xd flat(3, 100);
  for (int k = 0; k < 100; ++k) flat.col(k) = Eigen::Vector3d(1e-4 * k, 0, 0.001);
  try {
    ReconstructHeightField({flat});
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("no object in the clouds"));
  }
  EXPECT_THROW(ReconstructHeightField({Eigen::Matrix3Xd(3, 0)}), std::runtime_error);
}

TEST(ClosedSurface, ValidationNamesTheProblem) {
  ClosedSurface s = ReconstructHeightField({DomeCloud(0, 1)});
  ClosedSurface open = s;
  open.triangles.pop_back();
  EXPECT_THROW(
      {
        try {
          ValidateClosedSurface(open);
        } catch (const std::invalid_argument& e) {
          EXPECT_THAT(e.what(), HasSubstr("has no opposite triangle"));
          throw;
        }
      },
      std::invalid_argument);
  ClosedSurface inward = s;
  for (auto& t : inward.triangles) std::swap(t[1], t[2]);
  try {
    ValidateClosedSurface(inward);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("expected > 0 (normals must point outward)"));
  }
  ClosedSurface bad_index = s;
  bad_index.triangles[0][0] = -1;
  try {
    ValidateClosedSurface(bad_index);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("triangle 0 has vertex index -1"));
  }
}

TEST(GenerateMeshFromSurface, HitsTheTargetAndKeepsTheVolume) {
  const ClosedSurface surface = ReconstructHeightField({DomeCloud(0.0, 1)});
  std::string log;
  const TetMesh mesh = io::GenerateMeshFromSurface(surface, 2059, &log);
  std::printf("%s", log.c_str());
  EXPECT_NEAR(mesh.num_nodes() / 2059.0, 1.0, 0.03);
  // the remeshed surface's chords cut the curved dome: well under 1 % at h ~ 8 mm
  EXPECT_NEAR(mesh.volume() / ClosedSurfaceVolume(surface), 1.0, 0.01);
  // a valid simulation mesh (rebuilt from scratch: BuildTetMesh's checks)
  EXPECT_NO_THROW(BuildTetMesh(mesh.nodes, mesh.tets));
  EXPECT_EQ(mesh.nodes.row(2).minCoeff(), 0.0) << "the bottom stays on the table";
}

TEST(GenerateMeshFromSurface, Deterministic) {
  const ClosedSurface surface = ReconstructHeightField({DomeCloud(0.0015, 5)});
  const TetMesh a = io::GenerateMeshFromSurface(surface, 800);
  const TetMesh b = io::GenerateMeshFromSurface(surface, 800);
  EXPECT_NEAR(a.num_nodes() / 800.0, 1.0, 0.03);
  ASSERT_EQ(a.num_nodes(), b.num_nodes());
  EXPECT_TRUE((a.nodes.array() == b.nodes.array()).all());
  EXPECT_EQ(a.tets, b.tets);
}

TEST(GenerateMeshFromSurface, RejectsBadInput) {
  const ClosedSurface surface = ReconstructHeightField({DomeCloud(0.0, 1)});
  EXPECT_THROW(io::GenerateMeshFromSurface(surface, 10), std::invalid_argument);
  EXPECT_THROW(io::GenerateMeshFromSurface(surface, 2059, nullptr, 0.0), std::invalid_argument);
  ClosedSurface open = surface;
  open.triangles.resize(open.triangles.size() / 2);
  EXPECT_THROW(io::GenerateMeshFromSurface(open, 2059), std::invalid_argument);
}

}  // namespace
}  // namespace softservo

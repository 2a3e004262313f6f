// Tests of core/correction: visibility from the camera, rigid ICP (against a known
// transform and against pcl::IterativeClosestPoint), the two-way correspondences, and
// the correction of an offset, undeformed coarse MSM onto a pressed truth through its
// camera-visible surface (docs/architecture.md, core/correction).
#include "core/correction/correction.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <set>

#include "core/loop/closed_loop.h"
#include "tests/support/model_oracles.h"
#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "io/gmsh_io.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;
constexpr double kDeg = std::numbers::pi / 180;

// ---------------------------------------------------------------------------------------
// helpers
// ---------------------------------------------------------------------------------------

// A solid made of axis-aligned cubes of side h on an nx x ny x nz grid (cube (i, j, k)
// spans origin + h [i, i+1] x [j, j+1] x [k, k+1]) where `keep(i, j, k)`; each cube is
// split into the 6 Kuhn tets along its main diagonal (conforming across cubes).
template <class Keep>
TetMesh CubeSolid(int nx, int ny, int nz, double h, const Eigen::Vector3d& origin, Keep keep) {
  std::map<std::array<int, 3>, int32_t> index;
  std::vector<Eigen::Vector3d> nodes;
  auto node = [&](int i, int j, int k) {
    auto [it, inserted] = index.try_emplace({i, j, k}, static_cast<int32_t>(nodes.size()));
    if (inserted) nodes.push_back(origin + h * Eigen::Vector3d(i, j, k));
    return it->second;
  };
  std::vector<std::array<int32_t, 4>> tets;
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        if (!keep(i, j, k)) continue;
        for (const auto& p : perms) {
          std::array<int, 3> c{i, j, k};
          std::array<int32_t, 4> tet;
          tet[0] = node(c[0], c[1], c[2]);
          for (int s = 0; s < 3; ++s) {
            ++c[p[s]];
            tet[s + 1] = node(c[0], c[1], c[2]);
          }
          tets.push_back(tet);
        }
      }
  Eigen::Matrix3Xd x(3, static_cast<Eigen::Index>(nodes.size()));
  for (size_t n = 0; n < nodes.size(); ++n) x.col(static_cast<Eigen::Index>(n)) = nodes[n];
  return BuildTetMesh(std::move(x), std::move(tets));
}

// Camera at `eye` looking at `target` (OpenCV axes: z forward, x right, y down);
// `up` is a world direction that appears up in the image.
Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x, T.linear().col(1) = y, T.linear().col(2) = z;
  T.translation() = eye;
  return T;
}

Eigen::Isometry3d TopDownCamera(double height) {
  return LookAt(Eigen::Vector3d(0, 0, height), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitY());
}

// Does the segment p -> q cross the open box (lo, hi)? (slab method)
bool SegmentHitsBox(const Eigen::Vector3d& p, const Eigen::Vector3d& q, const Eigen::Vector3d& lo,
                    const Eigen::Vector3d& hi) {
  double t0 = 0, t1 = 1;
  const Eigen::Vector3d d = q - p;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-15) {
      if (p[a] <= lo[a] || p[a] >= hi[a]) return false;
      continue;
    }
    double ta = (lo[a] - p[a]) / d[a], tb = (hi[a] - p[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta), t1 = std::min(t1, tb);
    if (t0 >= t1) return false;
  }
  return true;
}

// Independent reference for the camera: ray-casts the boundary triangles at every
// `stride`-th full-resolution pixel (Moeller-Trumbore, nearest hit). Returns the hit
// points in the world frame, optionally the triangles hit.
Eigen::Matrix3Xd RayCast(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Isometry3d& T_world_cam,
                         const CameraIntrinsics& K, int stride, std::set<int>* hit_triangles = nullptr) {
  const Eigen::Isometry3d T_cam_world = T_world_cam.inverse();
  const Eigen::Matrix3Xd xc = T_cam_world * x;
  const int W = K.width, H = K.height;
  std::vector<double> best(static_cast<size_t>(W) * H, std::numeric_limits<double>::infinity());
  std::vector<int> best_tri(best.size(), -1);
  for (int t = 0; t < static_cast<int>(mesh.boundary_triangles.size()); ++t) {
    const auto& tri = mesh.boundary_triangles[t];
    const Eigen::Vector3d a = xc.col(tri[0]), b = xc.col(tri[1]), c = xc.col(tri[2]);
    if (a.z() <= K.z_near || b.z() <= K.z_near || c.z() <= K.z_near) continue;
    double umin = 1e9, umax = -1e9, vmin = 1e9, vmax = -1e9;
    for (const Eigen::Vector3d* p : {&a, &b, &c}) {
      const Eigen::Vector2d uv = K.Project(*p);
      umin = std::min(umin, uv.x()), umax = std::max(umax, uv.x());
      vmin = std::min(vmin, uv.y()), vmax = std::max(vmax, uv.y());
    }
    const Eigen::Vector3d e1 = b - a, e2 = c - a;
    for (int v = std::max(0, static_cast<int>(std::ceil(vmin))); v <= std::min(H - 1, static_cast<int>(vmax)); ++v) {
      if (v % stride) continue;
      for (int u = std::max(0, static_cast<int>(std::ceil(umin))); u <= std::min(W - 1, static_cast<int>(umax)); ++u) {
        if (u % stride) continue;
        const Eigen::Vector3d dir = K.Unproject(u, v, 1.0);  // ray point at depth 1
        const Eigen::Vector3d pv = dir.cross(e2);
        const double det = e1.dot(pv);
        if (std::abs(det) < 1e-18) continue;
        const Eigen::Vector3d tv = -a;
        const double bu = tv.dot(pv) / det;
        if (bu < 0 || bu > 1) continue;
        const Eigen::Vector3d qv = tv.cross(e1);
        const double bv = dir.dot(qv) / det;
        if (bv < 0 || bu + bv > 1) continue;
        const double depth = e2.dot(qv) / det;  // ray parameter = depth (dir has z = 1)
        const size_t cell = static_cast<size_t>(v) * W + u;
        if (depth > K.z_near && depth < best[cell]) best[cell] = depth, best_tri[cell] = t;
      }
    }
  }
  std::vector<Eigen::Vector3d> pts;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const size_t cell = static_cast<size_t>(v) * W + u;
      if (best_tri[cell] < 0) continue;
      pts.push_back(T_world_cam * K.Unproject(u, v, best[cell]));
      if (hit_triangles) hit_triangles->insert(best_tri[cell]);
    }
  Eigen::Matrix3Xd out(3, static_cast<Eigen::Index>(pts.size()));
  for (size_t k = 0; k < pts.size(); ++k) out.col(static_cast<Eigen::Index>(k)) = pts[k];
  return out;
}

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5).
Eigen::Vector3d ClosestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                       const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
  const double denom = 1 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

// RMS over `nodes` of the distance from x_model to the triangles `tris` of the truth.
double RmsToSurface(const Eigen::Matrix3Xd& x_model, const std::vector<int32_t>& nodes, const TetMesh& truth_mesh,
                    const Eigen::Matrix3Xd& x_truth, const std::set<int>& tris) {
  double sum2 = 0;
  for (const int32_t i : nodes) {
    double best = std::numeric_limits<double>::infinity();
    for (const int t : tris) {
      const auto& tri = truth_mesh.boundary_triangles[t];
      const Eigen::Vector3d q =
          ClosestPointOnTriangle(x_model.col(i), x_truth.col(tri[0]), x_truth.col(tri[1]), x_truth.col(tri[2]));
      best = std::min(best, (q - x_model.col(i)).squaredNorm());
    }
    sum2 += best;
  }
  return std::sqrt(sum2 / nodes.size());
}

double AngleBetween(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B) {
  return Eigen::AngleAxisd(A.linear().transpose() * B.linear()).angle();
}

// An egg-crate surface z = f(x, y) on an s-spaced grid over |x| < 0.08, |y| < 0.05 [m]
// (bumps of 8 mm, wavelengths 60 and 50 mm, on a saddle): no direction in which it
// slides over itself, so ICP is well posed. (A dome is a poor test: rotating a sphere
// about its centre slides it over itself, and point-to-point ICP stalls along such
// directions.)
Eigen::Matrix3Xd EggCrate(double s, double offset = 0) {
  std::vector<Eigen::Vector3d> pts;
  const double two_pi = 2 * std::numbers::pi;
  const int nx = static_cast<int>(std::floor((0.16 - offset) / s + 1e-9));
  const int ny = static_cast<int>(std::floor((0.10 - offset) / s + 1e-9));
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double x = -0.08 + offset + i * s, y = -0.05 + offset + j * s;
      pts.emplace_back(x, y, 0.03 + 0.008 * std::sin(two_pi * x / 0.06 + 1) * std::cos(two_pi * y / 0.05 + 0.5) +
                                 0.5 * x * x - 0.8 * y * y);
    }
  Eigen::Matrix3Xd out(3, static_cast<Eigen::Index>(pts.size()));
  for (size_t k = 0; k < pts.size(); ++k) out.col(static_cast<Eigen::Index>(k)) = pts[k];
  return out;
}

Eigen::Isometry3d KnownMotion() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(3 * kDeg, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.004, -0.003, 0.002);
  return T;
}

// ---------------------------------------------------------------------------------------
// (i) visibility
// ---------------------------------------------------------------------------------------

// 100 x 80 x 40 mm box on the table, camera 0.5 m above its centre looking down: the
// top face is seen, the vertical sides are not (perspective from above the centre shows
// none of them), nor the bottom on the table. Exact, with and without the normal test,
// at 160 x 120 and at full resolution.
TEST(Visibility, BoxFromAboveSeesExactlyTheTopFace) {
  const TetMesh box = CubeSolid(10, 8, 4, 0.01, Eigen::Vector3d(-0.05, -0.04, 0), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  std::vector<int32_t> top, bottom;
  for (int32_t i : box.boundary_nodes) {
    if (box.nodes(2, i) > 0.04 - 1e-9) top.push_back(i);
    if (box.nodes(2, i) < 1e-9) bottom.push_back(i);
  }
  ASSERT_EQ(top.size(), 11u * 9u);
  for (const int downsample : {4, 1})
    for (const double min_cos : {0.0, -2.0}) {
      const auto visible = VisibleSurfaceNodes(box, box.nodes, TopDownCamera(0.5), K, 0.004, downsample, min_cos);
      EXPECT_EQ(visible, top) << "downsample " << downsample << ", min_facing_cos " << min_cos;
    }
}

// An L-shaped solid (base 150 x 60 x 10 mm, tower 30 x 60 x 50 mm at its -x end) seen
// obliquely from the -x side: the base's top face just behind the tower faces the
// camera but is hidden by the tower (self-occlusion through the z-buffer, not the
// normal test). Reference: the segment node -> camera against the tower box, shrunk by
// a margin for "surely hidden" and grown by it for "surely visible". Only the interior
// of the base's top face is checked: at the solid's sharp edges the vertex normal mixes
// the two faces (a limitation of the normal test, irrelevant on a smooth object).
TEST(Visibility, TowerHidesThePartOfTheBaseBehindIt) {
  const double h = 0.01;
  const TetMesh solid = CubeSolid(15, 6, 5, h, Eigen::Vector3d(-0.06, -0.03, 0),
                                  [](int i, int, int k) { return k == 0 || i < 3; });
  const Eigen::Vector3d tower_lo(-0.06, -0.03, 0), tower_hi(-0.03, 0.03, 0.05);
  const Eigen::Vector3d eye(-0.35, 0.0, 0.25);
  const Eigen::Isometry3d T_world_cam = LookAt(eye, Eigen::Vector3d(0, 0, 0), Eigen::Vector3d::UnitZ());
  const CameraIntrinsics K;
  for (const double min_cos : {0.0, -2.0}) {
    const auto visible = VisibleSurfaceNodes(solid, solid.nodes, T_world_cam, K, 0.003, 4, min_cos);
    const std::set<int32_t> vis(visible.begin(), visible.end());
    const double margin = 0.004;
    const Eigen::Vector3d m = Eigen::Vector3d::Constant(margin);
    int sure_hidden = 0, sure_visible = 0;
    for (int32_t i : solid.boundary_nodes) {
      const Eigen::Vector3d p = solid.nodes.col(i);
      // the interior of the base's exposed top face
      if (std::abs(p.z() - h) > 1e-9 || p.x() < -0.03 + 1e-9 || p.x() > 0.09 - 1e-9 || std::abs(p.y()) > 0.03 - 1e-9)
        continue;
      if (SegmentHitsBox(p, eye, tower_lo + m, tower_hi - m)) {
        ++sure_hidden;
        EXPECT_FALSE(vis.count(i)) << "node " << i << " at " << p.transpose() << " is behind the tower";
      } else if (!SegmentHitsBox(p, eye, tower_lo - m, tower_hi + m)) {
        ++sure_visible;
        EXPECT_TRUE(vis.count(i)) << "node " << i << " at " << p.transpose() << " is in plain view";
      }
    }
    EXPECT_GE(sure_hidden, 20) << "the scene must actually hide part of the base";
    EXPECT_GE(sure_visible, 15);
    // the tower's top (but its back edge, see above) is seen; its back face (+x, above
    // the base) and the bottom are not
    for (int32_t i : solid.boundary_nodes) {
      const Eigen::Vector3d p = solid.nodes.col(i);
      if (p.z() > 0.05 - 1e-9 && p.x() < -0.03 - 1e-9) {
        EXPECT_TRUE(vis.count(i)) << "tower top node " << i;
      }
      if (p.z() < 1e-9 && p.x() > -0.06 + 1e-9) {  // (the front face's bottom edge is seen)
        EXPECT_FALSE(vis.count(i)) << "bottom node " << i;
      }
      if (std::abs(p.x() + 0.03) < 1e-9 && p.z() > h + 1e-9 && p.z() < 0.05 - 1e-9) {
        EXPECT_FALSE(vis.count(i)) << "tower back node " << i;
      }
    }
  }
}

TEST(Visibility, NothingBehindOrOutsideTheCamera) {
  const TetMesh box = CubeSolid(3, 3, 3, 0.01, Eigen::Vector3d(-0.015, -0.015, 0), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  // looking up from below the table, away from the box
  const Eigen::Isometry3d away = LookAt(Eigen::Vector3d(0, 0, 0.5), Eigen::Vector3d(0, 0, 1), Eigen::Vector3d::UnitY());
  EXPECT_TRUE(VisibleSurfaceNodes(box, box.nodes, away, K, 0.004, 4).empty());
  // looking down, but 1 m to the side: out of the image
  const Eigen::Isometry3d aside = LookAt(Eigen::Vector3d(1, 0, 0.5), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d::UnitY());
  EXPECT_TRUE(VisibleSurfaceNodes(box, box.nodes, aside, K, 0.004, 4).empty());
}

TEST(Visibility, RejectsBadArguments) {
  const TetMesh box = CubeSolid(2, 2, 2, 0.01, Eigen::Vector3d::Zero(), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  try {
    VisibleSurfaceNodes(box, Eigen::Matrix3Xd::Zero(3, 5), TopDownCamera(0.5), K, 0.004, 4);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("x has 5 columns, the mesh has 27 nodes"));
  }
  try {
    VisibleSurfaceNodes(box, box.nodes, TopDownCamera(0.5), K, 0.004, 0);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("downsample must be >= 1, got 0"));
  }
}

// ---------------------------------------------------------------------------------------
// (ii) rigid ICP
// ---------------------------------------------------------------------------------------

// Noise-free: the target is the moved surface on an 8x denser grid that contains the
// source's points (so the exact answer has zero residual). With a target only 1-2x
// denser than the source, point-to-point ICP (PCL's too) stalls one target spacing
// short of the answer (a fixed point where every source point pairs with the
// neighbour of its true partner: 1 mm off at 4 / 1 mm, 0.5 mm at 4 / 0.5 mm).
TEST(RigidIcp, RecoversAKnownRigidMotion) {
  const Eigen::Matrix3Xd source = EggCrate(0.008);
  const Eigen::Isometry3d T_true = KnownMotion();
  const Eigen::Matrix3Xd target = T_true * EggCrate(0.001);
  IcpParams p;
  p.max_iterations = 100;
  const IcpResult r = RigidIcp(source, target, p);
  EXPECT_TRUE(r.converged) << r.reason;
  EXPECT_LT(AngleBetween(r.T, T_true), 0.1 * kDeg);
  EXPECT_LT((r.T.translation() - T_true.translation()).norm(), 1e-4);
  // on this data the exact solution has zero residual: much tighter in fact
  EXPECT_LT(AngleBetween(r.T, T_true), 1e-6);
  EXPECT_LT((r.T.translation() - T_true.translation()).norm(), 1e-8);
  EXPECT_LT(r.rms, 1e-8);
  EXPECT_EQ(r.num_correspondences, source.cols());
}

// Against PCL on the same data: the target a different (offset) sampling with seeded
// noise, same distance rejection, both run to tight convergence.
TEST(RigidIcp, AgreesWithPclIterativeClosestPoint) {
  const Eigen::Matrix3Xd source = EggCrate(0.004);
  Eigen::Matrix3Xd target = KnownMotion() * EggCrate(0.002, 0.001);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.0005);
  for (Eigen::Index j = 0; j < target.cols(); ++j)
    for (int a = 0; a < 3; ++a) target(a, j) += noise(rng);

  IcpParams p;
  p.max_iterations = 200;
  p.max_correspondence_distance = 0.01;
  p.median_factor = 0;  // PCL's default ICP rejects by distance only
  p.translation_tolerance = 1e-10;
  p.rotation_tolerance = 1e-10;
  const IcpResult mine = RigidIcp(source, target, p);
  ASSERT_TRUE(mine.converged) << mine.reason;

  auto to_pcl = [](const Eigen::Matrix3Xd& m) {
    auto c = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      c->push_back(pcl::PointXYZ(static_cast<float>(m(0, j)), static_cast<float>(m(1, j)), static_cast<float>(m(2, j))));
    return c;
  };
  pcl::IterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ, double> icp;
  icp.setInputSource(to_pcl(source));
  icp.setInputTarget(to_pcl(target));
  icp.setMaxCorrespondenceDistance(0.01);
  icp.setMaximumIterations(200);
  icp.setTransformationEpsilon(1e-20);
  icp.setTransformationRotationEpsilon(1 - 1e-15);
  icp.setEuclideanFitnessEpsilon(1e-20);
  pcl::PointCloud<pcl::PointXYZ> aligned;
  icp.align(aligned);
  ASSERT_TRUE(icp.hasConverged());
  Eigen::Isometry3d T_pcl(icp.getFinalTransformation());

  EXPECT_LT(AngleBetween(mine.T, T_pcl), 0.01 * kDeg) << "PCL:\n" << T_pcl.matrix() << "\nmine:\n" << mine.T.matrix();
  EXPECT_LT((mine.T.translation() - T_pcl.translation()).norm(), 1e-5);
  // and both near the truth: point-to-point ICP onto a surface sampled every 2 mm stops
  // within about one spacing along the dome's near-sliding directions (nearest points
  // lock), whatever the implementation
  EXPECT_LT(AngleBetween(mine.T, KnownMotion()), 0.1 * kDeg);
  EXPECT_LT((mine.T.translation() - KnownMotion().translation()).norm(), 2e-3);
}

TEST(RigidIcp, FailsCleanlyWithoutCorrespondences) {
  const Eigen::Matrix3Xd source = EggCrate(0.01);
  Eigen::Matrix3Xd target = source;
  target.row(2).array() += 1.0;  // 1 m away, beyond the 2 cm rejection distance
  const IcpResult r = RigidIcp(source, target);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_THAT(r.reason, HasSubstr("0 correspondences within the rejection distance at iteration 1"));
  EXPECT_THROW(RigidIcp(Eigen::Matrix3Xd(3, 0), target), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------
// two-way correspondences
// ---------------------------------------------------------------------------------------

// Two nodes on the x axis, four cloud points: worked by hand.
//   a_0 = 0.1, a_1 = 0.9 (nearest cloud points);
//   points 0.1, 0.2 choose node 0; 0.9 chooses node 1; 5.0 chooses node 1 at distance 4
//   > max 1 (rejected): b_0 = 0.15, b_1 = 0.9;
//   w = 0.5: p_0 = 0.125, p_1 = 0.9; w = 0: a; w = 1: b.
// A third node at x = 10 has its nearest point 5 away: no target.
TEST(TwoWayCorrespondences, TradeOffBetweenModelToCloudAndCloudToModel) {
  Eigen::Matrix3Xd model = Eigen::Matrix3Xd::Zero(3, 3), cloud = Eigen::Matrix3Xd::Zero(3, 5);
  model(0, 1) = 1.0, model(0, 2) = 10.0;
  cloud(0, 0) = 0.1, cloud(0, 1) = 0.2, cloud(0, 2) = 0.9, cloud(0, 3) = 5.0;
  cloud.col(4).setConstant(std::numeric_limits<double>::quiet_NaN());  // ignored
  std::vector<int32_t> kept;
  Eigen::Matrix3Xd p;
  const double expected[3][2] = {{0.1, 0.9}, {0.125, 0.9}, {0.15, 0.9}};
  const double weights[3] = {0.0, 0.5, 1.0};
  for (int c = 0; c < 3; ++c) {
    TwoWayCorrespondences(model, cloud, 1.0, weights[c], kept, p);
    ASSERT_EQ(kept, (std::vector<int32_t>{0, 1})) << "w = " << weights[c];
    EXPECT_NEAR(p(0, 0), expected[c][0], 1e-15);
    EXPECT_NEAR(p(0, 1), expected[c][1], 1e-15);
    EXPECT_EQ(p.row(1).norm() + p.row(2).norm(), 0.0);
  }
  EXPECT_THROW(TwoWayCorrespondences(model, cloud, 1.0, 1.5, kept, p), std::invalid_argument);
}

// The targets are the cloud points in the world frame, not the cloud brought back into
// the model's frame: a box whose top is seen 3 mm higher than the model's gets targets
// 3 mm above its top nodes (the ICP finds the 3 mm and only pairs the points).
TEST(ComputeCorrectionTargets, TargetsAreTheCloudInTheWorldFrame) {
  const TetMesh box = CubeSolid(10, 8, 4, 0.01, Eigen::Vector3d(-0.05, -0.04, 0), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  const Eigen::Isometry3d cam = TopDownCamera(0.5);
  Eigen::Matrix3Xd x = box.nodes;
  Eigen::Matrix3Xd truth = box.nodes;
  truth.row(2).array() *= 1.075;  // top at 43 mm instead of 40
  const Eigen::Matrix3Xd cloud = RayCast(box, truth, cam, K, 2);
  CorrectionWorkspace ws;
  const CorrectionTargets c = ComputeCorrectionTargets(box, x, cloud, cam, K, CorrectionParams{}, ws);
  ASSERT_TRUE(c.ok) << c.reason;
  EXPECT_EQ(c.num_visible, 99u);
  EXPECT_EQ(c.nodes.size(), 99u);
  EXPECT_NEAR(c.icp.translation().z(), 0.003, 1e-4);
  EXPECT_GE(c.rms_model_to_cloud, 0.003 - 1e-9);  // 3 mm up, plus the cloud's lateral spacing
  EXPECT_LT(c.rms_model_to_cloud, 0.0032);
  for (size_t k = 0; k < c.nodes.size(); ++k) {
    const Eigen::Vector3d gap = c.targets.col(static_cast<Eigen::Index>(k)) - x.col(c.nodes[k]);
    EXPECT_NEAR(gap.z(), 0.003, 1e-9) << "node " << c.nodes[k];
    // laterally within the cloud's spacing (~1.5 mm) plus, on the face's border, the
    // cloud -> model mean of a half Voronoi cell (a quarter of the 10 mm node spacing)
    EXPECT_LT(gap.head<2>().norm(), 0.0035) << "node " << c.nodes[k];
  }
  // the same workspace again gives the same answer, bit for bit
  const CorrectionTargets again = ComputeCorrectionTargets(box, x, cloud, cam, K, CorrectionParams{}, ws);
  EXPECT_EQ(again.nodes, c.nodes);
  EXPECT_EQ(again.targets, c.targets);
}

TEST(ComputeCorrectionTargets, RefusesFramesWithoutData) {
  const TetMesh box = CubeSolid(4, 4, 2, 0.01, Eigen::Vector3d(-0.02, -0.02, 0), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  const Eigen::Isometry3d cam = TopDownCamera(0.5);
  Eigen::Matrix3Xd nan_cloud = Eigen::Matrix3Xd::Constant(3, 100, std::numeric_limits<double>::quiet_NaN());
  CorrectionTargets c = ComputeCorrectionTargets(box, box.nodes, nan_cloud, cam, K, CorrectionParams{});
  EXPECT_FALSE(c.ok);
  EXPECT_TRUE(c.nodes.empty());
  EXPECT_THAT(c.reason, HasSubstr("0 finite cloud points, need at least 10"));
  // the cloud 30 cm away from the model: ICP finds nobody within its 2 cm
  Eigen::Matrix3Xd far = RayCast(box, box.nodes, cam, K, 2);
  far.row(0).array() += 0.3;
  c = ComputeCorrectionTargets(box, box.nodes, far, cam, K, CorrectionParams{});
  EXPECT_FALSE(c.ok);
  EXPECT_THAT(c.reason, HasSubstr("correspondences within the rejection distance"));
  // an alignment larger than the plausible motion is refused
  Eigen::Matrix3Xd shifted = RayCast(box, box.nodes, cam, K, 2);
  shifted.row(2).array() += 0.015;
  CorrectionParams strict;
  strict.max_icp_translation = 0.005;
  c = ComputeCorrectionTargets(box, box.nodes, shifted, cam, K, strict);
  EXPECT_FALSE(c.ok);
  EXPECT_THAT(c.reason, HasSubstr("ICP moves the visible surface by"));
}

// ---------------------------------------------------------------------------------------
// (iii) correction of an offset, undeformed coarse model onto a pressed truth
// ---------------------------------------------------------------------------------------

struct Scene {
  TetMesh mesh;
  MsmModel truth_model, coarse_model;
  MsmState truth, coarse;
  Eigen::Isometry3d camera;
  CameraIntrinsics K;
};

// Half ellipsoid 100 x 70 x 60 mm (the paper's ball), ~1500 nodes. Truth: the MSM of
// that mesh with the paper's K and D, pressed 10 mm down at a dome node 40 mm off-centre
// and settled. Coarse: the same mesh, unpressed, moved rigidly by 2 deg about the y axis
// through its -x edge (lifting the +x end 7 mm) and by (4, 3, 1.5) mm.
Scene MakeScene() {
  Scene s;
  io::ShapeSpec spec;
  spec.target_nodes = 1500;
  s.mesh = io::GenerateMesh(spec);
  const Eigen::Vector3d press_point(0.04, 0.0, 0.06 * std::sqrt(1 - 0.16));
  int press = -1;
  double best = 1e9;
  for (int32_t i : s.mesh.boundary_nodes)
    if (const double d = (s.mesh.nodes.col(i) - press_point).norm(); d < best) best = d, press = i;
  MsmParams params;  // K = diag(30, 10, 30) N/m, D_v = 0.35 N s/m, 600 Hz, table, no weight
  s.truth_model = BuildMsmModel(s.mesh, params, {}, {press});
  s.truth = MakeRestState(s.truth_model);
  MsmScratch scratch(s.truth_model);
  FrameSpec ramp;
  ramp.profile = ManipulationProfile::kRamp;
  const Eigen::Matrix3Xd step = Eigen::Vector3d(0, 0, -0.001);
  for (int f = 0; f < 10; ++f) EXPECT_TRUE(testing::AdvanceFrameByStepMsm(s.truth_model, s.truth, step, ramp, scratch));
  EXPECT_GE(testing::SettleByStepMsm(s.truth_model, s.truth, 2e-4, 30000, scratch), 0);  // ~0.01 mm per frame

  s.coarse_model = BuildMsmModel(s.mesh, params, {}, {});
  s.coarse = MakeRestState(s.coarse_model);
  Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
  offset.translate(Eigen::Vector3d(0.004, 0.003, 0.0015) + Eigen::Vector3d(-0.1, 0, 0));
  offset.rotate(Eigen::AngleAxisd(-2 * kDeg, Eigen::Vector3d::UnitY()));
  offset.translate(Eigen::Vector3d(0.1, 0, 0));
  s.coarse.x = offset * s.coarse.x;
  // an oblique camera 0.5 m above the table, looking at the ball from -y
  s.camera = LookAt(Eigen::Vector3d(0.0, -0.2, 0.45), Eigen::Vector3d(0, 0, 0.02), Eigen::Vector3d::UnitZ());
  return s;
}

// Built once for the tests below (meshing and settling the truth take most of the time).
const Scene& SharedScene() {
  static const Scene scene = MakeScene();
  return scene;
}

// The scene's cloud with depth noise: sigma 1.5 mm along each viewing ray (the D435 at
// ~0.5 m), from std::mt19937(seed).
Eigen::Matrix3Xd NoisyCloud(const Scene& s, unsigned seed) {
  Eigen::Matrix3Xd cloud = RayCast(s.mesh, s.truth.x, s.camera, s.K, 2);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.0015);
  const Eigen::Vector3d eye = s.camera.translation();
  for (Eigen::Index j = 0; j < cloud.cols(); ++j) cloud.col(j) += noise(rng) * (cloud.col(j) - eye).normalized();
  return cloud;
}

// The same size and the same bytes.
template <class A, class B>
bool SameBits(const A& a, const B& b) {
  return a.size() == b.size() && 0 == std::memcmp(a.data(), b.data(), sizeof(*a.data()) * a.size());
}

// One 1/30 s frame of the coarse model under the correction, the tool still: f_c =
// K_c (p_hat - x_s) from the frame's targets, held over the 20 substeps (CorrectionForces +
// AdvanceFrame, as core/loop does), K_c = 0.3 diag(30, 10, 30) N/m (scenarios/paper/base.json).
// Not copyable: the frame spec points at its own force.
class CorrectedFrame {
 public:
  CorrectedFrame(const MsmModel& model, ManipulationProfile profile) : scratch_(model) {
    frame_.substeps = 20;
    frame_.profile = profile;
    frame_.constraint_force = &fc_;
  }
  CorrectedFrame(const CorrectedFrame&) = delete;
  CorrectedFrame& operator=(const CorrectedFrame&) = delete;
  // false if the frame faults (state.fault says why)
  bool Advance(const MsmModel& model, MsmState& state, const CorrectionTargets& t) {
    Observation obs;
    obs.valid = true;
    obs.observed_nodes = t.nodes;
    obs.targets = t.targets;
    CorrectionForces(model, state, obs, gain_, fc_);
    return testing::AdvanceFrameByStepMsm(model, state, Eigen::Matrix3Xd(3, 0), frame_, scratch_);
  }

 private:
  const Eigen::Vector3d gain_ = 0.3 * Eigen::Vector3d(30, 10, 30);
  Eigen::Matrix3Xd fc_;
  FrameSpec frame_;
  MsmScratch scratch_;
};

// Runs the coarse model under the correction: each 1/30 s frame, targets from the
// truth's ray-cast cloud and one CorrectedFrame. Returns the RMS distance of the coarse model's visible
// nodes to the truth surface the camera sees, every 5 frames (index 0 = before correction).
std::vector<double> RunCorrection(Scene& s, const Eigen::Matrix3Xd& cloud, int frames) {
  std::set<int> seen;
  RayCast(s.mesh, s.truth.x, s.camera, s.K, 1, &seen);
  CorrectionParams params;
  CorrectionWorkspace ws;
  CorrectedFrame corrected(s.coarse_model, ManipulationProfile::kStep);
  std::vector<double> rms;
  for (int f = 0; f <= frames; ++f) {
    if (f % 5 == 0) {
      const auto visible = VisibleSurfaceNodes(s.mesh, s.coarse.x, s.camera, s.K, params.depth_tolerance,
                                               params.downsample, params.min_facing_cos);
      rms.push_back(RmsToSurface(s.coarse.x, visible, s.mesh, s.truth.x, seen));
    }
    if (f == frames) break;
    const CorrectionTargets c = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, params, ws);
    EXPECT_TRUE(c.ok) << "frame " << f << ": " << c.reason;
    EXPECT_TRUE(corrected.Advance(s.coarse_model, s.coarse, c)) << s.coarse.fault.Describe();
  }
  return rms;
}

void ExpectConverges(const std::vector<double>& rms, const char* what) {
  EXPECT_GT(rms.front(), 0.004) << what << ": the test must start far from the truth";
  EXPECT_LT(rms.back(), 0.002) << what;
  // decreasing, up to 0.2 mm wiggles, over every 10 frames
  for (size_t k = 2; k < rms.size(); k += 2) EXPECT_LT(rms[k], rms[k - 2] + 2e-4) << what << ", frame " << 5 * k;
  for (size_t k = 0; k < rms.size(); k += 3) std::printf("%s frame %3zu: RMS %.3f mm\n", what, 5 * k, rms[k] * 1e3);
}

TEST(Correction, BringsAnOffsetModelWithin2MmOfThePressedTruthSurface) {
  Scene s = SharedScene();
  const Eigen::Matrix3Xd cloud = RayCast(s.mesh, s.truth.x, s.camera, s.K, 2);
  ASSERT_GT(cloud.cols(), 3000);
  ExpectConverges(RunCorrection(s, cloud, 150), "noise-free");
}

// Same with depth noise: sigma 1.5 mm along the viewing ray (the D435 at ~0.5 m), seeded.
TEST(Correction, BringsTheModelWithin2MmWithDepthNoise) {
  Scene s = SharedScene();
  const Eigen::Matrix3Xd cloud = NoisyCloud(s, 11);
  ExpectConverges(RunCorrection(s, cloud, 150), "noisy");
}

// The nearest-neighbour queries on two threads (CorrectionParams::threads = 2) give
// the one-thread result bit for bit, frame after frame of a correction run: nodes,
// targets, the ICP's T, iterations and residuals.
TEST(Correction, SameBitsOnOneOrTwoThreads) {
  Scene one = SharedScene(), two = SharedScene();
  const Eigen::Matrix3Xd cloud = NoisyCloud(one, 5);
  CorrectionParams p1, p2;
  p2.threads = 2;
  CorrectionWorkspace w1, w2;
  CorrectedFrame corrected(one.coarse_model, ManipulationProfile::kRamp);
  for (int f = 0; f < 8; ++f) {
    const CorrectionTargets a = ComputeCorrectionTargets(one.mesh, one.coarse.x, cloud, one.camera, one.K, p1, w1);
    const CorrectionTargets b = ComputeCorrectionTargets(two.mesh, two.coarse.x, cloud, two.camera, two.K, p2, w2);
    ASSERT_TRUE(a.ok) << a.reason;
    ASSERT_TRUE(b.ok) << b.reason;
    ASSERT_GE(a.num_visible, 256u) << "the model -> cloud queries must be split too";
    EXPECT_EQ(a.nodes, b.nodes) << "frame " << f;
    EXPECT_TRUE(SameBits(a.targets, b.targets)) << "frame " << f;
    EXPECT_TRUE(SameBits(a.icp.matrix(), b.icp.matrix())) << "frame " << f;
    EXPECT_EQ(a.icp_iterations, b.icp_iterations);
    EXPECT_EQ(a.icp_rms, b.icp_rms);
    EXPECT_EQ(a.rms_model_to_cloud, b.rms_model_to_cloud);
    ASSERT_TRUE(corrected.Advance(one.coarse_model, one.coarse, a));
    two.coarse = one.coarse;
  }
}

// The cloud-tree queries answered from each node's last query (CorrectionParams::
// reuse_nearest, PointTree::NearestReusing) against a tree search for every query (false,
// the reference), frame after frame of a correction run on the noisy cloud, on one and two
// threads: the same bits, and most queries after the first of each node answered without
// a search (so the reuse is exercised: measured ~0.6 of all the frame's cloud-tree queries).
// The same with the correction's own kd-tree search and build (CorrectionParams::
// own_kd_search, own_kd_build) on and off: the reference runs nanoflann's build and
// knnSearch without reuse; `own` the own build and search without reuse, `own_search` the
// own search on nanoflann's tree with reuse, so each fast path is held to the reference
// alone and together.
TEST(Correction, ReusedNearestPointsGiveTheSearchesBits) {
  Scene ref = SharedScene(), one = SharedScene(), two = SharedScene();
  const Eigen::Matrix3Xd cloud = NoisyCloud(ref, 7);
  CorrectionParams pr, p1, p2, own, own_search;
  pr.reuse_nearest = false;
  pr.own_kd_search = false;
  own.reuse_nearest = false;
  own_search.own_kd_build = false;
  p2.threads = 2;
  CorrectionWorkspace wr, w1, w2, wo, ws_own_search;
  CorrectedFrame corrected(ref.coarse_model, ManipulationProfile::kStep);
  int64_t reused = 0, queries = 0;
  for (int f = 0; f < 12; ++f) {
    const CorrectionTargets r = ComputeCorrectionTargets(ref.mesh, ref.coarse.x, cloud, ref.camera, ref.K, pr, wr);
    ASSERT_TRUE(r.ok) << r.reason;
    EXPECT_EQ(r.nearest_reused, 0);
    for (const auto& [params, ws] : {std::pair{&p1, &w1}, std::pair{&p2, &w2}, std::pair{&own, &wo},
                                     std::pair{&own_search, &ws_own_search}}) {
      const CorrectionTargets a = ComputeCorrectionTargets(ref.mesh, ref.coarse.x, cloud, ref.camera, ref.K, *params, *ws);
      ASSERT_TRUE(a.ok) << a.reason;
      EXPECT_EQ(a.nodes, r.nodes) << "frame " << f << ", threads " << params->threads;
      EXPECT_TRUE(SameBits(a.targets, r.targets)) << "frame " << f << ", threads " << params->threads;
      EXPECT_TRUE(SameBits(a.icp.matrix(), r.icp.matrix())) << "frame " << f << ", threads " << params->threads;
      EXPECT_EQ(a.icp_iterations, r.icp_iterations);
      EXPECT_EQ(a.icp_warm, r.icp_warm);
      EXPECT_EQ(a.icp_rms, r.icp_rms);
      EXPECT_EQ(a.rms_model_to_cloud, r.rms_model_to_cloud);
      if (params == &p1) {
        reused += a.nearest_reused;
        // the RMS query, one per ICP iteration, the model -> cloud matches
        queries += static_cast<int64_t>(a.num_visible) * (a.icp_iterations + 2);
      }
    }
    ASSERT_TRUE(corrected.Advance(ref.coarse_model, ref.coarse, r));
  }
  std::printf("reused %lld of %lld cloud-tree queries\n", static_cast<long long>(reused), static_cast<long long>(queries));
  EXPECT_GT(reused, queries / 2);
}

// Exact ties: a box whose top nodes (every 2^-6 m) sit at the centres of a cloud grid
// (every 2^-8 m, offset by half a step, 2^-9 m above the top): every top node has four
// nearest cloud points at exactly the same distance, where only the tree's traversal
// order decides. Reused queries must leave that choice to the search: the same bits as
// searching every time, on the frame and on the next (warm-started) one.
TEST(ComputeCorrectionTargets, ReusedNearestPointsKeepTheSearchesTies) {
  const double h = std::ldexp(1.0, -6), step = std::ldexp(1.0, -8);
  const TetMesh box = CubeSolid(6, 4, 2, h, Eigen::Vector3d(-3 * h, -2 * h, 0), [](int, int, int) { return true; });
  const CameraIntrinsics K;
  const Eigen::Isometry3d cam = TopDownCamera(0.5);
  std::vector<Eigen::Vector3d> pts;
  for (int j = -8 * 4; j < 8 * 4; ++j)
    for (int i = -12 * 4; i < 12 * 4; ++i) pts.emplace_back((i + 0.5) * step, (j + 0.5) * step, 2 * h + step / 2);
  Eigen::Matrix3Xd cloud(3, static_cast<Eigen::Index>(pts.size()));
  for (size_t k = 0; k < pts.size(); ++k) cloud.col(static_cast<Eigen::Index>(k)) = pts[k];
  // the tie is exact: the four distances of a top node are the same double
  const Eigen::Vector3d node(h, h, 2 * h);
  const double d = (node - Eigen::Vector3d(h - step / 2, h - step / 2, 2 * h + step / 2)).squaredNorm();
  ASSERT_EQ(d, (node - Eigen::Vector3d(h + step / 2, h + step / 2, 2 * h + step / 2)).squaredNorm());
  CorrectionParams reference, own, own_search;
  reference.reuse_nearest = false;
  reference.own_kd_search = false;  // nanoflann's build and knnSearch
  own.reuse_nearest = false;        // the own build and search alone
  own_search.reuse_nearest = false;
  own_search.own_kd_build = false;  // the own search on nanoflann's tree
  CorrectionWorkspace wr, wa, wo, ws_own_search;
  for (int f = 0; f < 2; ++f) {
    const CorrectionTargets r = ComputeCorrectionTargets(box, box.nodes, cloud, cam, K, reference, wr);
    for (const auto& [params, ws] :
         {std::pair{CorrectionParams{}, &wa}, std::pair{own, &wo}, std::pair{own_search, &ws_own_search}}) {
      const CorrectionTargets a = ComputeCorrectionTargets(box, box.nodes, cloud, cam, K, params, *ws);
      ASSERT_TRUE(r.ok && a.ok) << r.reason << " / " << a.reason;
      EXPECT_EQ(a.num_visible, 35u);
      EXPECT_EQ(a.nodes, r.nodes) << "frame " << f;
      EXPECT_EQ(a.targets, r.targets) << "frame " << f;
      EXPECT_TRUE(a.icp.matrix() == r.icp.matrix()) << "frame " << f;
      EXPECT_EQ(a.rms_model_to_cloud, r.rms_model_to_cloud);
    }
  }
}

// The correction's own kd-tree search and build (detail::KnnForTesting with own_search,
// and own_build) against nanoflann's buildIndex and knnSearch, 1 and 2 nearest: the own
// build's tree is nanoflann's (the same index order, nodes, splits and root box, number
// for number), and on either tree the own search gives per query the same count, indices
// and squared distances bit for bit as nanoflann's knnSearch, on random points and on a
// grid with duplicated points queried at its cell centres, edge midpoints and points
// (exact ties at many distances and on the splitting planes, where only the traversal
// order and the result set's strict comparisons decide), and from outside the points'
// bounding box.
TEST(ComputeCorrectionTargets, OwnKdSearchGivesNanoflannsAnswers) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  const double step = std::ldexp(1.0, -7);
  std::vector<Eigen::Vector3d> pts, qs;
  for (int i = 0; i < 3000; ++i) pts.emplace_back(u(rng), u(rng), 0.3 * u(rng));
  for (int k = 0; k < 9; ++k)
    for (int j = 0; j < 9; ++j)
      for (int i = 0; i < 12; ++i) {
        const Eigen::Vector3d g(i * step, j * step, 0.2 + k * step);
        pts.push_back(g);
        if ((i + j + k) % 7 == 0) pts.push_back(g);  // duplicates: distance ties at 0
        qs.push_back(g);
        qs.push_back(g + Eigen::Vector3d(step / 2, step / 2, step / 2));
        qs.push_back(g + Eigen::Vector3d(step / 2, 0, 0));
      }
  for (int i = 0; i < 2000; ++i) qs.emplace_back(u(rng), u(rng), 0.3 * u(rng));
  for (int i = 0; i < 200; ++i) qs.emplace_back(3 * u(rng), 3 * u(rng), 3 * u(rng));  // mostly outside
  Eigen::Matrix3Xd points(3, static_cast<Eigen::Index>(pts.size())), queries(3, static_cast<Eigen::Index>(qs.size()));
  for (size_t k = 0; k < pts.size(); ++k) points.col(static_cast<Eigen::Index>(k)) = pts[k];
  for (size_t k = 0; k < qs.size(); ++k) queries.col(static_cast<Eigen::Index>(k)) = qs[k];
  for (int k : {1, 2}) {
    std::vector<uint32_t> ia, ib, ic;
    std::vector<double> da, db, dc, tree_a, tree_c;
    std::vector<size_t> fa, fb, fc;
    detail::KnnForTesting(points, queries, k, false, false, ia, da, fa, &tree_a);  // nanoflann's
    detail::KnnForTesting(points, queries, k, true, false, ib, db, fb);  // the own search on nanoflann's tree
    detail::KnnForTesting(points, queries, k, true, true, ic, dc, fc, &tree_c);  // the own build and search
    ASSERT_GT(tree_a.size(), pts.size() + 100);
    EXPECT_TRUE(SameBits(tree_c, tree_a)) << "the own build's tree is nanoflann's";
    int ties = 0;
    for (size_t q = 0; q < qs.size(); ++q) {
      ASSERT_EQ(fa[q], static_cast<size_t>(k)) << q;
      ASSERT_EQ(fb[q], fa[q]) << "query " << q << ", k " << k;
      ASSERT_EQ(fc[q], fa[q]) << "query " << q << ", k " << k;
      for (int j = 0; j < k; ++j) {
        EXPECT_EQ(ib[k * q + j], ia[k * q + j]) << "query " << q << ", k " << k << ", " << j;
        EXPECT_EQ(ic[k * q + j], ia[k * q + j]) << "query " << q << ", k " << k << ", " << j;
        EXPECT_TRUE(SameBits(std::vector<double>{db[k * q + j]}, std::vector<double>{da[k * q + j]})) << q;
        EXPECT_TRUE(SameBits(std::vector<double>{dc[k * q + j]}, std::vector<double>{da[k * q + j]})) << q;
      }
      // how many of the answers had another point at exactly their distance
      const Eigen::Vector3d qv = queries.col(static_cast<Eigen::Index>(q));
      if (q < 3 * 9 * 9 * 12) {
        int at = 0;
        for (Eigen::Index c = 0; c < points.cols(); ++c) {
          double dd = 0;
          for (int d = 0; d < 3; ++d) dd += (qv[d] - points(d, c)) * (qv[d] - points(d, c));
          at += dd == da[k * q];
        }
        ties += at > 1;
      }
    }
    EXPECT_GT(ties, 500) << "k " << k << ": the grid's queries must exercise exact ties";
  }
  // an empty tree finds nothing either way
  for (bool own_build : {false, true}) {
    std::vector<uint32_t> ie;
    std::vector<double> de;
    std::vector<size_t> fe;
    detail::KnnForTesting(Eigen::Matrix3Xd(3, 0), queries.leftCols(3), 2, true, own_build, ie, de, fe);
    EXPECT_EQ(fe, std::vector<size_t>(3, 0));
  }
}

// The own build (CorrectionParams::own_kd_build) on the point sets where nanoflann's
// split rules take their other branches: all points equal (planeSplit's empty sides, the
// split at count / 2), points on a line and on a plane (spans of zero: the (1 - EPS)
// span test, the cut dimension's min and max reused), a grid (cut values on points, equal
// spans in two and three dimensions), a depth-like cloud (a plane with few depth
// levels), and 1, 10, 11 and 21 points (a leaf root, the leaf size's edges): the tree's
// numbers (index order, nodes, root box) and the 2-nearest answers as nanoflann's.
TEST(ComputeCorrectionTargets, OwnKdBuildGivesNanoflannsTree) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  std::vector<std::pair<std::string, Eigen::Matrix3Xd>> sets;
  auto add = [&](const std::string& name, const std::vector<Eigen::Vector3d>& v) {
    Eigen::Matrix3Xd m(3, static_cast<Eigen::Index>(v.size()));
    for (size_t k = 0; k < v.size(); ++k) m.col(static_cast<Eigen::Index>(k)) = v[k];
    sets.emplace_back(name, m);
  };
  std::vector<Eigen::Vector3d> v;
  v.assign(200, Eigen::Vector3d(0.01, -0.02, 0.3));
  add("all equal", v);
  v.clear();
  for (int i = 0; i < 500; ++i) v.emplace_back(0.001 * (i % 37), 0.002, 0.3);
  add("a line with repeats", v);
  v.clear();
  for (int i = 0; i < 800; ++i) v.emplace_back(u(rng), u(rng), 0.3);
  add("a plane", v);
  v.clear();
  for (int k = 0; k < 8; ++k)
    for (int j = 0; j < 8; ++j)
      for (int i = 0; i < 8; ++i) v.emplace_back(i * 0.001, j * 0.001, k * 0.001);
  add("a cubic grid", v);
  v.clear();
  for (int i = 0; i < 1500; ++i) v.emplace_back(u(rng), u(rng), 0.3 + 0.001 * std::floor(10 * (u(rng) + 0.05)));
  add("depth levels", v);
  for (int n : {1, 10, 11, 21}) {
    v.clear();
    for (int i = 0; i < n; ++i) v.emplace_back(u(rng), u(rng), u(rng));
    add(std::to_string(n) + " points", v);
  }
  Eigen::Matrix3Xd queries(3, 300);
  for (Eigen::Index q = 0; q < queries.cols(); ++q) queries.col(q) = Eigen::Vector3d(u(rng), u(rng), 0.3 + u(rng));
  for (const auto& [name, points] : sets) {
    std::vector<uint32_t> ia, ic;
    std::vector<double> da, dc, tree_a, tree_c;
    std::vector<size_t> fa, fc;
    detail::KnnForTesting(points, queries, 2, false, false, ia, da, fa, &tree_a);
    detail::KnnForTesting(points, queries, 2, true, true, ic, dc, fc, &tree_c);
    ASSERT_GE(tree_a.size(), static_cast<size_t>(points.cols()) + 3 + 6) << name;
    EXPECT_TRUE(SameBits(tree_c, tree_a)) << name << ": the own build's tree is nanoflann's";
    EXPECT_EQ(fc, fa) << name;
    for (size_t q = 0; q < fa.size(); ++q)
      for (size_t j = 0; j < fa[q]; ++j) {
        EXPECT_EQ(ic[2 * q + j], ia[2 * q + j]) << name << ", query " << q;
        EXPECT_TRUE(SameBits(std::vector<double>{dc[2 * q + j]}, std::vector<double>{da[2 * q + j]})) << name;
      }
  }
}

// ICP warm-started from the last frame's T (CorrectionParams::warm_start, at most 5
// iterations, early stop at 1e-5) against ICP from the identity with up to 30 iterations
// (warm_start = false, the reference), frame after frame of a correction run on the
// noisy cloud: the two T move the visible surface within 1.5 mm of each other (ICP's own
// accuracy here is ~1 mm, see RigidIcp; measured: up to 1.05 mm on the frame after the
// first correction, < 0.5 mm later), and the targets of the nodes both keep are within
// 1.5 mm RMS (measured: up to 0.93 mm; T only chooses the correspondences, the targets
// are cloud points 1.5 mm noisy).
TEST(Correction, WarmStartedIcpAgreesWithIcpFromScratch) {
  Scene s = SharedScene();
  const Eigen::Matrix3Xd cloud = NoisyCloud(s, 5);
  CorrectionParams warm, scratch;
  scratch.warm_start = false;
  CorrectionWorkspace ws_warm, ws_scratch;
  CorrectedFrame corrected(s.coarse_model, ManipulationProfile::kStep);
  int warm_frames = 0;
  double worst_t = 0, worst_rms = 0;
  for (int f = 0; f < 30; ++f) {
    const CorrectionTargets a = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, warm, ws_warm);
    const CorrectionTargets b = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, scratch, ws_scratch);
    ASSERT_TRUE(a.ok && b.ok) << a.reason << " / " << b.reason;
    EXPECT_FALSE(b.icp_warm);
    warm_frames += a.icp_warm;
    EXPECT_LE(a.icp_iterations, a.icp_warm ? warm.warm_max_iterations : warm.icp.max_iterations);
    double worst = 0;  // how far apart the two T put a visible node
    for (int32_t i : a.nodes) worst = std::max(worst, (a.icp * s.coarse.x.col(i) - b.icp * s.coarse.x.col(i)).norm());
    EXPECT_LT(worst, 1.5e-3) << "frame " << f;
    worst_t = std::max(worst_t, worst);
    double sum2 = 0;
    int common = 0;
    for (size_t k = 0, l = 0; k < a.nodes.size() && l < b.nodes.size();) {
      if (a.nodes[k] < b.nodes[l]) { ++k; continue; }
      if (b.nodes[l] < a.nodes[k]) { ++l; continue; }
      sum2 += (a.targets.col(k) - b.targets.col(l)).squaredNorm();
      ++common, ++k, ++l;
    }
    EXPECT_GT(common, 0.95 * b.nodes.size()) << "frame " << f;
    EXPECT_LT(std::sqrt(sum2 / common), 1.5e-3) << "frame " << f;
    worst_rms = std::max(worst_rms, std::sqrt(sum2 / common));
    ASSERT_TRUE(corrected.Advance(s.coarse_model, s.coarse, a));
  }
  EXPECT_EQ(warm_frames, 29) << "every frame after the first continues the track";
  std::printf("warm vs scratch: T within %.3f mm, targets %.3f mm RMS\n", 1e3 * worst_t, 1e3 * worst_rms);
}

// A frame whose ICP is refused (the cloud 8 cm away: the alignment would move the surface
// more than max_icp_translation) forgets the track; the next good frame starts from
// icp.initial again and gives exactly what a fresh workspace gives.
TEST(Correction, LostIcpTrackRecoversFromScratch) {
  const Scene& s = SharedScene();
  const Eigen::Matrix3Xd cloud = RayCast(s.mesh, s.truth.x, s.camera, s.K, 2);
  const Eigen::Matrix3Xd far = cloud.colwise() + Eigen::Vector3d(0.08, 0, 0);
  CorrectionParams p;
  p.icp.max_correspondence_distance = 0.2;  // so that ICP does align onto the far cloud
  CorrectionWorkspace ws;
  ASSERT_TRUE(ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, ws).ok);
  ASSERT_TRUE(ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, ws).icp_warm);
  const CorrectionTargets lost = ComputeCorrectionTargets(s.mesh, s.coarse.x, far, s.camera, s.K, p, ws);
  EXPECT_FALSE(lost.ok);
  EXPECT_THAT(lost.reason, HasSubstr("ICP moves the visible surface by"));
  const CorrectionTargets back = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, ws);
  CorrectionWorkspace fresh;
  const CorrectionTargets reference = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, fresh);
  ASSERT_TRUE(back.ok) << back.reason;
  EXPECT_FALSE(back.icp_warm);
  EXPECT_EQ(back.nodes, reference.nodes);
  EXPECT_EQ(back.targets, reference.targets);
  EXPECT_TRUE(back.icp.matrix() == reference.icp.matrix());
}

// The warm start refused within a frame and the frame redone from icp.initial: a first
// frame aligned 250 mm away (the cloud moved there, icp.initial placing ICP on it, the
// motion limit raised for that frame) leaves that T as the track; on the next frame the
// cloud is back on the model, the warm start from 250 mm away finds no pair within
// max_correspondence_distance (0 iterations), and the frame must give exactly the bits
// of a fresh workspace (ICP from the identity). Then the same with a warm start that
// finds pairs (correspondences up to 0.5 m) but ends beyond max_icp_translation: refused
// by the motion check, redone from the identity, the same bits again.
TEST(Correction, RefusedWarmStartRedoesTheFrameFromIcpInitial) {
  const Scene& s = SharedScene();
  const Eigen::Matrix3Xd cloud = RayCast(s.mesh, s.truth.x, s.camera, s.K, 2);
  const Eigen::Vector3d shift(0.25, 0, 0);
  const Eigen::Matrix3Xd far = cloud.colwise() + shift;
  for (const double max_pair : {0.02, 0.5}) {
    CorrectionParams away;
    away.icp.initial = Eigen::Translation3d(shift) * Eigen::Isometry3d::Identity();
    away.max_icp_translation = 0.3;
    CorrectionParams p;
    p.icp.max_correspondence_distance = max_pair;
    CorrectionWorkspace ws;
    const CorrectionTargets first = ComputeCorrectionTargets(s.mesh, s.coarse.x, far, s.camera, s.K, away, ws);
    ASSERT_TRUE(first.ok) << first.reason;
    ASSERT_GT(first.icp.translation().x(), 0.24) << "the track must be left 250 mm away";
    // the warm start alone, from that track: refused
    IcpParams warm = p.icp;
    warm.initial = first.icp;
    warm.max_iterations = p.warm_max_iterations;
    warm.translation_tolerance = warm.rotation_tolerance = p.warm_tolerance;
    std::vector<int32_t> visible = VisibleSurfaceNodes(s.mesh, s.coarse.x, s.camera, s.K, p.depth_tolerance, p.downsample,
                                                       p.min_facing_cos);
    Eigen::Matrix3Xd source(3, static_cast<Eigen::Index>(visible.size()));
    for (size_t k = 0; k < visible.size(); ++k) source.col(static_cast<Eigen::Index>(k)) = s.coarse.x.col(visible[k]);
    const IcpResult alone = RigidIcp(source, cloud, warm);
    const Eigen::Vector3d centroid = source.rowwise().mean();
    const bool refused = alone.iterations == 0 || (alone.T * centroid - centroid).norm() > p.max_icp_translation;
    ASSERT_TRUE(refused) << "max pair " << max_pair << ": the warm start moved " << alone.iterations << " iterations to "
                         << 1e3 * (alone.T * centroid - centroid).norm() << " mm";
    if (max_pair < 0.1) {
      EXPECT_EQ(alone.iterations, 0);
    } else {
      EXPECT_GT(alone.iterations, 0);
    }
    const CorrectionTargets redone = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, ws);
    CorrectionWorkspace fresh;
    const CorrectionTargets reference = ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, fresh);
    ASSERT_TRUE(reference.ok) << reference.reason;
    ASSERT_TRUE(redone.ok) << "max pair " << max_pair << ": " << redone.reason;
    EXPECT_FALSE(redone.icp_warm);
    EXPECT_EQ(redone.icp_iterations, reference.icp_iterations);
    EXPECT_EQ(redone.icp_rms, reference.icp_rms);
    EXPECT_EQ(redone.nodes, reference.nodes);
    EXPECT_EQ(redone.targets, reference.targets);
    EXPECT_TRUE(redone.icp.matrix() == reference.icp.matrix());
    // and the track now continues from the redone frame
    EXPECT_TRUE(ComputeCorrectionTargets(s.mesh, s.coarse.x, cloud, s.camera, s.K, p, ws).icp_warm);
  }
}

}  // namespace
}  // namespace softservo

// SimWorld's virtual robot: the workspace floor (ToolLimits::min_tip_z) keeps the tool
// tip from passing through the table, whatever the controller commands.
#include "sim/world.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/model/propagation.h"
#include "tests/sim/box_mesh.h"

namespace softservo::sim {
namespace {

struct Rig {
  TetMesh mesh = testing::MakeBoxMesh(0.04, 0.04, 0.04, 4, 4, 4);
  MsmModel model;
  int tip = -1;
  explicit Rig() {
    MsmParams p;
    p.node_mass = 0.005;
    p.damping = -1;  // 2 sqrt(m k_max)
    p.dt = 1.0 / 600.0;
    // top centre node (0, 0, 0.04)
    tip = NearestBoundaryNode(mesh, mesh.nodes, Eigen::Vector3d(0, 0, 0.04));
    model = BuildMsmModel(mesh, p, NodesBelow(mesh.nodes, 0, -0.035), {tip});
  }
  SimWorld World(double min_tip_z) const {
    ToolLimits limits;
    limits.v_max = 0.05;
    limits.a_max = 1.0;  // a_max dt = 33 mm/s per frame
    limits.min_tip_z = min_tip_z;
    EmbeddedPoint feature;
    feature.nodes = {tip, tip, tip};
    return SimWorld(model, MakeRestState(model), feature, {}, limits, {}, 1);
  }
};

TEST(SimWorldFloor, TipStopsAtTheFloorAndMovesSidewaysOnIt) {
  const Rig rig;
  SimWorld world = rig.World(0.01);
  const double dt = 1.0 / 30;
  EXPECT_FALSE(world.Sense().tool_at_floor);
  for (int b = 0; b < 60; ++b) {  // 2 s straight down at 50 mm/s: 100 mm asked for, 30 mm possible
    const Eigen::Vector3d delta = world.Act(Eigen::Vector3d(0, 0, -0.05), dt);
    const double z = world.truth_state().x(2, rig.tip);
    EXPECT_GE(z, 0.01 - 1e-12) << "frame " << b;
    EXPECT_LE(delta.z(), 0.0);
  }
  EXPECT_NEAR(world.truth_state().x(2, rig.tip), 0.01, 1e-12);
  EXPECT_TRUE(world.Sense().tool_at_floor);
  // on the floor: a downward command does not move the tip down; the sideways part moves
  // it with the whole acceleration budget (a_max dt = 33 mm/s: the full 30 mm/s at once;
  // 20 mm/s if the blocked 40 mm/s down shared the budget)
  const Eigen::Vector3d before = world.truth_state().x.col(rig.tip);
  const Eigen::Vector3d delta = world.Act(Eigen::Vector3d(0.03, 0, -0.04), dt);
  EXPECT_EQ(delta.z(), 0.0);
  EXPECT_NEAR(delta.x(), 0.03 * dt, 1e-15);
  EXPECT_NEAR(world.truth_state().x(0, rig.tip) - before.x(), delta.x(), 1e-12);
  EXPECT_NEAR(world.truth_state().x(2, rig.tip), 0.01, 1e-12);
  EXPECT_TRUE(world.Sense().tool_at_floor);
  // and it lifts off freely
  EXPECT_GT(world.Act(Eigen::Vector3d(0, 0, 0.05), dt).z(), 0.0);
  EXPECT_FALSE(world.Sense().tool_at_floor);
}

TEST(SimWorldFloor, WithoutAFloorTheTipGoesWhereverItIsSent) {
  const Rig rig;
  SimWorld world = rig.World(-std::numeric_limits<double>::infinity());
  for (int b = 0; b < 60; ++b) world.Act(Eigen::Vector3d(0, 0, -0.05), 1.0 / 30);
  // the whole 2 s at 50 mm/s less the acceleration ramp (1 m/s^2: 50 ms to full speed)
  EXPECT_LT(world.truth_state().x(2, rig.tip), 0.04 - 0.095);
}

TEST(SimWorldFloor, ATipBelowTheFloorIsNotPushedUp) {
  const Rig rig;
  SimWorld world = rig.World(0.06);  // the floor above the tip's start (0.04)
  const Eigen::Vector3d d = world.Act(Eigen::Vector3d(0.01, 0, -0.05), 1.0 / 30);
  EXPECT_EQ(d.z(), 0.0);
  EXPECT_NEAR(world.truth_state().x(2, rig.tip), 0.04, 1e-12);
  EXPECT_GT(d.x(), 0.0);
}

// ---- EmbedOnSurface and the oracle's correspondence map, against the box's geometry ---

// Outside a box the closest point of its surface is the point clamped into the box.
TEST(EmbedOnSurface, IsTheClosestPointOfTheSurfaceAboveMinZ) {
  const TetMesh mesh = testing::MakeBoxMesh(0.04, 0.03, 0.02, 4, 3, 2);
  const Eigen::Vector3d lo(-0.04, -0.03, 0), hi(0.04, 0.03, 0.02);
  int checked = 0;
  for (int k = 0; k < 200; ++k) {  // points around the box, deterministic
    const Eigen::Vector3d p(0.07 * std::sin(1.7 * k), 0.05 * std::cos(2.3 * k), 0.01 + 0.03 * std::sin(0.9 * k + 1));
    const Eigen::Vector3d inside = p.cwiseMax(lo).cwiseMin(hi);
    // inside the box the surface's closest point is not a clamp; below min_z the bottom
    // face it would clamp onto is excluded (checked on its own below)
    if (inside == p || p.z() < 1e-3) continue;
    const EmbeddedPoint e = EmbedOnSurface(mesh, mesh.nodes, p, 1e-3);
    EXPECT_NEAR(e.weights.sum(), 1.0, 1e-12) << k;
    EXPECT_GE(e.weights.minCoeff(), -1e-12) << k;
    EXPECT_LT((e.Position(mesh.nodes) - inside).norm(), 1e-12) << k << ": " << p.transpose();
    ++checked;
  }
  EXPECT_GT(checked, 50);
  // min_z: below the box the bottom face (z = 0) is excluded, the nearest side is found
  const EmbeddedPoint under = EmbedOnSurface(mesh, mesh.nodes, Eigen::Vector3d(0.035, 0, -0.01), 1e-3);
  EXPECT_LT((under.Position(mesh.nodes) - Eigen::Vector3d(0.04, 0, 0)).norm(), 1e-12);
}

// Coarse and truth meshes of one box: every coarse boundary node above min_z maps onto
// the truth's surface at its own position; the nodes on the table are left out.
TEST(OracleMap, MapsEveryCoarseSurfaceNodeAboveMinZOntoTheTruthSurface) {
  const TetMesh coarse = testing::MakeBoxMesh(0.04, 0.03, 0.02, 4, 3, 2);
  const TetMesh truth = testing::MakeBoxMesh(0.04, 0.03, 0.02, 8, 6, 5);
  const OracleMap map = BuildOracleMap(coarse, truth, truth.nodes, 1e-3);
  int above = 0;
  for (int i : coarse.boundary_nodes) above += coarse.nodes(2, i) >= 1e-3;
  ASSERT_EQ(static_cast<int>(map.coarse_nodes.size()), above);
  ASSERT_EQ(map.truth_points.size(), map.coarse_nodes.size());
  for (size_t k = 0; k < map.coarse_nodes.size(); ++k) {
    const int i = map.coarse_nodes[k];
    EXPECT_GE(coarse.nodes(2, i), 1e-3);
    EXPECT_LT((map.truth_points[k].Position(truth.nodes) - coarse.nodes.col(i)).norm(), 1e-12) << "node " << i;
  }
  // moved truth: the target moves with the truth's material point
  const Eigen::Matrix3Xd shifted = truth.nodes.colwise() + Eigen::Vector3d(0.001, -0.002, 0.003);
  EXPECT_LT((map.truth_points[0].Position(shifted) - coarse.nodes.col(map.coarse_nodes[0]) -
             Eigen::Vector3d(0.001, -0.002, 0.003)).norm(), 1e-12);
}

// ---- SimWorld::ToolForce (the max |F| of Table I) against the balance of the body --

// At rest the forces on the object balance: the tool's (at the tip), the supports' (on
// the fixed nodes: minus the springs' pull on them), the table's and gravity. So, from
// the free nodes' equilibrium and the pairwise cancellation of (2), the tool pushes
//   F_tool = sum_fixed f_s,i - sum_free (w_i + f_table,i)
// with f_s,i of (2) written out here from the positions (not core's kernel). ToolForce is
// tared at the world's start (its own rest); the test tares the same way.
Eigen::Vector3d ToolForceFromBalance(const MsmModel& m, const Eigen::Matrix3Xd& x) {
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  for (int sp = 0; sp < m.num_springs; ++sp) {
    const int a = m.spring_a[sp], b = m.spring_b[sp];
    const Eigen::Vector3d d = x.col(b) - x.col(a);
    const Eigen::Vector3d on_a = m.spring_k.col(sp).cwiseProduct((d.norm() - m.rest_length[sp]) * d / d.norm());
    if (m.kind[a] == NodeKind::kFixed) f += on_a;
    if (m.kind[b] == NodeKind::kFixed) f -= on_a;
  }
  for (int i = 0; i < m.num_nodes; ++i) {
    if (m.kind[i] != NodeKind::kFree) continue;
    f -= m.weight.col(i);
    if (m.table && x(2, i) < m.table_z) f.z() -= m.table_stiffness * (m.table_z - x(2, i));
  }
  return f;
}

TEST(SimWorldToolForce, BalancesTheSupportsTheTableAndGravityAtRest) {
  const TetMesh mesh = testing::MakeBoxMesh(0.04, 0.03, 0.03, 4, 3, 3);
  MsmParams p;
  p.node_mass = 0.005;
  p.damping = -1;  // 2 sqrt(m k_max)
  p.dt = 1.0 / 600.0;
  p.weight_density = 300;  // [kg/m^3]: the box sags onto the table
  const int tip = NearestBoundaryNode(mesh, mesh.nodes, Eigen::Vector3d(0.02, 0, 0.03));
  const MsmModel model = BuildMsmModel(mesh, p, NodesBelow(mesh.nodes, 0, -0.035), {tip});
  MsmState rest = MakeRestState(model);
  PropagationState scratch(model);
  ASSERT_GT(Settle(model, rest, 1e-9, 2000000, scratch), 0);
  int pressing = 0;
  for (int i = 0; i < model.num_nodes; ++i) pressing += model.kind[i] == NodeKind::kFree && rest.x(2, i) < 0;
  ASSERT_GT(pressing, 0) << "the table must carry part of the weight";
  EmbeddedPoint feature;
  feature.nodes = {tip, tip, tip};
  ToolLimits limits;
  SimWorld world(model, rest, feature, {}, limits, {}, 1);
  EXPECT_EQ(world.ToolForce(), Eigen::Vector3d::Zero()) << "tared at its start";
  // press 6 mm down and 4 mm sideways (10 frames at 30 mm/s and 20 mm/s), then hold
  // still until the object is at rest again
  const double dt = 1.0 / 30;
  for (int b = 0; b < 6; ++b) world.Act(Eigen::Vector3d(0.02, 0, -0.03), dt);
  Eigen::Vector3d last = Eigen::Vector3d::Zero();
  int frames = 0;
  double speed = 1;
  for (; frames < 3000 && speed > 1e-8; ++frames) {
    last = world.Act(Eigen::Vector3d::Zero(), dt);
    speed = world.truth_state().v.colwise().norm().maxCoeff();
  }
  ASSERT_LT(speed, 1e-8) << "not at rest after " << frames << " frames";
  EXPECT_EQ(last, Eigen::Vector3d::Zero());
  const Eigen::Vector3d F = world.ToolForce();
  const Eigen::Vector3d expected =
      ToolForceFromBalance(model, world.truth_state().x) - ToolForceFromBalance(model, rest.x);
  EXPECT_GT(F.norm(), 0.05) << F.transpose();
  EXPECT_LT(F.z(), 0.0) << "the tool presses down";
  // residual of the free nodes' equilibrium at speeds below 1e-8 m/s: ~D v per node
  EXPECT_LT((F - expected).norm(), 1e-5 * F.norm())
      << "ToolForce " << F.transpose() << " balance " << expected.transpose();
  EXPECT_DOUBLE_EQ(world.Sense().force_n, F.norm());  // the sensor without noise reads it
}

}  // namespace
}  // namespace softservo::sim

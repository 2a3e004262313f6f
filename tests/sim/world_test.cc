// SimWorld's virtual robot: the workspace floor (RobotLimits::min_tip_z) keeps the tool
// tip from passing through the table, whatever the controller commands.
#include "sim/world.h"

#include <gtest/gtest.h>

#include <limits>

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
    RobotLimits limits;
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

}  // namespace
}  // namespace softservo::sim

// Backward Euler for the truth (sim/truth_implicit.h) against the explicit reference
// (AdvanceFrame's semi-implicit Euler substeps) on a small box with the truth's physics:
// anisotropic K, per-spring factors, mass-proportional damping, weight, the table, fixed
// nodes and the kinematic tool node.
#include "sim/truth_implicit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/model/propagation.h"
#include "tests/sim/box_mesh.h"

namespace softservo::sim {
namespace {

constexpr double kFrame = 1.0 / 30;

struct Box {
  TetMesh mesh = testing::MakeBoxMesh(0.04, 0.03, 0.03, 6, 5, 4);
  MsmParams params;
  int tip = -1;
  std::vector<int32_t> fixed;
  Box() {
    params.stiffness = {30, 10, 30};
    params.node_mass = 1000 * mesh.volume() / mesh.num_nodes();
    params.damping = 10 * params.node_mass;  // alpha = 10 /s
    params.weight_density = 1000;
    params.table_z = 1e-3;                   // the bottom layer is pressed into the table
    std::mt19937_64 rng(3);
    std::normal_distribution<double> normal(0, 1);
    params.spring_stiffness_scale.resize(mesh.num_edges());
    for (double& f : params.spring_stiffness_scale) f = std::exp(0.1 * normal(rng));
    tip = 0;
    for (int i = 0; i < mesh.num_nodes(); ++i)
      if ((mesh.nodes.col(i) - Eigen::Vector3d(0.02, 0, 0.03)).norm() <
          (mesh.nodes.col(tip) - Eigen::Vector3d(0.02, 0, 0.03)).norm())
        tip = i;
    fixed = NodesBelow(mesh.nodes, 0, -0.035);
  }
  // the explicit model at `substeps` per frame (stable), with or without the tool node
  MsmModel Model(int substeps, bool with_tip) const {
    MsmParams p = params;
    p.dt = kFrame / substeps;
    return BuildMsmModel(mesh, p, fixed, with_tip ? std::vector<int32_t>{tip} : std::vector<int32_t>{});
  }
};

// The tool's path: 5 mm sideways then 3 mm down over 12 frames, then held.
Eigen::Vector3d ToolDelta(int frame) {
  if (frame < 6) return Eigen::Vector3d(0, 5e-3 / 6, 0);
  if (frame < 12) return Eigen::Vector3d(0, 0, -3e-3 / 6);
  return Eigen::Vector3d::Zero();
}

// The box settled under gravity (explicit, no tool node).
MsmState Settled(const Box& box) {
  const MsmModel m = box.Model(64, false);
  MsmState s = MakeRestState(m);
  PropagationState scratch(m);
  EXPECT_GT(Settle(m, s, 1e-5, static_cast<int64_t>(20 / m.dt), scratch, 1), 0);
  s.v.setZero();
  return s;
}

MsmState RunExplicit(const MsmModel& m, MsmState s, int substeps, int frames) {
  PropagationState scratch(m);
  FrameSpec spec;
  spec.substeps = substeps;
  spec.profile = ManipulationProfile::kRamp;
  Eigen::Matrix3Xd delta(3, 1);
  for (int b = 0; b < frames; ++b) {
    delta.col(0) = ToolDelta(b);
    EXPECT_TRUE(AdvanceFrame(m, s, delta, spec, scratch));
  }
  return s;
}

MsmState RunImplicit(const MsmModel& m, MsmState s, int substeps, int frames, int threads, double tol = 1e-10) {
  ImplicitTruth be(m, {.substeps = substeps, .tolerance = tol});
  for (int b = 0; b < frames; ++b) EXPECT_TRUE(be.AdvanceFrame(s, ToolDelta(b), kFrame, threads));
  EXPECT_EQ(be.stats().unconverged_steps, 0);
  return s;
}

// the settled box's sag: the largest drop of a node below its rest height
double Sag(const Box& box, const MsmState& s) { return (box.mesh.nodes.row(2) - s.x.row(2)).maxCoeff(); }

TEST(ImplicitTruth, ConvergesToTheExplicitResponseAsTheStepShrinks) {
  const Box box;
  const MsmModel m = box.Model(64, true);
  const MsmState start = Settled(box);
  int far = 0;  // the free top node farthest from the fixed face: a feature point
  for (int i = 0; i < box.mesh.num_nodes(); ++i)
    if (box.mesh.nodes(0, i) + box.mesh.nodes(2, i) > box.mesh.nodes(0, far) + box.mesh.nodes(2, far)) far = i;
  const int frames = 9;  // mid-motion: the dynamics matter
  const MsmState ref = RunExplicit(m, start, 64, frames);
  const double moved = (ref.x.col(far) - start.x.col(far)).norm();
  double e[3];
  const int steps[3] = {1, 4, 16};
  for (int k = 0; k < 3; ++k) e[k] = (RunImplicit(m, start, steps[k], frames, 1).x.col(far) - ref.x.col(far)).norm();
  std::printf("far node moved %.3f mm; implicit vs explicit: %.4f mm (1 step a frame), %.4f (4), %.4f (16)\n",
              1e3 * moved, 1e3 * e[0], 1e3 * e[1], 1e3 * e[2]);
  EXPECT_GT(moved, 1e-3);
  EXPECT_LT(e[1], e[0]);
  EXPECT_LT(e[2], e[1]);
  EXPECT_LT(e[2], 0.05 * moved);
}

TEST(ImplicitTruth, SettlesToTheExplicitSagUnderGravity) {
  const Box box;
  const MsmState ex = Settled(box);
  const MsmModel m = box.Model(64, false);
  const MsmState im = RunImplicit(m, MakeRestState(m), 1, 150, 1, 1e-12);  // 5 s (no tool node)
  std::printf("sag %.4f mm explicit, %.4f mm implicit\n", 1e3 * Sag(box, ex), 1e3 * Sag(box, im));
  EXPECT_GT(Sag(box, ex), 1e-4);
  EXPECT_LT((im.x - ex.x).colwise().norm().maxCoeff(), 0.02 * Sag(box, ex));
}

TEST(ImplicitTruth, OneAndTwoThreadsAreBitIdentical) {
  const Box box;
  const MsmModel m = box.Model(64, true);
  const MsmState a = RunImplicit(m, MakeRestState(m), 2, 14, 1, 1e-6);
  const MsmState b = RunImplicit(m, MakeRestState(m), 2, 14, 2, 1e-6);
  EXPECT_EQ(HashState(a), HashState(b));
  EXPECT_EQ(a.step, 28);
}

TEST(ImplicitTruth, RefusesSpringsWhoseKIsNotOneDiagonalTimesAFactor) {
  const Box box;
  MsmModel m = box.Model(64, true);
  m.spring_k(1, 3) *= 2;
  EXPECT_THROW(ImplicitTruth(m, {}), std::invalid_argument);
}

}  // namespace
}  // namespace softservo::sim

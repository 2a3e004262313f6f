#include "core/control/controllers.h"
#include "core/control/tool_limits.h"

#include <gtest/gtest.h>

#include <Eigen/SVD>
#include <cmath>
#include <vector>

#include "core/model/propagation.h"
#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

TEST(PseudoInverse, RankDeficientGivesNoNaN) {
  int rank = -1;
  Eigen::Matrix3d a = Eigen::Vector3d(2.0, 1e-20, 0.0).asDiagonal();
  Eigen::Matrix3d p = PseudoInverse(a, 1e-3, &rank);
  EXPECT_EQ(rank, 1);
  EXPECT_TRUE(p.allFinite());
  EXPECT_NEAR(p(0, 0), 0.5, 1e-15);
  EXPECT_EQ(p(1, 1), 0.0);
  p = PseudoInverse(Eigen::Matrix3d::Zero(), 1e-3, &rank);
  EXPECT_EQ(rank, 0);
  EXPECT_TRUE(p.isZero());
  // rank-2 full matrix: Moore-Penrose conditions
  Eigen::Matrix3d b;
  b << 1, 2, 3, 4, 5, 6, 7, 8, 9;
  p = PseudoInverse(b, 1e-10, &rank);
  EXPECT_EQ(rank, 2);
  EXPECT_LT((b * p * b - b).norm(), 1e-12);
  EXPECT_LT((p * b * p - p).norm(), 1e-12);
  const Eigen::Vector3d v = ComputePaVelocity(Eigen::Matrix3d::Zero(), Eigen::Vector3d(1, 1, 1) * 1e-3,
                                              Eigen::Vector3d(0.01, 0, 0), 1.0 / 30, PaGains{});
  EXPECT_TRUE(v.allFinite());
}

// Damped least squares: the closed form on a diagonal (sigma / (sigma^2 + lambda^2)), the
// minimiser of |a v - y|^2 + lambda^2 |v|^2 on a full matrix (normal equations), the gain
// bound 1 / (2 lambda), and rel_damping = 0 is the pseudo-inverse bit for bit.
TEST(DampedPseudoInverse, ClosedFormAndBound) {
  const Eigen::Matrix3d a = Eigen::Vector3d(2.0, 0.5, 0.02).asDiagonal();
  const double lambda = 0.1 * 2.0;
  const Eigen::Matrix3d d = DampedPseudoInverse(a, 1e-3, 0.1);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(d(i, i), a(i, i) / (a(i, i) * a(i, i) + lambda * lambda), 1e-14);
  EXPECT_NEAR((d - Eigen::Matrix3d(d.diagonal().asDiagonal())).norm(), 0.0, 1e-14);
  EXPECT_LE(d.diagonal().maxCoeff(), 1.0 / (2 * lambda) + 1e-12);
  EXPECT_GT(PseudoInverse(a, 1e-3)(2, 2), 49.0);  // the undamped inverse: 1 / 0.02
  Eigen::Matrix3d b;
  b << 1, 2, 3, 4, 5, 6, 7, 8, 10;
  const double lb = 0.3 * Eigen::JacobiSVD<Eigen::Matrix3d>(b).singularValues()[0];
  const Eigen::Vector3d y(0.3, -1.0, 2.0);
  const Eigen::Vector3d v = DampedPseudoInverse(b, 1e-10, 0.3) * y;
  const Eigen::Vector3d normal = (b.transpose() * b + lb * lb * Eigen::Matrix3d::Identity()).ldlt().solve(b.transpose() * y);
  EXPECT_LT((v - normal).norm(), 1e-12 * normal.norm());
  // rel_damping = 0: the inverse of an invertible matrix, 1/sigma on a diagonal
  EXPECT_LT((DampedPseudoInverse(b, 1e-10, 0.0) * b - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_EQ(DampedPseudoInverse(a, 1e-3, 0.0)(2, 2), 1.0 / 0.02);
  PaGains g;
  g.damping = 0.1;
  g.v_max = 0;
  const Eigen::Vector3d e(0, 0, 0.01);
  const Eigen::Vector3d damped = ComputePaVelocity(a, Eigen::Vector3d::Zero(), e, 1.0 / 30, g);
  EXPECT_NEAR(damped.z(), -g.gp * 0.01 * 0.02 / (0.02 * 0.02 + lambda * lambda), 1e-15);
}

struct OwnTruthRun {
  std::vector<double> error;   // |e| per frame [m]
  std::vector<double> speed;   // |xdot_m| per frame [m/s]
};

// The model is its own truth: x_f is read from the model, law (9) every frame.
OwnTruthRun RunOwnTruth(const MsmParams& params, int substeps, ManipulationProfile profile,
                        double error_scale, int frames, double gp, bool far_feature) {
  const auto l = testing::MakeLattice(6, 4, 3, 0.01);
  const MsmModel model = BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, params,
                                                  NodesBelow(l.nodes, 0, 1e-9), {l.Index(5, 2, 2)});
  // near: one hop from the manipulated node; far: two to three hops
  EmbeddedPoint feature = far_feature
                              ? EmbeddedPoint{{l.Index(3, 1, 2), l.Index(3, 2, 2), l.Index(2, 2, 2)}, {0.4, 0.4, 0.2}}
                              : EmbeddedPoint{{l.Index(4, 1, 2), l.Index(4, 2, 2), l.Index(4, 2, 1)}, {0.4, 0.4, 0.2}};
  MsmState state = MakeRestState(model);
  PropagationState scratch(model);
  MsmScratch msm(model);
  FrameSpec frame;
  frame.substeps = substeps;
  frame.profile = profile;
  const double frame_dt = substeps * params.dt;
  PaGains gains;
  gains.v_max = 0;  // no saturation: test the pure law
  gains.gp = gp;
  const Eigen::Vector3d desired = feature.Position(state.x) + Eigen::Vector3d(0.002, -0.001, 0.0015) * error_scale;
  OwnTruthRun run;
  for (int b = 0; b < frames; ++b) {
    const Propagation p = PropagateFrame(model, state, feature, frame, PropagationMode::kFrame, scratch);
    const Eigen::Vector3d error = feature.Position(state.x) - desired;
    const Eigen::Vector3d v = ComputePaVelocity(p.gamma_f, p.ind_r_f, error, frame_dt, gains);
    run.error.push_back(error.norm());
    run.speed.push_back(v.norm());
    Eigen::Matrix3Xd delta(3, 1);
    delta.col(0) = v * frame_dt;
    if (!testing::AdvanceFrameByStepMsm(model, state, delta, frame, msm)) break;
  }
  return run;
}

TEST(Pa, OwnTruthDrivesErrorToMachinePrecisionAtRateGp) {
  // quasi-static regime, the paper's assumption (III-B): the displacement propagates to
  // the feature within the frame (per-hop time D/k = 1.2 ms << Delta t = 1/30 s)
  MsmParams params;
  params.table = false;
  params.stiffness = Eigen::Vector3d(300, 100, 300);
  params.dt = 1.0 / 6000;
  const int substeps = 200;
  const double gp = 3.0, frame_dt = substeps * params.dt;  // fast, to reach 1e-15 in 400 frames
  for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
    const OwnTruthRun run = RunOwnTruth(params, substeps, profile, 0.2, 400, gp, true);
    ASSERT_EQ(run.error.size(), 400u);
    const double e0 = run.error[0];
    for (int b = 1; b <= 60; ++b) {
      // exact closed loop of (8)-(9): e_{b+1} = (1 - G_p dt) e_b, up to the 2nd-order remainder
      EXPECT_NEAR(run.error[b] / (e0 * std::pow(1 - gp * frame_dt, b)), 1.0, 2e-2) << "frame " << b;
      // which is exp(-G_p t) up to the discretisation of the rate, -ln(1 - G_p dt)/(G_p dt)
      EXPECT_NEAR(std::log(run.error[b] / e0) / (-gp * b * frame_dt),
                  -std::log(1 - gp * frame_dt) / (gp * frame_dt), 0.01) << "frame " << b;
    }
    EXPECT_LT(run.error.back(), 1e-15) << "machine precision (positions ~1e-2 m)";
  }
}

TEST(Pa, ZeroDynamicsOfLaw9AreUnstableWithThePapersParametersOnALattice) {
  // Finding F2 (docs/findings.md#f2): law (9) inverts the one-frame map
  // exactly, so e decays at (1 - G_p dt) while the commands obey the inverse of the
  // multi-frame response H(z) = sum_j h_j z^-j. With the paper's K, D, m and 600 Hz the
  // feature's response is mostly delayed beyond the frame, H has zeros outside the unit
  // circle, and the commanded speed grows geometrically even in the linear regime.
  MsmParams params;  // the paper's: K = diag(30, 10, 30), D = 0.35, m = 1.02 g, 600 Hz
  params.table = false;
  const OwnTruthRun far = RunOwnTruth(params, 20, ManipulationProfile::kStep, 1e-6, 20, 0.7, true);
  const OwnTruthRun& run = far;
  ASSERT_EQ(run.error.size(), 20u);
  for (int b = 1; b <= 8; ++b)  // the error follows the design...
    EXPECT_NEAR(run.error[b] / (run.error[0] * std::pow(1 - 0.7 / 30, b)), 1.0, 1e-3) << b;
  EXPECT_GT(run.speed[19], 100 * run.speed[0]);  // ...while the commands blow up
  // one hop away the immediate response dominates and the same law is well behaved
  const OwnTruthRun near = RunOwnTruth(params, 20, ManipulationProfile::kStep, 1e-6, 300, 0.7, false);
  EXPECT_LT(near.speed[299], near.speed[0]);
  EXPECT_LT(near.error[299], 1e-3 * near.error[0]);
}

TEST(Pid, AntiWindupStopsIntegralWhenSaturated) {
  PidGains g;
  g.gp = 1.0;
  g.gi = 1.0;
  g.v_max = 0.01;
  PidState s;
  const Eigen::Vector3d e(0.1, 0, 0);  // saturates: gp e = 0.1 > 0.01
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3d v = ComputePidVelocity(g, s, e, 1.0 / 30);
    EXPECT_NEAR(v.norm(), 0.01, 1e-15);
  }
  EXPECT_TRUE(s.integral.isZero());
  g.v_max = 0;
  for (int i = 0; i < 10000; ++i) ComputePidVelocity(g, s, e, 1.0 / 30);
  EXPECT_NEAR(s.integral[0], g.integral_limit, 1e-15);  // clamped
}

TEST(Broyden, LearnsALinearMapAndConverges) {
  Eigen::Matrix3d A;
  A << 0.6, 0.1, 0.0, -0.05, 0.4, 0.1, 0.0, 0.05, 0.5;
  BroydenGains g;
  g.v_max = 0;
  BroydenState s;
  Eigen::Vector3d x_m = Eigen::Vector3d::Zero();
  const Eigen::Vector3d desired(0.01, -0.02, 0.005);
  for (int b = 0; b < 1500; ++b) {
    const Eigen::Vector3d x_f = A * x_m;
    const Eigen::Vector3d v = ComputeBroydenVelocity(g, s, x_f, x_m, x_f - desired);
    x_m += v / 30;
  }
  EXPECT_LT((A * x_m - desired).norm(), 1e-9);
}

// the box stops the tip at its faces, per axis; a tip outside is not pulled in, nor let further out
TEST(ToolLimits, WorkspaceBoxStopsTheTipAtItsFaces) {
  ToolLimits l;
  l.box_min = Eigen::Vector3d(-0.1, -0.1, 0.0);
  l.box_max = Eigen::Vector3d(0.1, 0.05, 0.2);
  ToolMotion m;
  m.velocity = Eigen::Vector3d(0.3, 0.3, -0.3);
  m.delta = Eigen::Vector3d(0.01, 0.01, -0.01);
  const ToolMotion cut = StopAtWorkspaceBox(m, Eigen::Vector3d(0.0, 0.045, 0.1), l);
  EXPECT_EQ(cut.delta, Eigen::Vector3d(0.01, 0.05 - 0.045, -0.01));
  EXPECT_EQ(cut.velocity, Eigen::Vector3d(0.3, 0.0, -0.3));
  // beyond x_max already: not pulled in, not let further out
  const ToolMotion outside = StopAtWorkspaceBox(m, Eigen::Vector3d(0.2, 0.0, 0.1), l);
  EXPECT_EQ(outside.delta, Eigen::Vector3d(0.0, 0.01, -0.01));
  const ToolMotion none = StopAtWorkspaceBox(m, Eigen::Vector3d(5.0, 5.0, 5.0), ToolLimits{});
  EXPECT_EQ(none.delta, m.delta);
  EXPECT_EQ(none.velocity, m.velocity);
}

}  // namespace
}  // namespace softservo

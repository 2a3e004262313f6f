#include "core/model/propagation.h"

#include "core/model/static_gamma.h"

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include <cstring>

#include <cmath>
#include <cstdio>

#include "core/model/spring_kernel.h"
#include "core/util/cpu.h"
#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

struct LatticeSetup {
  MsmModel model;
  EmbeddedPoint feature;
};

// 6 x 4 x 3 lattice, x < eps fixed, manipulated at the far end, feature in between.
// Unweighted, the lattice floats 0.5 mm above the table: nodes resting exactly on it
// would make the one-frame map non-differentiable (contact switches on for -h only).
LatticeSetup MakeSetup(bool with_weight) {
  auto l = testing::MakeLattice(6, 4, 3, 0.01);
  if (!with_weight) l.nodes.row(2).array() += 5e-4;
  MsmParams p;  // paper's K = diag(30, 10, 30), D = 0.35
  p.table = true;
  p.weight_density = with_weight ? 200 : 0;
  LatticeSetup s{BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, p, NodesBelow(l.nodes, 0, 1e-9),
                                   {l.Index(5, 2, 2)}),
          {}};
  s.feature.nodes = {l.Index(3, 1, 2), l.Index(3, 2, 2), l.Index(2, 1, 1)};
  s.feature.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  return s;
}

// The weighted lattice in a compressed, shaken state (defined below the static tests).
struct IndefiniteState {
  IndefiniteState();
  LatticeSetup s;
  MsmState st;
};

Eigen::Vector3d FrameMap(const LatticeSetup& s, const MsmState& start, const Eigen::Vector3d& delta,
                         const FrameSpec& frame) {
  MsmState st = start;
  MsmScratch scratch(s.model);
  Eigen::Matrix3Xd d(3, 1);
  d.col(0) = delta;
  EXPECT_TRUE(testing::AdvanceFrameByStepMsm(s.model, st, d, frame, scratch));
  return s.feature.Position(st.x);
}

Eigen::Matrix3d FiniteDifferenceGamma(const LatticeSetup& s, const MsmState& start, const FrameSpec& frame, double h) {
  Eigen::Matrix3d J;
  for (int c = 0; c < 3; ++c) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(c) * h;
    J.col(c) = (FrameMap(s, start, e, frame) - FrameMap(s, start, -e, frame)) / (2 * h);
  }
  return J;
}

// at rest: settled (bottom nodes press on the table when weighted)
MsmState AtRest(const LatticeSetup& s) {
  MsmState st = MakeRestState(s.model);
  MsmScratch scratch(s.model);
  EXPECT_GT(testing::SettleByStepMsm(s.model, st, 1e-10, 1000000, scratch), 0);
  return st;
}

// mid-motion: at rest, then three frames of motion of the manipulated node
MsmState MidMotion(const LatticeSetup& s) {
  MsmState st = AtRest(s);
  MsmScratch scratch(s.model);
  Eigen::Matrix3Xd d(3, 1);
  d.col(0) = Eigen::Vector3d(-0.002, 0.001, -0.0015);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  for (int f = 0; f < 3; ++f) testing::AdvanceFrameByStepMsm(s.model, st, d, frame, scratch);
  return st;
}

class GammaVsFiniteDifferences : public ::testing::TestWithParam<std::tuple<ManipulationProfile, bool, bool>> {};

TEST_P(GammaVsFiniteDifferences, MatchesCentralDifferenceOfTheOneFrameMap) {
  const auto [profile, with_weight, mid_motion] = GetParam();
  const LatticeSetup s = MakeSetup(with_weight);
  const MsmState start = mid_motion ? MidMotion(s) : AtRest(s);
  if (with_weight) {  // the table tangent must be exercised
    int pressing = 0;
    for (int i = 0; i < s.model.num_nodes; ++i) pressing += start.x(2, i) < 0;
    ASSERT_GT(pressing, 0);
  }
  FrameSpec frame;
  frame.profile = profile;
  PropagationState scratch(s.model);
  const Propagation p = PropagateFrame(s.model, start, s.feature, frame, PropagationMode::kFrame, scratch);
  const Eigen::Matrix3d fd = FiniteDifferenceGamma(s, start, frame, 1e-6);
  ASSERT_GT(p.gamma_f.norm(), 1e-4) << "feature must be reached within the frame";
  EXPECT_LT((p.gamma_f - fd).norm(), 1e-5 * fd.norm()) << "gamma_f\n" << p.gamma_f << "\nfd\n" << fd;
  // ^ind r_f is the free drift: exactly the Delta_m = 0 frame
  const Eigen::Vector3d drift = FrameMap(s, start, Eigen::Vector3d::Zero(), frame) - s.feature.Position(start.x);
  EXPECT_EQ(p.ind_r_f, drift);
  // and (7) predicts a commanded move up to a remainder quadratic in Delta_m
  auto remainder = [&](const Eigen::Vector3d& delta) {
    return (FrameMap(s, start, delta, frame) - (p.x_f_start + p.gamma_f * delta + p.ind_r_f)).norm();
  };
  const Eigen::Vector3d delta(0.0005, -0.0003, 0.0004);
  const double ratio = remainder(delta) / remainder(delta / 4);
  EXPECT_GT(ratio, 14.0);
  EXPECT_LT(ratio, 18.0);
}

INSTANTIATE_TEST_SUITE_P(
    AllCases, GammaVsFiniteDifferences,
    ::testing::Combine(::testing::Values(ManipulationProfile::kStep, ManipulationProfile::kRamp),
                       ::testing::Bool(), ::testing::Bool()));

TEST(Propagation, FusedFrontLimitedEqualsReference) {
  const LatticeSetup s = MakeSetup(true);
  const MsmState start = MidMotion(s);
  for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
    FrameSpec frame;
    frame.profile = profile;
    Eigen::Matrix3Xd fc = Eigen::Matrix3Xd::Constant(3, s.model.num_nodes, 1e-4);
    frame.constraint_force = &fc;
    PropagationState a(s.model), b(s.model);
    const Propagation ref = testing::PropagateFrameReference(s.model, start, s.feature, frame, a);
    const Propagation fast = PropagateFrame(s.model, start, s.feature, frame, PropagationMode::kFrame, b);
    EXPECT_EQ(ref.ind_r_f, fast.ind_r_f);  // same arithmetic on positions: bit-identical
    EXPECT_EQ(a.ind.x, b.ind.x);
    EXPECT_LT((ref.gamma_f - fast.gamma_f).norm(), 1e-13 * ref.gamma_f.norm());
    for (int i = 0; i < s.model.num_nodes; ++i)
      EXPECT_LT((a.gamma.col(i) - b.gamma.col(i)).norm(), 1e-13 * (1 + a.gamma.col(i).norm())) << i;
  }
}

TEST(Propagation, FourNodeChainGammaFollowsSectionIII) {
  MsmParams p;
  p.table = false;
  Eigen::Matrix3Xd x(3, 4);
  for (int i = 0; i < 4; ++i) x.col(i) = Eigen::Vector3d(0.01 * i, 0, 0);
  const MsmModel model =
      BuildMsmModelFromSprings(x, {{0, 1}, {1, 2}, {2, 3}}, Eigen::VectorXd::Ones(4) * 1e-6, p, {3}, {0});
  const double c = p.stiffness[0] * p.dt * p.dt / model.mass[1], damp = 1 - p.dt * model.damping[1] / model.mass[1];
  double g2 = 0, g2p = 0, g3 = 0, g3p = 0;
  PropagationState scratch(model);
  for (int steps = 1; steps <= 60; ++steps) {
    const double n2 = g2 - c * (g2 - g3) + c * (1 - g2) + damp * (g2 - g2p);
    const double n3 = g3 - c * g3 + c * (g2 - g3) + damp * (g3 - g3p);
    g2p = g2, g3p = g3, g2 = n2, g3 = n3;
    FrameSpec frame;
    frame.substeps = steps;
    frame.profile = ManipulationProfile::kStep;
    EmbeddedPoint f2{{1, 1, 1}, {1, 0, 0}}, f3{{2, 2, 2}, {1, 0, 0}};
    const Propagation p2 = PropagateFrame(model, MakeRestState(model), f2, frame, PropagationMode::kFrame, scratch);
    const Propagation p3 = PropagateFrame(model, MakeRestState(model), f3, frame, PropagationMode::kFrame, scratch);
    EXPECT_NEAR(p2.gamma_f(0, 0), g2, 1e-13) << steps;
    EXPECT_NEAR(p3.gamma_f(0, 0), g3, 1e-13) << steps;
    // at rest the chain has no transverse stiffness: only the x-x entry propagates
    EXPECT_EQ(p2.gamma_f(1, 1), 0.0);
    EXPECT_EQ(p2.gamma_f(0, 1), 0.0);
  }
}

TEST(StaticGamma, RecursionConvergesToTheStaticSolve) {
  // chain: closed form 2/3, 1/3
  MsmParams p;
  p.table = false;
  Eigen::Matrix3Xd x(3, 4);
  for (int i = 0; i < 4; ++i) x.col(i) = Eigen::Vector3d(0.01 * i, 0, 0);
  const MsmModel chain =
      BuildMsmModelFromSprings(x, {{0, 1}, {1, 2}, {2, 3}}, Eigen::VectorXd::Ones(4) * 1e-6, p, {3}, {0});
  // (a collinear chain at rest has no transverse stiffness, so the full 3-D static
  // problem is singular; its x-x part is the paper's scalar case)
  const GammaField g = testing::StaticGammaByRecursion(chain, MakeRestState(chain), 1e-15, 10000000);
  EXPECT_NEAR(g(0, 1), 2.0 / 3, 1e-9);
  EXPECT_NEAR(g(0, 2), 1.0 / 3, 1e-9);
  EXPECT_THROW(testing::StaticGamma(chain, chain.rest_position), std::runtime_error);
  // 3-D lattice, weighted and settled so that the table contact enters
  const LatticeSetup s = MakeSetup(true);
  MsmState st = MakeRestState(s.model);
  MsmScratch scratch(s.model);
  ASSERT_GT(testing::SettleByStepMsm(s.model, st, 1e-9, 200000, scratch), 0);
  const GammaField direct = testing::StaticGamma(s.model, st.x);
  int64_t taken = 0;
  const GammaField recursion = testing::StaticGammaByRecursion(s.model, st, 1e-15, 2000000, &taken);
  EXPECT_LT(taken, 2000000);
  EXPECT_LT((direct - recursion).cwiseAbs().maxCoeff(), 1e-8) << "after " << taken << " substeps";
  EXPECT_GT(direct.col(s.feature.nodes[0]).norm(), 0.05);
  // the fast matrix-free CG (used by the loop) against the sparse LU of its operator, the
  // projected one: the settled lattice has springs compressed by its weight, so it is not
  // the exact operator's solution
  StaticGammaSolver cg;
  ASSERT_TRUE(SolveStaticGammaCg(s.model, st.x, cg, 1e-12, 5000));
  ASSERT_GT(cg.last_compressed, 0);
  const GammaField projected = testing::StaticGamma(s.model, st.x, testing::SpringOperator::kPsdProjection);
  EXPECT_LT((cg.gamma - projected).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_GT((direct - projected).cwiseAbs().maxCoeff(), 1e-4);
  // warm start: a re-solve at the same state is immediate
  ASSERT_TRUE(SolveStaticGammaCg(s.model, st.x, cg, 1e-12, 5000));
  EXPECT_LE(cg.last_iterations, 1);
}

// A state where the exact operator is indefinite: the lattice shrunk to 60 % about its
// centre (as in the next tests) and shaken by up to 1 mm, so the springs are compressed
// (1 - l0/|d| < 0) by different amounts.
IndefiniteState::IndefiniteState() : s(MakeSetup(true)), st(MakeRestState(s.model)) {
  const Eigen::Vector3d centre = st.x.rowwise().mean();
  st.x = (0.6 * (st.x.colwise() - centre)).colwise() + centre;
  for (int i = 0; i < s.model.num_nodes; ++i)
    if (s.model.kind[i] == NodeKind::kFree)
      st.x.col(i) += 1e-3 * Eigen::Vector3d(std::sin(1.3 * i), std::cos(0.7 * i), std::sin(0.3 * i + 1));
}

// SpringS on random springs, stretched and compressed (|d| / l0 in [0.3, 2]): the exact S
// has the eigenvalues {1, c, c}, c = 1 - l0/|d|, 1 along d; the projected one is Eigen's
// eigendecomposition of S with the negative eigenvalues set to 0 (eigenvalues
// {1, max(0, c), max(0, c)}), to 1e-14.
TEST(StaticGamma, SpringProjectionIsTheEigenClampOfS) {
  const int n = 400;
  MsmModel m;
  m.num_nodes = 2 * n;
  m.num_springs = n;
  m.rest_length.resize(n);
  m.spring_k = Eigen::Matrix3Xd::Constant(3, n, 30.0);
  Eigen::Matrix3Xd x(3, 2 * n);
  uint64_t bits = 12345;
  auto uniform = [&bits] {  // [0, 1), a fixed sequence
    bits = bits * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(bits >> 11) * 0x1.0p-53;
  };
  int compressed = 0;
  for (int s = 0; s < n; ++s) {
    m.spring_a.push_back(2 * s);
    m.spring_b.push_back(2 * s + 1);
    const Eigen::Vector3d dir = Eigen::Vector3d(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5).normalized();
    const double l0 = 0.002 + 0.01 * uniform(), stretch = 0.3 + 1.7 * uniform();
    m.rest_length[s] = l0;
    x.col(2 * s) = Eigen::Vector3d(uniform(), uniform(), uniform()) * 0.05;
    x.col(2 * s + 1) = x.col(2 * s) + stretch * l0 * dir;
    compressed += stretch < 1;
  }
  ASSERT_GT(compressed, n / 4);
  ASSERT_LT(compressed, 3 * n / 4);
  for (int s = 0; s < n; ++s) {
    const Eigen::Vector3d d = x.col(2 * s + 1) - x.col(2 * s);
    const double c = 1 - m.rest_length[s] / d.norm();
    const Eigen::Matrix3d exact = detail::SpringS(m, x, s, false);
    const Eigen::Matrix3d projected = detail::SpringS(m, x, s, true);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(exact);
    const Eigen::Matrix3d clamped =
        eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).asDiagonal() * eig.eigenvectors().transpose();
    EXPECT_LT((projected - clamped).cwiseAbs().maxCoeff(), 1e-14) << "spring " << s << ", c = " << c;
    // ascending (c < 1): {c, c, 1}, projected {max(0, c), max(0, c), 1}
    EXPECT_LT((eig.eigenvalues() - Eigen::Vector3d(c, c, 1)).cwiseAbs().maxCoeff(), 1e-14) << "spring " << s;
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> peig(projected);
    const double cp = std::max(0.0, c);
    const Eigen::Vector3d pwant(cp, cp, 1);
    EXPECT_LT((peig.eigenvalues() - pwant).cwiseAbs().maxCoeff(), 1e-14) << "spring " << s;
    EXPECT_LT((projected * d - d).norm(), 1e-14 * d.norm()) << "1 along the spring";
  }
}

// K S (the unprojected S) is the Jacobian of the spring force (2): dF_a / dx_b by central
// differences of AddSpringForces, on a compressed and on a stretched state.
TEST(StaticGamma, KTimesSIsTheJacobianOfTheSpringForce) {
  const IndefiniteState in;
  const MsmModel& model = in.s.model;
  const Eigen::Vector3d centre = in.st.x.rowwise().mean();
  const Eigen::Matrix3Xd stretched = (1.4 / 0.6 * (in.st.x.colwise() - centre)).colwise() + centre;
  const Eigen::Matrix3Xd& compressed = in.st.x;
  for (const Eigen::Matrix3Xd* x : {&compressed, &stretched}) {
    int checked = 0;
    for (int sp = 0; sp < model.num_springs; sp += 7, ++checked) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const double h = 1e-6;
      Eigen::Matrix3d fd;
      for (int j = 0; j < 3; ++j) {
        Eigen::Matrix3Xd xp = *x, xm = *x;
        xp(j, b) += h;
        xm(j, b) -= h;
        Eigen::Matrix3Xd fp = Eigen::Matrix3Xd::Zero(3, model.num_nodes), fm = fp;
        detail::AddSpringForces(model, xp.data(), fp.data(), nullptr);
        detail::AddSpringForces(model, xm.data(), fm.data(), nullptr);
        fd.col(j) = (fp.col(a) - fm.col(a)) / (2 * h);
      }
      const Eigen::Matrix3d ks = model.spring_k.col(sp).asDiagonal() * detail::SpringS(model, *x, sp, false);
      EXPECT_LT((ks - fd).cwiseAbs().maxCoeff(), 1e-6 * model.spring_k.maxCoeff()) << "spring " << sp;
    }
    EXPECT_GT(checked, 10);
  }
}

// The static operator in the solve's form, K^-1 A (symmetric: one K for every spring),
// dense (the lattice has 216 unknowns).
Eigen::MatrixXd ScaledOperator(const MsmModel& model, const Eigen::Matrix3Xd& x, testing::SpringOperator op) {
  const testing::StaticSystem sys = testing::StaticGammaSystem(model, x, op);
  Eigen::MatrixXd a = Eigen::MatrixXd(sys.a);
  for (int r = 0; r < a.rows(); ++r) a.row(r) /= model.spring_k(r % 3, 0);
  return a;
}

// The projection only adds stiffness: A_proj - A = sum over compressed springs of
// -c (I - n n^T) coupled between the ends, positive semi-definite, on every test state;
// A_proj is positive definite on each, and A is indefinite on the compressed one.
TEST(StaticGamma, ProjectedOperatorMinusExactIsPositiveSemiDefinite) {
  const IndefiniteState in;
  const MsmModel& model = in.s.model;
  const MsmState rest = AtRest(in.s), moving = MidMotion(in.s);
  for (const Eigen::Matrix3Xd* x : {&in.st.x, &rest.x, &moving.x}) {
    const Eigen::MatrixXd exact = ScaledOperator(model, *x, testing::SpringOperator::kExact);
    const Eigen::MatrixXd proj = ScaledOperator(model, *x, testing::SpringOperator::kPsdProjection);
    EXPECT_LT((exact - exact.transpose()).cwiseAbs().maxCoeff(), 1e-12) << "symmetric";
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> diff(proj - exact);
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> p(proj);
    const double scale = p.eigenvalues().maxCoeff();
    EXPECT_GT(diff.eigenvalues().minCoeff(), -1e-12 * scale);
    EXPECT_GT(p.eigenvalues().minCoeff(), 1e-6 * scale);
    if (x == &in.st.x) {
      const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> e(exact);
      EXPECT_LT(e.eigenvalues().minCoeff(), 0) << "the exact operator is indefinite here";
      EXPECT_GT(diff.eigenvalues().maxCoeff(), 0.1 * scale) << "the projection matters here";
    }
    int compressed = 0;
    for (int sp = 0; sp < model.num_springs; ++sp)
      compressed += (x->col(model.spring_b[sp]) - x->col(model.spring_a[sp])).norm() < model.rest_length[sp];
    if (compressed == 0) {
      EXPECT_EQ(proj, exact) << "no spring compressed";
    }
  }
}

// On the compressed state the exact operator is indefinite; the solve (one path, the
// projected operator from the first iteration) equals the sparse LU of the operator with
// every S projected by a dense eigendecomposition in the oracle, which differs from the
// exact operator's LU by far more than that tolerance; the reference pass gives the same
// bits; the diagnostics count the compressed springs and the smallest |d| / l0.
TEST(StaticGamma, SolveIsTheDenseEigenProjection) {
  const IndefiniteState in;
  const MsmModel& model = in.s.model;
  int compressed = 0;
  double min_stretch = 1e300;
  for (int sp = 0; sp < model.num_springs; ++sp) {
    const double stretch =
        (in.st.x.col(model.spring_b[sp]) - in.st.x.col(model.spring_a[sp])).norm() / model.rest_length[sp];
    compressed += stretch < 1;
    min_stretch = std::min(min_stretch, stretch);
  }
  ASSERT_GT(compressed, model.num_springs / 2);
  StaticGammaSolver cg;
  ASSERT_TRUE(SolveStaticGammaCg(model, in.st.x, cg, 1e-12, 5000));
  EXPECT_FALSE(cg.last_negative_curvature);
  EXPECT_EQ(cg.last_compressed, compressed);
  EXPECT_EQ(cg.last_min_stretch, min_stretch);
  const GammaField projected = testing::StaticGamma(model, in.st.x, testing::SpringOperator::kPsdProjection);
  const GammaField exact = testing::StaticGamma(model, in.st.x);
  const double scale = projected.cwiseAbs().maxCoeff();
  EXPECT_LT((cg.gamma - projected).cwiseAbs().maxCoeff(), 1e-8 * scale);
  EXPECT_GT((exact - projected).cwiseAbs().maxCoeff(), 1e-3 * scale) << "the projection must matter in this state";
  StaticGammaSolver ref;
  ASSERT_TRUE(testing::SolveStaticGammaCgReference(model, in.st.x, ref, 1e-12, 5000));
  EXPECT_EQ(ref.gamma, cg.gamma);
}

// Each column's residual, recomputed with the oracle's system (not the solve's column
// code): |K^-1 (B_c - A u_c)| / |K^-1 B_c| <= tol on every column of a converged solve,
// and the reported residual is the recomputed one's to 1e-3. A solve capped at N
// iterations short of convergence reports N, fails, and a residual above tol.
TEST(StaticGamma, ResidualsAndIterationCountsHoldAgainstAnIndependentSystem) {
  const IndefiniteState in;
  const MsmModel& model = in.s.model;
  const MsmState rest = AtRest(in.s);
  const double tol = 1e-8;
  for (const Eigen::Matrix3Xd* x : {&in.st.x, &rest.x}) {
    const testing::StaticSystem sys = testing::StaticGammaSystem(model, *x, testing::SpringOperator::kPsdProjection);
    auto worst_residual = [&](const StaticGammaSolver& solver) {
      double worst = 0;
      for (int c = 0; c < 3; ++c) {
        Eigen::VectorXd u(sys.b.rows());
        for (int i = 0; i < model.num_nodes; ++i)
          if (sys.index[i] >= 0) u.segment<3>(3 * sys.index[i]) = solver.gamma.col(i).segment<3>(3 * c);
        Eigen::VectorXd r = sys.b.col(c) - sys.a * u, b = sys.b.col(c);
        for (int k = 0; k < r.size(); ++k) {
          r[k] /= model.spring_k(k % 3, 0);
          b[k] /= model.spring_k(k % 3, 0);
        }
        worst = std::max(worst, r.norm() / b.norm());
      }
      return worst;
    };
    StaticGammaSolver full;
    ASSERT_TRUE(SolveStaticGammaCg(model, *x, full, tol, 5000));
    const int n = full.last_iterations;
    ASSERT_GT(n, 5);
    const double res = worst_residual(full);
    EXPECT_LE(res, tol * (1 + 1e-3));
    EXPECT_NEAR(full.last_residual, res, 1e-3 * res);
    for (const int cap : {n - 1, n / 2, 1}) {
      StaticGammaSolver capped;
      capped.gamma = GammaField::Zero(9, model.num_nodes);
      EXPECT_FALSE(SolveStaticGammaCg(model, *x, capped, tol, cap)) << cap;
      EXPECT_EQ(capped.last_iterations, cap);
      EXPECT_GT(capped.last_residual, tol);
    }
  }
}

// lambda_min, from CG's coefficients, is the smallest eigenvalue of the block-Jacobi
// preconditioned operator (the generalised problem A v = lambda D v, D A's 3 x 3 diagonal
// blocks) on a cold solve to 1e-12, from above; the same on the compressed state.
TEST(StaticGamma, LambdaMinIsTheSmallestEigenvalueOfThePreconditionedOperator) {
  const IndefiniteState in;
  const MsmModel& model = in.s.model;
  const MsmState rest = AtRest(in.s);
  for (const Eigen::Matrix3Xd* x : {&in.st.x, &rest.x}) {
    const Eigen::MatrixXd a = ScaledOperator(model, *x, testing::SpringOperator::kPsdProjection);
    Eigen::MatrixXd d = Eigen::MatrixXd::Zero(a.rows(), a.cols());
    for (int i = 0; i < a.rows(); i += 3) d.block<3, 3>(i, i) = a.block<3, 3>(i, i);
    const Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> g(a, d);
    const double lambda = g.eigenvalues().minCoeff();
    StaticGammaSolver cg;
    ASSERT_TRUE(SolveStaticGammaCg(model, *x, cg, 1e-12, 5000));
    EXPECT_GT(cg.last_lambda_min, lambda * (1 - 1e-9));
    EXPECT_LT(cg.last_lambda_min, lambda * (1 + 1e-4));
    ASSERT_TRUE(SolveStaticGammaCg(model, *x, cg, 1e-12, 5000));
    EXPECT_LE(cg.last_iterations, 1);  // warm: (almost) nothing to see
  }
}

// The CG tests' states: settled (definite), every spring compressed to 60 % (the
// lattice shrunk about its centre: each spring's S has the eigenvalue 1 - l0/|d| = -2/3
// twice, the exact operator is indefinite, the projected one is solved), and
// in motion (nodes moved by different amounts: no symmetry left).
struct CgStates {
  MsmState st, pushed, moved;
};
CgStates MakeCgStates(const LatticeSetup& s) {
  CgStates c;
  c.st = MakeRestState(s.model);
  MsmScratch scratch(s.model);
  EXPECT_GT(testing::SettleByStepMsm(s.model, c.st, 1e-9, 200000, scratch), 0);
  c.pushed = c.st;
  const Eigen::Vector3d centre = c.st.x.rowwise().mean();
  c.pushed.x = (0.6 * (c.st.x.colwise() - centre)).colwise() + centre;
  c.moved = c.st;
  for (int i = 0; i < s.model.num_nodes; ++i)
    c.moved.x.col(i) += 1e-4 * Eigen::Vector3d(std::sin(1.3 * i), std::cos(0.7 * i), std::sin(0.3 * i + 1));
  return c;
}

// Two solvers' outcomes, diagnostics and solutions are the same bits.
bool SameSolve(const StaticGammaSolver& a, const StaticGammaSolver& b) {
  return a.last_negative_curvature == b.last_negative_curvature && (a.last_lambda_min == b.last_lambda_min || (std::isnan(a.last_lambda_min) && std::isnan(b.last_lambda_min))) &&
        
         a.last_compressed == b.last_compressed && a.last_min_stretch == b.last_min_stretch &&
         a.last_iterations == b.last_iterations && a.last_residual == b.last_residual && a.last_ok == b.last_ok &&
         0 == std::memcmp(a.gamma.data(), b.gamma.data(), sizeof(double) * a.gamma.size());
}

// The three columns are independent CGs: solving them on one thread (one shared spring
// pass) or two gives the same bits, cold and warm-started, on a definite and on a
// compressed state, and the same iteration counts; and the fast solve (the
// 4-lane spring pass where the CPU has AVX2, its two threads splitting the pass by
// nodes) gives the bits of the reference (an Eigen product per spring and column).
TEST(StaticGamma, CgIsBitIdenticalWhateverTheThreadsAndToTheReference) {
  if (!CpuHasAvx2())
    std::printf("no AVX2 on this CPU: the fast solve runs the reference pass here, so only the threads are compared\n");
  const LatticeSetup s = MakeSetup(true);
  const auto [st, pushed, moved] = MakeCgStates(s);
  using SolveFn = bool (*)(const MsmModel&, const Eigen::Matrix3Xd&, StaticGammaSolver&, double, int, int);
  struct Variant {
    const char* name;
    SolveFn solve;
    int threads;
  };
  const Variant variants[] = {{"reference, 1 thread", testing::SolveStaticGammaCgReference, 1},
                              {"reference, 2 threads", testing::SolveStaticGammaCgReference, 2},
                              {"fast, 1 thread", SolveStaticGammaCg, 1},
                              {"fast, 2 threads", SolveStaticGammaCg, 2}};
  const auto same = SameSolve;
  StaticGammaSolver solvers[4];
  int compressed = 0;
  for (const MsmState* state : {&st, &pushed, &moved, &st}) {
    for (int v = 0; v < 4; ++v) {
      ASSERT_TRUE(variants[v].solve(s.model, state->x, solvers[v], 1e-8, 5000, variants[v].threads))
          << variants[v].name;
      EXPECT_TRUE(same(solvers[0], solvers[v])) << variants[v].name;
    }
    compressed += solvers[0].last_compressed > 0;
    EXPECT_GT(solvers[0].last_iterations, 1);
  }
  EXPECT_GE(compressed, 1) << "the pushed state has compressed springs";
  // failed solves (too few iterations): the same outcome, diagnostics and kept solution
  for (int max_iter : {0, 3, 20}) {
    StaticGammaSolver failed[4];
    for (StaticGammaSolver& f : failed) {
      f.gamma = GammaField::Constant(9, s.model.num_nodes, 0.25);
      f.has_solution = true;
    }
    for (const MsmState* state : {&pushed, &st}) {
      for (int v = 0; v < 4; ++v) {
        EXPECT_FALSE(variants[v].solve(s.model, state->x, failed[v], 1e-12, max_iter, variants[v].threads))
            << max_iter << " " << variants[v].name;
        EXPECT_TRUE(same(failed[0], failed[v])) << max_iter << " " << variants[v].name;
      }
      EXPECT_EQ(failed[0].gamma(0, s.feature.nodes[0]), 0.25) << "a failed solve keeps the previous solution";
    }
  }
}

// A solve spread over calls (BeginStaticGammaCg, then ContinueStaticGammaCg with a
// budget of iterations per call) gives the bits of the whole solve (the reference pass,
// one thread) from the same x and warm start, on a settled, a compressed and a
// moved state, and when it fails; it ends at the same call whatever the threads, and that
// call is fixed by the iteration counts; x is copied at the start.
TEST(StaticGamma, SpreadSolveGivesTheWholeSolvesBitsAtAFixedCall) {
  const LatticeSetup s = MakeSetup(true);
  const auto [st, pushed, moved] = MakeCgStates(s);
  const auto same = SameSolve;
  for (int max_iter : {5000, 20}) {
    for (const int budget : {1, 7, 1000000}) {
      StaticGammaSolver whole, spread[2];  // the reference; 1 and 2 threads
      for (const MsmState* state : {&st, &pushed, &moved, &st}) {
        const bool ok = testing::SolveStaticGammaCgReference(s.model, state->x, whole, 1e-8, max_iter, 1);
        int calls[2] = {0, 0};
        for (int t = 0; t < 2; ++t) {
          Eigen::Matrix3Xd x = state->x;
          BeginStaticGammaCg(s.model, x, spread[t], 1e-8, max_iter, t + 1);
          x.setZero();  // copied
          EXPECT_TRUE(spread[t].solving());
          while (!ContinueStaticGammaCg(s.model, spread[t], budget)) ASSERT_LT(++calls[t], 100000);
          ++calls[t];
          EXPECT_FALSE(spread[t].solving());
          EXPECT_EQ(spread[t].last_ok, ok) << "budget " << budget << " max_iter " << max_iter;
          EXPECT_TRUE(same(whole, spread[t])) << "budget " << budget << " threads " << t + 1;
        }
        EXPECT_EQ(calls[0], calls[1]) << "the call the solve ends on";
        if (ok) {
          EXPECT_EQ(calls[0], std::max(1, (whole.last_iterations + budget - 1) / budget)) << budget;
        }
      }
    }
  }
  StaticGammaSolver idle;
  EXPECT_TRUE(ContinueStaticGammaCg(s.model, idle, 5)) << "nothing in flight";
}

}  // namespace
}  // namespace softservo

// The static equilibrium with the tool held, its derivative, and the plan on it.
#include "core/plan/static_equilibrium.h"
#include "core/plan/tool_plan.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>

#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

using ::testing::Contains;
using ::testing::HasSubstr;

// A straight chain of n springs along x: node 0 fixed, node n the tool. With the tool at
// p, every spring is the same vector d = (p - x_0) / n at equilibrium (then each free
// node's two springs cancel, whatever K), so x_i = x_0 + (i / n)(p - x_0), dx_i/dp =
// (i / n) I, and the springs' force on the tool is K alpha (-d), alpha = (|d| - l0) / |d|.
// (A straight chain at rest has no transverse stiffness: the solve starts stretched.)
MsmModel MakeChain(int n, double l0) {
  Eigen::Matrix3Xd nodes(3, n + 1);
  std::vector<std::array<int32_t, 2>> springs;
  for (int i = 0; i <= n; ++i) nodes.col(i) = Eigen::Vector3d(i * l0, 0, 0.05);
  for (int i = 0; i < n; ++i) springs.push_back({i, i + 1});
  MsmParams p;  // K = diag(30, 10, 30)
  p.table = false;
  return BuildMsmModelFromSprings(nodes, springs, Eigen::VectorXd::Constant(n + 1, 1e-6), p, {0}, {n}, true);
}

TEST(StaticEquilibrium, ChainHasItsClosedFormEquilibriumTangentAndForce) {
  const int n = 5;
  const double l0 = 0.01;
  const MsmModel m = MakeChain(n, l0);
  StaticEquilibrium eq(m);
  Eigen::Matrix3Xd x = m.rest_position;
  const Eigen::Vector3d x0 = m.rest_position.col(0);
  for (int i = 0; i <= n; ++i) x.col(i) = x0 + 1.2 * (m.rest_position.col(i) - x0);
  const Eigen::Vector3d p = x.col(n) + Eigen::Vector3d(0.012, 0.02, -0.015);
  const EquilibriumResult r = eq.Solve(p, x);
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_GT(r.load_steps, 1);  // 27 mm in steps of at most 5 mm
  for (int i = 0; i <= n; ++i)
    EXPECT_LT((x.col(i) - (x0 + (static_cast<double>(i) / n) * (p - x0))).norm(), 1e-11) << "node " << i;
  const EquilibriumTangent t = eq.Tangent(x);
  EXPECT_FALSE(t.clamped);
  for (int i = 1; i < n; ++i) {
    const Eigen::Matrix3d g = Eigen::Map<const Eigen::Matrix3d>(t.gamma.col(i).data());
    EXPECT_LT((g - (static_cast<double>(i) / n) * Eigen::Matrix3d::Identity()).norm(), 1e-9) << "node " << i;
  }
  const Eigen::Vector3d d = (p - x0) / n;
  const double alpha = (d.norm() - l0) / d.norm();
  const Eigen::Vector3d F = m.spring_k.col(0).cwiseProduct(-alpha * d);
  // (the solve stops at max |f| < 1e-10 N: positions within ~1e-11 m)
  EXPECT_LT((eq.ToolForce(x) - F).norm(), 1e-9);
  EXPECT_NEAR(MaxSpringStrain(m, x), (d.norm() - l0) / l0, 1e-9);
}

TEST(StaticEquilibrium, RefusesAModelWithoutExactlyOneTool) {
  auto l = testing::MakeLattice(3, 2, 2, 0.01);
  const MsmModel m = BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, MsmParams{}, {0}, {}, true);
  try {
    StaticEquilibrium eq(m);
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("expected exactly 1 manipulated node, got 0"));
  }
}

// A weighted 6 x 4 x 3 lattice on the table (its bottom pressing into it), x < eps fixed,
// the tool at the far top corner; feature in between.
struct Block {
  testing::Lattice l;
  MsmModel model;
  EmbeddedPoint feature;
};

Block MakeBlock(double weight_density = 200) {
  Block b;
  b.l = testing::MakeLattice(6, 4, 3, 0.01);
  MsmParams p;  // the paper's K = diag(30, 10, 30), D = 0.35
  p.table = true;
  p.weight_density = weight_density;
  b.model = BuildMsmModelFromSprings(b.l.nodes, b.l.springs, b.l.volume, p, NodesBelow(b.l.nodes, 0, 1e-9),
                                     {b.l.Index(5, 2, 2)});
  b.feature.nodes = {b.l.Index(3, 1, 2), b.l.Index(3, 2, 2), b.l.Index(2, 1, 1)};
  b.feature.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  return b;
}

Eigen::Vector3d FeatureAt(const Block& b, StaticEquilibrium& eq, const Eigen::Matrix3Xd& from, const Eigen::Vector3d& p,
                          Eigen::Vector3d* force = nullptr) {
  Eigen::Matrix3Xd x = from;
  const EquilibriumResult r = eq.Solve(p, x);
  EXPECT_TRUE(r.ok) << r.why;
  if (force) *force = eq.ToolForce(x);
  return b.feature.Position(x);
}

// the derivative of the feature's equilibrium position and of the tool force with respect
// to the tool, against central differences of the equilibrium solve; gamma^inf of every
// node against the sparse-LU oracle of III-A
TEST(StaticEquilibrium, TangentMatchesFiniteDifferencesOfTheSolve) {
  const Block b = MakeBlock();
  StaticEquilibrium eq(b.model);
  const int tool = eq.tool_node();
  Eigen::Matrix3Xd x = b.model.rest_position;
  // pressed down and sideways: weight, table contact and compressed springs under the tool
  const Eigen::Vector3d p = b.model.rest_position.col(tool) + Eigen::Vector3d(-0.006, 0.004, -0.008);
  ASSERT_TRUE(eq.Solve(p, x).ok);
  const EquilibriumTangent t = eq.Tangent(x);
  ASSERT_FALSE(t.clamped);
  const Eigen::Matrix3d J = b.feature.Gamma(t.gamma);
  const double h = 1e-6;
  Eigen::Matrix3d J_fd, G_fd;
  for (int c = 0; c < 3; ++c) {
    const Eigen::Vector3d e = h * Eigen::Vector3d::Unit(c);
    Eigen::Vector3d F_plus, F_minus;
    J_fd.col(c) = (FeatureAt(b, eq, x, p + e, &F_plus) - FeatureAt(b, eq, x, p - e, &F_minus)) / (2 * h);
    G_fd.col(c) = (F_plus - F_minus) / (2 * h);
  }
  EXPECT_LT((J - J_fd).norm(), 1e-6 * J.norm()) << "J\n" << J << "\nfd\n" << J_fd;
  EXPECT_LT((t.force_gradient - G_fd).norm(), 1e-6 * t.force_gradient.norm()) << t.force_gradient << "\n" << G_fd;
  const GammaField oracle = testing::StaticGamma(b.model, x);
  EXPECT_LT((t.gamma - oracle).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(StaticEquilibrium, RestStateOfAnUnweightedModelIsItsEquilibrium) {
  const Block b = MakeBlock(0);
  StaticEquilibrium eq(b.model);
  Eigen::Matrix3Xd x = b.model.rest_position;
  const EquilibriumResult r = eq.Solve(x.col(eq.tool_node()), x);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.newton_iterations, 0);
  EXPECT_EQ(x, b.model.rest_position);
}

// ---------------------------------------------------------------- the constrained step

TEST(ConstrainedStep, UnconstrainedIsTheDampedLeastSquaresStep) {
  Eigen::Matrix3d A;
  A << 2, 0.5, 0, 0, 1, 0.2, 0.1, 0, 0.5;
  const Eigen::Vector3d r(0.3, -0.2, 0.1);
  const double mu = 0.01;
  const Eigen::Vector3d expected = -(A.transpose() * A + mu * Eigen::Matrix3d::Identity()).ldlt().solve(A.transpose() * r);
  const Eigen::Vector3d dp = ConstrainedStep(A, r, mu, Eigen::Matrix<double, Eigen::Dynamic, 3>(0, 3), Eigen::VectorXd(0));
  EXPECT_LT((dp - expected).norm(), 1e-14);
}

TEST(ConstrainedStep, ABoundCutsTheStepAndIsActive) {
  // A = I: the step wants -r = (1, 2, -3); z >= -1 holds it at -1, the others free
  const Eigen::Vector3d r(-1, -2, 3);
  Eigen::Matrix<double, Eigen::Dynamic, 3> C(2, 3);
  Eigen::VectorXd d(2);
  C << 0, 0, -1, 1, 0, 0;
  d << 1, 5;
  std::vector<int> active;
  const Eigen::Vector3d dp = ConstrainedStep(Eigen::Matrix3d::Identity(), r, 0.0, C, d, &active);
  EXPECT_LT((dp - Eigen::Vector3d(1, 2, -1)).norm(), 1e-14);
  EXPECT_EQ(active, std::vector<int>{0});
}

// ---------------------------------------------------------------- the plan

PlanTask TaskFor(const Block& b, const Eigen::Vector3d& desired) {
  PlanTask task;
  task.feature = b.feature;
  task.desired = desired;
  return task;
}

// a desired point made by moving the tool by a known amount: reachable by construction
TEST(ToolPlan, ReachesADesiredPointMadeByAKnownToolDisplacement) {
  const Block b = MakeBlock();
  StaticEquilibrium eq(b.model);
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  ASSERT_TRUE(eq.Solve(x0.col(eq.tool_node()), x0).ok);  // settled under its weight
  const Eigen::Vector3d p0 = x0.col(eq.tool_node());
  const Eigen::Vector3d p_known = p0 + Eigen::Vector3d(-0.008, 0.006, 0.01);
  Eigen::Vector3d F_known;
  const Eigen::Vector3d desired = FeatureAt(b, eq, x0, p_known, &F_known);
  const ToolPlan plan = PlanToolDisplacement(b.model, x0, TaskFor(b, desired));
  ASSERT_TRUE(plan.solved) << plan.reason;
  EXPECT_TRUE(plan.feasible) << plan.reason;
  EXPECT_LT(plan.residual, 1e-6);
  EXPECT_THAT(plan.reason, HasSubstr("within the 1.000 mm band"));
  EXPECT_TRUE(plan.binding.empty());
  EXPECT_LT((plan.tool_end - p_known).norm(), 1e-4);  // gamma^inf_f is well conditioned here
  EXPECT_LT((plan.tool_force - F_known).norm(), 1e-2 * F_known.norm());
  EXPECT_GE(plan.path_length, (plan.tool_end - plan.tool_start).norm() - 1e-12);
  EXPECT_EQ(plan.path.front(), plan.tool_start);
  EXPECT_EQ(plan.path.back(), plan.tool_end);
  EXPECT_GT(plan.sigma_min, 0);
}

TEST(ToolPlan, ATargetBelowTheTableTopIsInfeasibleWithTheFloorBinding) {
  const Block b = MakeBlock();
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  PlanTask task = TaskFor(b, b.feature.Position(x0) + Eigen::Vector3d(0, 0, -0.04));  // 20 mm below the table top
  task.workspace.floor_z = 0.012;
  const ToolPlan plan = PlanToolDisplacement(b.model, x0, task);
  ASSERT_TRUE(plan.solved) << plan.reason;
  EXPECT_FALSE(plan.feasible);
  EXPECT_THAT(plan.binding, Contains("floor"));
  EXPECT_NEAR(plan.tool_end.z(), 0.012, 1e-9);
  EXPECT_GT(plan.residual, 0.01);
  EXPECT_THAT(plan.reason, HasSubstr("> the 1.000 mm band: the tool on its floor (z = 12.000 mm)"));
}

TEST(ToolPlan, ATargetNeedingMoreThanTheForceLimitIsInfeasibleWithTheForceBinding) {
  const Block b = MakeBlock();
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  PlanTask task = TaskFor(b, b.feature.Position(x0) + Eigen::Vector3d(0.01, 0, 0));
  const ToolPlan free_plan = PlanToolDisplacement(b.model, x0, task);
  ASSERT_TRUE(free_plan.feasible) << free_plan.reason;
  task.force_limit = 0.3 * free_plan.tool_force.norm();
  const ToolPlan plan = PlanToolDisplacement(b.model, x0, task);
  ASSERT_TRUE(plan.solved) << plan.reason;
  EXPECT_FALSE(plan.feasible);
  EXPECT_THAT(plan.binding, Contains("force_limit"));
  EXPECT_LE(plan.tool_force.norm(), task.force_limit * 1.001);
  EXPECT_GT(plan.tool_force.norm(), task.force_limit * 0.999);
  EXPECT_THAT(plan.reason, HasSubstr("the tool force at the"));
}

// beside the clamp: a feature next to the fixed side barely follows the tool; moving it
// 20 mm needs the tool far beyond a box around the object
TEST(ToolPlan, AFeatureBesideTheClampIsInfeasibleWithTheBoxBinding) {
  Block b = MakeBlock();
  b.feature.nodes = {b.l.Index(1, 1, 2), b.l.Index(1, 2, 2), b.l.Index(1, 1, 1)};
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  PlanTask task = TaskFor(b, b.feature.Position(x0) + Eigen::Vector3d(0, 0.02, 0));
  task.workspace.box_min = Eigen::Vector3d(-0.01, -0.01, 0.0);
  task.workspace.box_max = Eigen::Vector3d(0.06, 0.04, 0.04);
  const ToolPlan plan = PlanToolDisplacement(b.model, x0, task);
  ASSERT_TRUE(plan.solved) << plan.reason;
  EXPECT_FALSE(plan.feasible);
  EXPECT_THAT(plan.binding, Contains("box_max_y"));
  EXPECT_NEAR(plan.tool_end.y(), 0.04, 1e-9);
  EXPECT_THAT(plan.reason, HasSubstr("the tool on its workspace box (box_max_y)"));
}

}  // namespace
}  // namespace softservo

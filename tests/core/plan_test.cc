// The static equilibrium with the tool held, its derivative, and the plan on it; the
// energy path (docs/plan.md) against finite differences and against the direct LDL^T path.
#include "core/plan/energy_equilibrium.h"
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

// ---------------------------------------------------------------- the energy (docs/plan.md)

// The block off equilibrium: every free node moved (bottom nodes into the table), the tool
// pressed down and sideways: stretched and compressed springs, the table's penalty active.
Eigen::Matrix3Xd Disturbed(const Block& b) {
  Eigen::Matrix3Xd x = b.model.rest_position;
  for (int i = 0; i < b.model.num_nodes; ++i) {
    if (b.model.kind[i] != NodeKind::kFree) continue;
    const Eigen::Vector3d r = b.model.rest_position.col(i);
    x.col(i) += Eigen::Vector3d(0.002 * std::sin(97 * r.x() + 13 * r.z()), 0.0015 * std::cos(71 * r.y() + 7 * r.x()),
                                -0.001 - 0.002 * std::sin(53 * r.y() + 0.3));
  }
  x.col(b.model.manipulated[0]) += Eigen::Vector3d(-0.006, 0.004, -0.008);
  return x;
}

Eigen::Matrix3Xd SomeDirection(const MsmModel& m) {
  Eigen::Matrix3Xd v = Eigen::Matrix3Xd::Zero(3, m.num_nodes);
  for (int i = 0; i < m.num_nodes; ++i)
    if (m.kind[i] == NodeKind::kFree) v.col(i) = Eigen::Vector3d(std::sin(1.0 + i), std::cos(2.0 * i), std::sin(0.5 * i));
  return v;
}

// (P2)-(P3): the gradient is -K^-1 times the force residual, and the derivative of (P1)
TEST(EnergyEquilibrium, GradientIsTheScaledForceResidualAndTheEnergysDerivative) {
  const Block b = MakeBlock();
  EnergyEquilibrium energy(b.model);
  const Eigen::Matrix3Xd x = Disturbed(b);
  int pressing = 0;
  for (int i = 0; i < b.model.num_nodes; ++i) pressing += b.model.kind[i] == NodeKind::kFree && x(2, i) < 0;
  ASSERT_GT(pressing, 5);  // the table's penalty is in the test
  for (double weight_scale : {1.0, 0.5}) {
    Eigen::Matrix3Xd g, f(3, b.model.num_nodes);
    energy.Gradient(x, g, weight_scale);
    ComputeForces(b.model, x, Eigen::Matrix3Xd::Zero(3, b.model.num_nodes), nullptr, f);
    double worst_force = 0;
    for (int i = 0; i < b.model.num_nodes; ++i) {
      if (b.model.kind[i] != NodeKind::kFree) {
        EXPECT_EQ(g.col(i), Eigen::Vector3d::Zero());
        continue;
      }
      const Eigen::Vector3d fi = f.col(i) + (weight_scale - 1) * b.model.weight.col(i);
      worst_force = std::max(worst_force, fi.cwiseAbs().maxCoeff());
      EXPECT_LT((g.col(i) + fi.cwiseQuotient(b.model.spring_k.col(0))).norm(), 1e-15) << "node " << i;
    }
    EXPECT_EQ(energy.MaxFreeForce(x, weight_scale), worst_force);
    const double h = 1e-7;
    for (int i = 0; i < b.model.num_nodes; i += 5) {
      if (b.model.kind[i] != NodeKind::kFree) continue;
      for (int c = 0; c < 3; ++c) {
        Eigen::Matrix3Xd xp = x, xm = x;
        xp(c, i) += h;
        xm(c, i) -= h;
        const double fd = (energy.Energy(xp, weight_scale) - energy.Energy(xm, weight_scale)) / (2 * h);
        EXPECT_NEAR(fd, g(c, i), 1e-8 * g.cwiseAbs().maxCoeff()) << "node " << i << " axis " << c;
      }
    }
  }
}

// (P8): the change of E summed term by term is the difference of energies where that is
// accurate, and still the first-order change g.delta where the difference is only rounding
TEST(EnergyEquilibrium, EnergyChangeIsExactWhereTheDifferenceOfEnergiesIsNot) {
  const Block b = MakeBlock();
  EnergyEquilibrium energy(b.model);
  const Eigen::Matrix3Xd x = Disturbed(b);
  const Eigen::Matrix3Xd v = 1e-3 * SomeDirection(b.model);
  for (double t : {1.0, 0.3}) {
    const double change = energy.EnergyChange(x, v, t);
    const double difference = energy.Energy(x + t * v) - energy.Energy(x);
    EXPECT_NEAR(change, difference, 1e-10 * std::abs(difference)) << "t " << t;
  }
  Eigen::Matrix3Xd g;
  energy.Gradient(x, g);
  const double t = 1e-10;  // a step of 1e-13 m: second-order terms ~1e-26, rounding of E ~1e-21
  const double first_order = t * (g.array() * v.array()).sum();
  EXPECT_NEAR(energy.EnergyChange(x, v, t), first_order, 1e-6 * std::abs(first_order));
}

// (P4): Hessian-vector products against central differences of the gradient
TEST(EnergyEquilibrium, HessianProductsMatchDifferencesOfGradients) {
  const Block b = MakeBlock();
  EnergyEquilibrium energy(b.model);
  const Eigen::Matrix3Xd x = Disturbed(b);
  const Eigen::Matrix3Xd v = SomeDirection(b.model);
  Eigen::Matrix3Xd hv, gp, gm;
  energy.HessianProduct(x, v, hv);
  const double h = 1e-7;
  energy.Gradient(x + h * v, gp);
  energy.Gradient(x - h * v, gm);
  const Eigen::Matrix3Xd fd = (gp - gm) / (2 * h);
  EXPECT_LT((hv - fd).norm(), 1e-6 * hv.norm()) << (hv - fd).cwiseAbs().maxCoeff();
  for (int i = 0; i < b.model.num_nodes; ++i)
    if (b.model.kind[i] != NodeKind::kFree) {
      EXPECT_EQ(hv.col(i), Eigen::Vector3d::Zero());
    }
}

TEST(EnergyEquilibrium, RefusesAModelWithoutAnEnergy) {
  Block b = MakeBlock();
  b.model.spring_k.col(3) *= 2;
  EXPECT_FALSE(EnergyEquilibrium::Applies(b.model));
  try {
    EnergyEquilibrium e(b.model);
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("spring 3's K differs from spring 0's"));
  }
}

TEST(EnergyEquilibrium, ChainHasItsClosedFormEquilibrium) {
  const int n = 5;
  const double l0 = 0.01;
  const MsmModel m = MakeChain(n, l0);
  EnergyEquilibrium energy(m);
  Eigen::Matrix3Xd x = m.rest_position;
  const Eigen::Vector3d x0 = m.rest_position.col(0);
  for (int i = 0; i <= n; ++i) x.col(i) = x0 + 1.2 * (m.rest_position.col(i) - x0);
  const Eigen::Vector3d p = x.col(n) + Eigen::Vector3d(0.012, 0.02, -0.015);
  x.col(n) = p;
  const NewtonCgResult r = energy.Solve(x);
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_LT(r.max_force_n, 1e-10);
  for (int i = 0; i <= n; ++i)
    EXPECT_LT((x.col(i) - (x0 + (static_cast<double>(i) / n) * (p - x0))).norm(), 1e-11) << "node " << i;
}

// Two springs end to end, the tool pushed to half their length: the straight line is an
// equilibrium (unstable: both springs compressed to half, S indefinite across them) and
// the stable ones are the bent states with both springs at rest length. Newton on E with
// its line search leaves the straight line from a start 0.1 mm off it; Newton on |f| = 0
// with the exact tangent goes to the straight line, the nearest stationary point.
TEST(EnergyEquilibrium, NewtonOnTheEnergyLeavesAnUnstableEquilibrium) {
  const double l0 = 0.01;
  Eigen::Matrix3Xd nodes(3, 3);
  nodes << 0, l0, 2 * l0, 0, 0, 0, 0.05, 0.05, 0.05;
  MsmParams params;
  params.table = false;
  const MsmModel m =
      BuildMsmModelFromSprings(nodes, {{0, 1}, {1, 2}}, Eigen::VectorXd::Constant(3, 1e-6), params, {0}, {2}, true);
  Eigen::Matrix3Xd start = nodes;
  start.col(1) = Eigen::Vector3d(0.5 * l0, 1e-4, 0.05);
  start.col(2) = Eigen::Vector3d(l0, 0, 0.05);
  Eigen::Matrix3Xd x = start;
  EnergyEquilibrium energy(m);
  const NewtonCgResult r = energy.Solve(x);
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_NEAR((x.col(1) - x.col(0)).norm(), l0, 1e-11);
  EXPECT_NEAR((x.col(2) - x.col(1)).norm(), l0, 1e-11);
  EXPECT_GT(r.energy_decrease, 0);
  EXPECT_LT(energy.Energy(x), 1e-20);
  Eigen::Matrix3Xd x_direct = start;
  StaticEquilibrium direct(m);
  ASSERT_TRUE(direct.Solve(start.col(2), x_direct).ok);
  EXPECT_LT(std::abs(x_direct(1, 1)), 1e-9) << "the direct path's Newton found the bent state";
}

// the same equilibria as the direct path (LDL^T Newton with load steps), to the force tolerance
TEST(EnergyEquilibrium, SolvesTheDirectPathsEquilibria) {
  const Block b = MakeBlock();
  EnergyEquilibrium energy(b.model);
  StaticEquilibrium direct(b.model);
  const int tool = direct.tool_node();
  const Eigen::Vector3d rest_tool = b.model.rest_position.col(tool);
  for (const Eigen::Vector3d& move : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(-0.006, 0.004, -0.008),
                                      Eigen::Vector3d(0.004, -0.003, 0.012)}) {
    Eigen::Matrix3Xd x_direct = b.model.rest_position, x_energy = b.model.rest_position;
    ASSERT_TRUE(direct.Solve(rest_tool + move, x_direct).ok);
    x_energy.col(tool) = rest_tool + move;
    const NewtonCgResult r = energy.Solve(x_energy);
    ASSERT_TRUE(r.ok) << r.why;
    EXPECT_LT(r.max_force_n, 1e-10);
    EXPECT_LT(direct.MaxFreeForce(x_energy), 1e-10);
    EXPECT_LT((x_energy - x_direct).cwiseAbs().maxCoeff(), 1e-9) << "move " << move.transpose();
    EXPECT_GT(r.cg_iterations, r.newton_iterations);  // the CG ran
  }
}

// ---------------------------------------------------------------- the plan: fast path against the direct one

PlanOptions WithSolver(PlanSolver solver) {
  PlanOptions o;
  o.solver = solver;
  return o;
}

// the two paths' plans: the same answer (docs/plan.md), gamma of both within 1e-9 of the
// sparse-LU oracle of the projected operator
// Work bounds of the fast path (about 1.5 x what it takes): trials, Newton steps, CG
// iterations of the Newton steps.
struct Work {
  int trials, newton, cg;
};

void ExpectSamePlan(const MsmModel& m, const ToolPlan& direct, const ToolPlan& fast, const Work& bound) {
  ASSERT_EQ(direct.solver, PlanSolver::kDirect);
  ASSERT_EQ(fast.solver, PlanSolver::kNewtonCg);
  EXPECT_TRUE(direct.solved && fast.solved) << direct.reason << " | " << fast.reason;
  EXPECT_TRUE(direct.converged && fast.converged) << direct.stopped_by << " | " << fast.stopped_by;
  EXPECT_EQ(fast.feasible, direct.feasible);
  EXPECT_EQ(fast.binding, direct.binding);
  EXPECT_LT((fast.tool_end - direct.tool_end).norm(), 1e-6);
  EXPECT_NEAR(fast.residual, direct.residual, 1e-6);
  EXPECT_NEAR(fast.tool_force.norm(), direct.tool_force.norm(), 1e-4 * direct.tool_force.norm());
  EXPECT_NEAR(fast.sigma_min / fast.sigma_max, direct.sigma_min / direct.sigma_max,
              1e-4 * direct.sigma_min / direct.sigma_max);
  EXPECT_LT(fast.force_residual, 1e-10);
  EXPECT_LT(direct.force_residual, 1e-10);
  const GammaField oracle = testing::StaticGamma(m, fast.x, testing::SpringOperator::kPsdProjection);
  EXPECT_LT((fast.gamma - oracle).cwiseAbs().maxCoeff(), 1e-9);
  const GammaField oracle_direct = testing::StaticGamma(m, direct.x, testing::SpringOperator::kPsdProjection);
  EXPECT_LT((direct.gamma - oracle_direct).cwiseAbs().maxCoeff(), 1e-9);
  // the work each path counts
  EXPECT_EQ(fast.factorisations, 0);
  EXPECT_EQ(direct.cg_iterations, 0);
  EXPECT_GT(fast.cg_iterations, 0);
  EXPECT_GT(direct.factorisations, 0);
  EXPECT_EQ(fast.tangents, fast.accepted + 1);
  EXPECT_LE(fast.iterations, bound.trials);
  EXPECT_LE(fast.newton_iterations, bound.newton);
  EXPECT_LE(fast.cg_iterations, bound.cg);
  std::printf("work: %d/%d trials, Newton %d/%d, CG %d (tangent %d), factorisations %d, subdivided %d, largest %.2f mm\n",
              fast.iterations, direct.iterations, fast.newton_iterations, direct.newton_iterations, fast.cg_iterations,
              fast.tangent_cg_iterations, direct.factorisations, fast.subdivisions, 1e3 * fast.largest_increment);
}

struct PlanPair {
  ToolPlan direct, fast;
};
PlanPair BothPaths(const MsmModel& m, const Eigen::Matrix3Xd& x0, const PlanTask& task, PlanOptions o = {}) {
  PlanPair p;
  o.solver = PlanSolver::kDirect;
  p.direct = PlanToolDisplacement(m, x0, task, o);
  o.solver = PlanSolver::kNewtonCg;
  p.fast = PlanToolDisplacement(m, x0, task, o);
  return p;
}

TEST(PlanPaths, AgreeOnAReachableTarget) {
  const Block b = MakeBlock();
  StaticEquilibrium eq(b.model);
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  ASSERT_TRUE(eq.Solve(x0.col(eq.tool_node()), x0).ok);
  const Eigen::Vector3d desired = FeatureAt(b, eq, x0, x0.col(eq.tool_node()) + Eigen::Vector3d(-0.008, 0.006, 0.01));
  const PlanPair p = BothPaths(b.model, b.model.rest_position, TaskFor(b, desired));
  ExpectSamePlan(b.model, p.direct, p.fast, {8, 45, 800});
  EXPECT_TRUE(p.fast.feasible);
  EXPECT_EQ(p.fast.solver, PlanToolDisplacement(b.model, x0, TaskFor(b, desired)).solver);  // kAuto: the fast path
  // one equilibrium per trial: the first trial's whole 5 mm step solved in one jump, none subdivided
  EXPECT_EQ(p.fast.subdivisions, 0);
  EXPECT_GE(p.fast.largest_increment, 0.005 - 1e-12);
  EXPECT_LE(p.fast.iterations, 12);
  EXPECT_LE(p.fast.newton_iterations, 6 * (p.fast.iterations + 1));
}

TEST(PlanPaths, AgreeWithTheFloorBinding) {
  const Block b = MakeBlock();
  PlanTask task = TaskFor(b, b.feature.Position(b.model.rest_position) + Eigen::Vector3d(0, 0, -0.04));
  task.workspace.floor_z = 0.012;
  const PlanPair p = BothPaths(b.model, b.model.rest_position, task);
  ExpectSamePlan(b.model, p.direct, p.fast, {20, 95, 1200});
  EXPECT_THAT(p.fast.binding, Contains("floor"));
  EXPECT_THAT(p.fast.stopped_by, ::testing::AnyOf("decrease", "radius"));
}

TEST(PlanPaths, AgreeWithTheForceLimitBinding) {
  const Block b = MakeBlock();
  PlanTask task = TaskFor(b, b.feature.Position(b.model.rest_position) + Eigen::Vector3d(0.01, 0, 0));
  const ToolPlan free_plan = PlanToolDisplacement(b.model, b.model.rest_position, task);
  ASSERT_TRUE(free_plan.feasible);
  task.force_limit = 0.3 * free_plan.tool_force.norm();
  const PlanPair p = BothPaths(b.model, b.model.rest_position, task);
  ExpectSamePlan(b.model, p.direct, p.fast, {50, 260, 3700});
  EXPECT_THAT(p.fast.binding, Contains("force_limit"));
}

TEST(PlanPaths, AgreeWithTheBoxBinding) {
  Block b = MakeBlock();
  b.feature.nodes = {b.l.Index(1, 1, 2), b.l.Index(1, 2, 2), b.l.Index(1, 1, 1)};
  PlanTask task = TaskFor(b, b.feature.Position(b.model.rest_position) + Eigen::Vector3d(0, 0.02, 0));
  task.workspace.box_min = Eigen::Vector3d(-0.01, -0.01, 0.0);
  task.workspace.box_max = Eigen::Vector3d(0.06, 0.04, 0.04);
  const PlanPair p = BothPaths(b.model, b.model.rest_position, task);
  ExpectSamePlan(b.model, p.direct, p.fast, {23, 115, 1850});
  EXPECT_THAT(p.fast.binding, Contains("box_max_y"));
}

// a larger lattice (14 x 8 x 5, 560 nodes), weighted, on the table, a target 12 mm off
TEST(PlanPaths, AgreeOnALattice) {
  const testing::Lattice l = testing::MakeLattice(14, 8, 5, 0.008);
  MsmParams params;
  params.table = true;
  params.weight_density = 150;
  const MsmModel m = BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, params, NodesBelow(l.nodes, 0, 1e-9),
                                              {l.Index(13, 4, 4)});
  PlanTask task;
  task.feature.nodes = {l.Index(8, 3, 4), l.Index(8, 4, 4), l.Index(7, 4, 3)};
  task.feature.weights = Eigen::Vector3d(0.4, 0.4, 0.2);
  task.desired = task.feature.Position(m.rest_position) + Eigen::Vector3d(-0.004, 0.008, 0.006);
  const PlanPair p = BothPaths(m, m.rest_position, task);
  ExpectSamePlan(m, p.direct, p.fast, {11, 70, 2900});
  EXPECT_TRUE(p.fast.feasible) << p.fast.reason;
}

// a move whose single jump fails (Newton capped at 6 steps, a 20 mm first radius): the
// trial is subdivided, each half predicted from the last equilibrium, and the plan is the
// direct path's
TEST(PlanPaths, AMoveWhoseSingleJumpFailsIsSubdivided) {
  const Block b = MakeBlock();
  StaticEquilibrium eq(b.model);
  Eigen::Matrix3Xd x0 = b.model.rest_position;
  ASSERT_TRUE(eq.Solve(x0.col(eq.tool_node()), x0).ok);
  const Eigen::Vector3d desired = FeatureAt(b, eq, x0, x0.col(eq.tool_node()) + Eigen::Vector3d(-0.008, 0.006, 0.01));
  PlanOptions o;
  o.initial_radius = 0.02;
  o.newton.max_newton_iterations = 6;
  const PlanPair p = BothPaths(b.model, x0, TaskFor(b, desired), o);
  ExpectSamePlan(b.model, p.direct, p.fast, {8, 80, 1600});
  EXPECT_GT(p.fast.subdivisions, 0);
  EXPECT_LT(p.fast.largest_increment, (p.fast.path[1] - p.fast.path[0]).norm());
  // without the cap the same first step is one equilibrium
  o.newton.max_newton_iterations = 60;
  o.solver = PlanSolver::kNewtonCg;
  const ToolPlan uncapped = PlanToolDisplacement(b.model, x0, TaskFor(b, desired), o);
  EXPECT_EQ(uncapped.subdivisions, 0);
  EXPECT_GE(uncapped.largest_increment, (uncapped.path[1] - uncapped.path[0]).norm());
}

// the budget: the caller's stop ends the plan with the best point so far, not converged
TEST(PlanPaths, TheBudgetEndsThePlanNotConvergedWithTheBestPointSoFar) {
  const Block b = MakeBlock();
  const PlanTask task = TaskFor(b, b.feature.Position(b.model.rest_position) + Eigen::Vector3d(0.01, 0, 0));
  const ToolPlan full = PlanToolDisplacement(b.model, b.model.rest_position, task);
  ASSERT_TRUE(full.converged);
  ASSERT_GT(full.accepted, 2);
  for (PlanSolver solver : {PlanSolver::kNewtonCg, PlanSolver::kDirect}) {
    int calls = 0, trials = 0;
    PlanOptions o = WithSolver(solver);
    int stop_after = -1;
    o.progress = [&](const PlanProgress& pr) {
      ++trials;
      EXPECT_EQ(pr.trial, trials);
      if (pr.trial == 2) stop_after = calls;  // stop at the next question after the second trial
    };
    o.stop = [&] {
      ++calls;
      return stop_after >= 0 && calls > stop_after;
    };
    const ToolPlan plan = PlanToolDisplacement(b.model, b.model.rest_position, task, o);
    EXPECT_TRUE(plan.solved);
    EXPECT_FALSE(plan.converged);
    EXPECT_EQ(plan.stopped_by, "budget");
    EXPECT_EQ(plan.iterations, 2);
    EXPECT_THAT(plan.reason, HasSubstr("(not converged: budget)"));
    EXPECT_EQ(plan.tool_end, plan.path.back());
    EXPECT_LT(plan.residual, plan.initial_error);
    EXPECT_GT(plan.residual, full.residual);
  }
}

// the start solve ramps the weight only when the whole solve fails: uncapped, one solve
// from rest settles the weighted block (6 Newton steps here) at the direct path's
// equilibrium, with no ramp; with Newton capped at 5 the whole solve fails and the start
// tries the weight in 4 and then 16 parts (each first part from rest needs 6 steps too, so
// each stops at its first part: 5 + 5 + 5 steps) before it reports the failure.
// (Newton's quadratic convergence makes its step count nearly independent of the weight:
// no cap lets the parts succeed where the whole fails on this block.)
TEST(PlanPaths, TheStartSolveRampsTheWeightOnlyWhenItMust) {
  const Block b = MakeBlock(400);
  PlanTask task = TaskFor(b, b.feature.Position(b.model.rest_position));
  PlanOptions o = WithSolver(PlanSolver::kDirect);
  o.max_iterations = 0;  // no trial: the start alone
  const ToolPlan direct = PlanToolDisplacement(b.model, b.model.rest_position, task, o);
  o.solver = PlanSolver::kNewtonCg;
  const ToolPlan whole = PlanToolDisplacement(b.model, b.model.rest_position, task, o);
  ASSERT_TRUE(direct.solved && whole.solved) << whole.reason;
  EXPECT_EQ(whole.newton_iterations, 6);  // one solve, no ramp
  EXPECT_LT((whole.feature_start - direct.feature_start).norm(), 1e-9);
  o.newton.max_newton_iterations = 5;
  const ToolPlan capped = PlanToolDisplacement(b.model, b.model.rest_position, task, o);
  EXPECT_FALSE(capped.solved);
  EXPECT_EQ(capped.newton_iterations, 3 * 5);  // the whole, then the first of 4 parts, then the first of 16
  EXPECT_THAT(capped.reason, HasSubstr("Newton did not converge in 5 steps"));
}

// springs with different K have no energy: the plan takes the direct path
TEST(PlanPaths, NonUniformStiffnessTakesTheDirectPath) {
  Block b = MakeBlock();
  b.model.spring_k.col(0) *= 1.5;
  const ToolPlan plan =
      PlanToolDisplacement(b.model, b.model.rest_position, TaskFor(b, b.feature.Position(b.model.rest_position)));
  EXPECT_EQ(plan.solver, PlanSolver::kDirect);
  EXPECT_TRUE(plan.solved) << plan.reason;
  EXPECT_EQ(plan.cg_iterations, 0);
  EXPECT_THROW(PlanToolDisplacement(b.model, b.model.rest_position, TaskFor(b, Eigen::Vector3d::Zero()),
                                    WithSolver(PlanSolver::kNewtonCg)),
               std::invalid_argument);
}

}  // namespace
}  // namespace softservo

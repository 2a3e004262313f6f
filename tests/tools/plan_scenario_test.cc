// The plan of the paper's L-F case at 2059 coarse nodes (docs/plan.md).
//
// LfAt2059NodesOnTheFastPath: the fast path (Newton on the energy, CG) converges to a
// feasible plan, its final equilibrium to 1e-10 N, its gamma within 1e-9 of the sparse-LU
// oracle of the same operator (P(S)), and its work stays bounded (counts, not times).
//
// DISABLED_LfAt2059NodesTheFastPathGivesTheDirectPathsAnswer: the same against the direct
// path (sparse LDL^T Newton with load steps). It takes ~9 min (the direct path's
// factorisations) and, measured, does not hold on this case: both converge to feasible
// plans to 1e-10 N, but at different equilibria (|F| 0.414 N fast, 0.362 N direct;
// sigma_min/sigma_max 0.338 against 0.342): the plan moves the tool ~114 mm with springs
// strained 70 %, where the model has more than one equilibrium for a tool position and the
// two globalisations (a predicted jump to a minimum of E; load steps of 2.5 mm on |f|)
// follow different ones. Run it with --gtest_also_run_disabled_tests.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "tests/support/model_oracles.h"
#include "io/json_reader.h"
#include "tools/plan_scenario.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

Scenario LfAt2059() {
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/L-F-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  io::ApplyOverrides(doc, {"/coarse/nodes=2059", "/truth/nodes=4000"});
  return ParseScenario(doc, file, nullptr);
}

// gamma of a plan's end against the sparse-LU oracle of the same operator (the model
// rebuilt as PlanScenario builds it)
double GammaErrorAgainstTheOracle(const Scenario& s, const ToolPlan& plan) {
  const CoarseTask coarse = BuildCoarseTask(ScenarioTask(s), CoarseMesh(s, DefaultCacheDir(), nullptr, {}));
  const GammaField oracle = testing::StaticGamma(*coarse.model, plan.x, testing::SpringOperator::kPsdProjection);
  return (plan.gamma - oracle).cwiseAbs().maxCoeff();
}

TEST(PlanScenario, LfAt2059NodesOnTheFastPath) {
  const Scenario s = LfAt2059();
  const ScenarioPlan fast = PlanScenario(s, DefaultCacheDir());
  const ToolPlan& f = fast.plan;
  std::printf("fast: %s, %d trials, %d Newton, %d CG, %d tangent CG, %d subdivided, %.2f s\n", f.reason.c_str(),
              f.iterations, f.newton_iterations, f.cg_iterations, f.tangent_cg_iterations, f.subdivisions,
              fast.seconds);
  ASSERT_TRUE(f.solved) << f.reason;
  EXPECT_EQ(f.solver, PlanSolver::kNewtonCg);
  EXPECT_TRUE(f.converged) << f.stopped_by;
  EXPECT_TRUE(f.feasible) << f.reason;
  EXPECT_LT(f.force_residual, 1e-10);
  EXPECT_LT(GammaErrorAgainstTheOracle(s, f), 1e-9);
  // the work (measured: 14 trials, 440 Newton steps, 16461 CG iterations, 1 subdivided)
  EXPECT_EQ(f.factorisations, 0);
  EXPECT_LE(f.iterations, 21);
  EXPECT_LE(f.newton_iterations, 660);
  EXPECT_LE(f.cg_iterations, 25000);
  EXPECT_LE(f.subdivisions, 2);
}

TEST(PlanScenario, DISABLED_LfAt2059NodesTheFastPathGivesTheDirectPathsAnswer) {
  const Scenario s = LfAt2059();
  PlanOptions o;
  o.solver = PlanSolver::kNewtonCg;
  const ScenarioPlan fast = PlanScenario(s, DefaultCacheDir(), {}, o);
  o.solver = PlanSolver::kDirect;
  const ScenarioPlan direct = PlanScenario(s, DefaultCacheDir(), {}, o);
  const ToolPlan& f = fast.plan;
  const ToolPlan& d = direct.plan;
  std::printf("fast: %s, %d trials, %d Newton, %d CG, %d tangent CG, %.2f s | direct: %d trials, %d Newton, %d "
              "factorisations, %.2f s\n",
              f.reason.c_str(), f.iterations, f.newton_iterations, f.cg_iterations, f.tangent_cg_iterations,
              fast.seconds, d.iterations, d.newton_iterations, d.factorisations, direct.seconds);
  ASSERT_TRUE(f.solved && d.solved) << f.reason << " | " << d.reason;
  EXPECT_TRUE(f.converged && d.converged) << f.stopped_by << " | " << d.stopped_by;
  EXPECT_EQ(f.feasible, d.feasible);
  EXPECT_EQ(f.binding, d.binding);
  EXPECT_LT((f.tool_end - d.tool_end).norm(), 1e-6);
  EXPECT_NEAR(f.residual, d.residual, 1e-6);
  EXPECT_NEAR(f.tool_force.norm(), d.tool_force.norm(), 1e-4 * d.tool_force.norm());
  EXPECT_NEAR(f.sigma_min / f.sigma_max, d.sigma_min / d.sigma_max, 1e-4 * d.sigma_min / d.sigma_max);
  EXPECT_LT(f.force_residual, 1e-10);
  EXPECT_LT(d.force_residual, 1e-10);
  EXPECT_LT(GammaErrorAgainstTheOracle(s, f), 1e-9);
}

}  // namespace
}  // namespace softservo

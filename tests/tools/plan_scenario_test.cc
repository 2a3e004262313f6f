// The plan of the paper's L-F case at 2059 coarse nodes on both paths (docs/plan.md): the
// fast one (Newton on the energy, CG) gives the direct one's answer (sparse LDL^T Newton
// with load steps, the reference): the same verdict and binding constraints, the tool end
// and the residual within 1e-6 m, |F| and sigma_min/sigma_max within 1e-4, both
// equilibria to 1e-10 N, gamma within 1e-9 of the sparse-LU oracle; and its work stays
// bounded (trials, Newton steps, CG iterations: counts, not times).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "tests/support/model_oracles.h"
#include "tools/io/json_reader.h"
#include "tools/plan_scenario.h"
#include "tools/scenario.h"

namespace softservo {
namespace {

TEST(PlanScenario, LfAt2059NodesTheFastPathGivesTheDirectPathsAnswer) {
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/L-F-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  io::ApplyOverrides(doc, {"/coarse/nodes=2059", "/truth/nodes=4000"});
  const Scenario s = ParseScenario(doc, file, nullptr);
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
  // gamma of the fast path's end against the sparse-LU oracle of the same operator (the
  // model rebuilt as PlanScenario builds it)
  const CoarseTask coarse =
      BuildCoarseTask(s, CoarseMesh(s, DefaultCacheDir(), nullptr, {}), ManipulatedPoint(s));
  const GammaField oracle = testing::StaticGamma(*coarse.model, f.x, testing::SpringOperator::kPsdProjection);
  EXPECT_LT((f.gamma - oracle).cwiseAbs().maxCoeff(), 1e-9);
  // the work: counts, not times
  EXPECT_EQ(f.subdivisions, 0);
  EXPECT_EQ(f.factorisations, 0);
  EXPECT_LE(f.iterations, 40);
}

}  // namespace
}  // namespace softservo

// `softservo plan`'s work (docs/plan.md): the plan of the paper's L-F case on its coarse
// model, at 2059 coarse nodes and at the default 7103, on the fast path (Newton on the
// energy with CG); Args({2059, 1}) would run the direct one (sparse LDL^T Newton with load
// steps, the oracle: ~9 min at 2059 nodes, so not registered).
// The model is built outside the timing (meshing through the cache of `softservo run`).
//   trials, newton_steps, cg_iterations, tangent_cg_iterations, factorisations: the plan's
//   work counts (plan.json's "work"), which the tests bound; the time is the benchmark's.
// Run on one core: `taskset -c 1 build/bench/bench_plan --benchmark_filter=newton-cg`.
#include <benchmark/benchmark.h>

#include <string>

#include "io/json_reader.h"
#include "tools/plan_scenario.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

void BM_PlanLF(benchmark::State& state) {
  const int coarse_nodes = static_cast<int>(state.range(0));
  const PlanSolver solver = state.range(1) != 0 ? PlanSolver::kDirect : PlanSolver::kNewtonCg;
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/L-F-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  io::ApplyOverrides(doc, {"/coarse/nodes=" + std::to_string(coarse_nodes), "/truth/nodes=4000"});
  const Scenario scenario = ParseScenario(doc, file, nullptr);
  PlanOptions o;
  o.solver = solver;
  ScenarioPlan last;
  double seconds = 0;
  for (auto _ : state) {
    last = PlanScenario(scenario, DefaultCacheDir(), {}, o);  // the model build is not timed: set manually
    seconds += last.seconds;
    state.SetIterationTime(last.seconds);
  }
  const ToolPlan& p = last.plan;
  state.SetLabel(std::string(PlanSolverName(p.solver)) + (p.converged ? "" : " NOT CONVERGED"));
  state.counters["trials"] = p.iterations;
  state.counters["newton_steps"] = p.newton_iterations;
  state.counters["cg_iterations"] = p.cg_iterations;
  state.counters["tangent_cg_iterations"] = p.tangent_cg_iterations;
  state.counters["factorisations"] = p.factorisations;
  state.counters["residual_mm"] = 1e3 * p.residual;
}
BENCHMARK(BM_PlanLF)
    ->ArgNames({"coarse_nodes", "direct"})
    ->Args({2059, 0})
    ->Args({7103, 0})
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace
}  // namespace softservo

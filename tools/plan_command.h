// `softservo plan SCENARIO.json [--set /pointer=value ...] [--out plan.json] [--max-seconds S]
// [--solver auto|newton-cg|direct] [-q]`: feasibility predicted from the coarse model alone,
// before anything moves (core/plan/tool_plan.h): the quasi-static tool position that brings
// the feature closest to the desired point within the workspace (floor, box) and the force
// limit. Writes plan.json and the predicted deformation (plan.vtu beside it); a progress
// line per trial on stderr unless -q.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/plan/tool_plan.h"
#include "sim/scenario.h"
#include "tools/plan_scenario.h"

namespace softservo {

struct PlanCommandOptions {
  std::string scenario;
  std::string out = "plan.json";
  std::vector<std::string> overrides;
  std::string cache_dir;
  bool quiet = false;
  double max_seconds = 60;      // [s] the plan's budget (model build excluded); <= 0: none
  std::string solver = "auto";  // PlanSolverName of one
};

// plan.json's content (docs/outputs.md#planjson).
nlohmann::json PlanJson(const Scenario& s, const ScenarioPlan& p);

// The plan's lines for a terminal.
std::string PlanSummaryText(const Scenario& s, const ScenarioPlan& p);

// The progress line of a trial (stderr unless -q): trial, accepted or not, the feature's
// distance to the target, the equilibrium's force residual, the trust radius, elapsed.
std::string PlanProgressLine(const PlanProgress& p, double elapsed_s);

// The plan's options as `softservo plan` sets them: `solver`, the budget `max_seconds` of
// wall time from the first trial (<= 0: none; the clock is here, not in core/) and each
// trial's PlanProgressLine handed to `progress` (may be empty).
PlanOptions CommandPlanOptions(PlanSolver solver, double max_seconds,
                               const std::function<void(const std::string&)>& progress);

// The exit code of a command that refused a task the plan predicts infeasible, before any
// motion (`run --require-feasible`, `rig` on a real arm): docs/commands.md#exit.
inline constexpr int kInfeasibleExit = 5;

// Whether a command refuses a task the plan predicts infeasible: always with
// --require-feasible; on real hardware unless --allow-infeasible.
inline bool RefusesInfeasible(bool real_hardware, bool allow_infeasible, bool require_feasible) {
  return require_feasible || (real_hardware && !allow_infeasible);
}

// Why the plan cannot take the scenario ("" if it can): it plans one tool toward one
// feature point (/task/features, /task/manipulated with more than one entry refused).
std::string MultipointPlanRefusal(const Scenario& s);

// The plan before a run (`run --plan`, `run --require-feasible`, `rig` on a real arm):
// the scenario's plan exactly as `softservo plan` computes it (PlanScenario, the auto
// solver, the budget max_seconds), for summary.json's "plan" (plan.json's object).
struct PlanGate {
  nlohmann::json plan;   // PlanJson
  bool feasible = false;  // planned, and the predicted residual within the band (converged or not)
  std::string refusal;    // when not feasible: "refused: the plan predicts the task infeasible: <its reason>"
};
// Throws as PlanScenario does (std::runtime_error, MsmBuildError) when the coarse model
// cannot be built. `log` gets the plan's lines ("plan: ..."), progress included.
PlanGate PlanBeforeMotion(const Scenario& s, const std::string& cache_dir, double max_seconds,
                          const std::function<void(const std::string&)>& log);

// Exit codes: 0 planned (feasible or not: plan.json says which), 2 bad input (nothing
// written), 3 no plan (the model could not be built or has no equilibrium at the start)
// or not converged (the budget --max-seconds or the trial cap ran out: plan.json holds the
// best plan so far with "converged": false).
int PlanCommand(const PlanCommandOptions& options);

void AddPlanCommand(CLI::App& app);

}  // namespace softservo

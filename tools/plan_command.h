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

// Exit codes: 0 planned (feasible or not: plan.json says which), 2 bad input (nothing
// written), 3 no plan (the model could not be built or has no equilibrium at the start)
// or not converged (the budget --max-seconds or the trial cap ran out: plan.json holds the
// best plan so far with "converged": false).
int PlanCommand(const PlanCommandOptions& options);

void AddPlanCommand(CLI::App& app);

}  // namespace softservo

// `softservo plan SCENARIO.json [--set /pointer=value ...] [--out plan.json]`: feasibility
// predicted from the coarse model alone, before anything moves (core/plan/tool_plan.h):
// the quasi-static tool position that brings the feature closest to the desired point
// within the workspace (floor, box) and the force limit. Writes plan.json and the
// predicted deformation (plan.vtu beside it).
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "core/plan/tool_plan.h"
#include "sim/scenario.h"

namespace softservo {

struct PlanCommandOptions {
  std::string scenario;
  std::string out = "plan.json";
  std::vector<std::string> overrides;
  std::string cache_dir;
  bool quiet = false;
};

// A scenario's plan: the task as the plan sees it, its result and what it cost.
struct ScenarioPlan {
  PlanTask task;
  ToolPlan plan;
  TetMesh mesh;         // the coarse mesh (for the .vtu)
  double seconds = 0;   // [s] wall time of the plan (model build excluded)
  double build_seconds = 0;  // [s] wall time of the coarse mesh and model
};

// The plan of scenario s on its coarse model, meshed through the cache in cache_dir. The
// desired point is the coarse feature at rest minus e(0). Throws std::runtime_error
// (MsmBuildError for an unstable model) when the model cannot be built.
ScenarioPlan PlanScenario(const Scenario& s, const std::string& cache_dir,
                          const std::function<void(const std::string&)>& log = {});

// plan.json's content (docs/outputs.md#planjson).
nlohmann::json PlanJson(const Scenario& s, const ScenarioPlan& p);

// The plan's lines for a terminal.
std::string PlanSummaryText(const Scenario& s, const ScenarioPlan& p);

// Exit codes: 0 planned (feasible or not: plan.json says which), 2 bad input (nothing
// written), 3 no plan (the model could not be built or has no equilibrium at the start).
int PlanCommand(const PlanCommandOptions& options);

void AddPlanCommand(CLI::App& app);

}  // namespace softservo

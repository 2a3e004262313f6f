// A scenario's plan (core/plan/tool_plan.h) on its coarse model, built as run and rig
// build it: what `softservo plan` runs and its tests hold to the direct path.
#pragma once

#include <functional>
#include <string>

#include "core/mesh/tet_mesh.h"
#include "core/plan/tool_plan.h"
#include "sim/scenario.h"

namespace softservo {

// A scenario's plan: the task as the plan sees it, its result and what it cost.
struct ScenarioPlan {
  PlanTask task;
  ToolPlan plan;
  TetMesh mesh;         // the coarse mesh (for the .vtu)
  double seconds = 0;   // [s] wall time of the plan (model build excluded)
  double build_seconds = 0;  // [s] wall time of the coarse mesh and model
};

// The plan of scenario s on its coarse model, meshed through the cache in cache_dir. The
// desired point is /task/desired_mm when the scenario gives it, else the coarse feature at
// rest minus e(0). Throws std::runtime_error
// (MsmBuildError for an unstable model) when the model cannot be built.
ScenarioPlan PlanScenario(const Scenario& s, const std::string& cache_dir,
                          const std::function<void(const std::string&)>& log = {}, const PlanOptions& options = {});

}  // namespace softservo

#include "tools/plan_scenario.h"

#include <chrono>
#include <optional>

#include "core/model/msm.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

ScenarioPlan PlanScenario(const Scenario& s, const std::string& cache_dir,
                          const std::function<void(const std::string&)>& log_fn, const PlanOptions& options) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  ScenarioPlan p;
  const double t0 = Now();
  // the coarse task as run and rig build it (ScenarioTask, BuildCoarseTask); a scan
  // source settles the truth only when the scan is not cached
  std::optional<SettledTruth> truth;
  auto settled = [&]() -> const SettledTruth& {
    if (!truth) truth.emplace(BuildSettledTruth(s, cache_dir, log));
    return *truth;
  };
  log("coarse model (" + std::to_string(s.coarse_nodes) + " nodes)");
  CoarseTask coarse = BuildCoarseTask(ScenarioTask(s), CoarseMesh(s, cache_dir, settled, log));
  p.mesh = coarse.mesh;
  const MsmModel& model = *coarse.model;
  p.task.feature = coarse.setup.feature;
  // the desired point: the task's target on the coarse feature at rest (/task/desired_mm
  // when given, as run and rig take it; else that feature - e(0), where run takes the
  // settled truth's and rig the first observed)
  p.task.desired = ResolveTarget(coarse.setup.target, p.task.feature.Position(model.rest_position)).point;
  p.task.workspace.box_min = s.robot.box_min;
  p.task.workspace.box_max = s.robot.box_max;
  p.task.workspace.floor_z = s.robot.min_tip_z;
  p.task.force_limit = s.loop.force_limit;
  p.task.band = s.loop.band;
  const double t1 = Now();
  p.build_seconds = t1 - t0;
  log("planning on " + std::to_string(model.num_nodes) + " nodes");
  p.plan = PlanToolDisplacement(model, model.rest_position, p.task, options);
  p.seconds = Now() - t1;
  return p;
}

}  // namespace softservo

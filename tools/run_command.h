// `softservo run SCENARIO.json --out DIR [--set /pointer=value ...]`
#pragma once

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"
#include "sim/experiment.h"
#include "sim/scenario.h"

namespace softservo {

struct RunOptions {
  std::string scenario;
  std::string out;
  std::vector<std::string> overrides;
  std::string cache_dir;
  bool overwrite = false;
  bool quiet = false;
  bool vtu = false;  // also write the meshes' start and end states as .vtu
  bool video = false;  // also write video.mp4 of the camera's view (needs /sensing = camera)
  int threads = 0;     // worker threads of the loop (0: the CPUs this process may use)
  std::string record;  // --record SESSION: store every camera frame for `softservo replay` (tools/run_recording.h)
  bool plan = false;              // --plan: the plan before the run, in summary.json's "plan"
  bool require_feasible = false;  // --require-feasible: the plan, and a task it predicts infeasible refused
  double plan_max_seconds = 60;   // [s] the plan's budget (as `softservo plan --max-seconds`); <= 0: none
};

// Exit codes: 0 run done (whatever its status), 2 bad input (nothing written),
// 3 the run could not be set up or written (a summary with status "error" is left
// when the folder could be made), 5 refused by --require-feasible (kInfeasibleExit: the
// plan predicts the task infeasible; summary.json says so with status "refused", no
// frame run, no timeseries.csv), 130 interrupted (summary written).
int RunScenario(const RunOptions& options);

void AddRunCommand(CLI::App& app);

// run's pieces, for the commands that run a scenario as `run` does (probe):
// The scenario file with its --set overrides, parsed and validated; nullopt (message
// printed, prefixed with `command`: exit 2) if it is invalid. `resolved`: the scenario
// with every default filled in.
std::optional<Scenario> LoadRunScenario(const std::string& command, const std::string& file,
                                        const std::vector<std::string>& overrides, nlohmann::json& resolved);
// run's loop on a built experiment: RunClosedLoop with the wall clock, the progress line
// (every 3 frames on a terminal, else every 150; none if quiet) and the stop signals
// (SIGINT, SIGTERM, SIGHUP, SIGQUIT end it after the frame, status killed); `also` (may
// be empty) sees every frame first and ends the loop by returning false.
LoopResult RunSimulatedLoop(const Scenario& scenario, const SimulatedRun& exp, Backend& backend, bool quiet,
                            const FrameCallback& also = {});

}  // namespace softservo

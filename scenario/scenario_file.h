// Scenario files: every setting of one run (sim/scenario.h), read through the key table
// (scenario/scenario_keys.h) and validated strictly (io/json_reader.h), and the coarse
// task it states (ScenarioTask). The meshes of the experiment it describes are
// tools/simulated_run.h's. Field reference: docs/scenario.md, generated from the key table.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/task/coarse_task.h"
#include "sim/scenario.h"

namespace softservo {
namespace io {
class JsonOrigins;   // io/json_file.h
struct LoadedJson;   // io/json_file.h
}

// Parses and validates a document in memory (tests, a sweep's runs); throws
// io::ScenarioError listing every problem. `resolved` receives the complete scenario with
// every default filled in. With `origins` (io::LoadJsonChain), each message names the
// file or --set that holds the value. A command loads a scenario file by LoadScenario.
Scenario ParseScenario(const nlohmann::json& doc, const std::string& file, nlohmann::json* resolved,
                       const io::JsonOrigins* origins = nullptr);

// The one loader of every command's scenario: a scenario file (its "base" chain,
// io/json_file.h) with the --set overrides, parsed with the origins of its values,
// so each message names the file (and key) or the --set that holds a bad value. `adjust`,
// if given, edits the loaded document after the overrides and before the parse (a
// command's own settings: what it sets it records as their origin, io::JsonOrigins::Record,
// or sets through io::ApplyOverrides). `resolved` receives the complete scenario. Throws
// io::ScenarioError.
Scenario LoadScenario(const std::string& path, const std::vector<std::string>& overrides,
                      nlohmann::json* resolved = nullptr,
                      const std::function<void(io::LoadedJson&)>& adjust = {});

// Every key a scenario may hold, as JSON pointers (for the docs check).
std::vector<std::string> ScenarioKeys();

// The coarse task as the scenario states it (core/task/coarse_task.h), the one way `run`,
// `rig`, `plan` and `replay` build it: /coarse/* (the MSM), /object/fixed_below_x_mm, the
// manipulated and feature points on the object at rest (/task/*_xy_mm), the target —
// /task/desired_mm when given, else from the first observation with e(0) =
// /task/initial_error_mm (in the control frame, /task/error_frame applied) —, the stick
// (/robot/stick_*_mm) and perception's settings (/camera/crop_*_mm, the stick). A command
// that knows better where the tool holds the object (the rig: the arm's start tip; a
// replay: the recorded one) sets manipulated_point before BuildCoarseTask.
CoarseTaskSpec ScenarioTask(const Scenario& s);

}  // namespace softservo

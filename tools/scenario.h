// Scenario files: every setting of one run (sim/scenario.h), read through the key table
// (tools/scenario_keys.h) and validated strictly (tools/io/json_reader.h); and the
// meshes of the experiment they describe, through the mesh cache (the wiring itself is
// sim/experiment.h). Field reference: docs/scenario.md, generated from the key table.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "sim/experiment.h"
#include "sim/scenario.h"

namespace softservo {
namespace io {
class JsonOrigins;  // tools/io/json_file.h
}

// Parses and validates; throws io::ScenarioError listing every problem. `resolved`
// receives the complete scenario with every default filled in. With `origins`
// (io::LoadJsonChain), each message names the file or --set that holds the value.
Scenario ParseScenario(const nlohmann::json& doc, const std::string& file, nlohmann::json* resolved,
                       const io::JsonOrigins* origins = nullptr);

// Every key a scenario may hold, as JSON pointers (for the docs check).
std::vector<std::string> ScenarioKeys();

// The default mesh cache: $SOFTSERVO_CACHE, else $XDG_CACHE_HOME/softservo, else
// ~/.cache/softservo.
std::string DefaultCacheDir();

// The CPUs this process may run on (its affinity mask: taskset, a Slurm allocation).
int AvailableCpus();

// Builds the experiment (sim/experiment.h) on meshes through the cache in cache_dir:
// the shape meshed by Gmsh, or (/coarse/source = scan) the settled truth scanned
// (tools/scan.h). `log` receives progress lines.
Experiment BuildExperiment(const Scenario& s, const std::string& cache_dir,
                           const std::function<void(const std::string&)>& log = {});

}  // namespace softservo

// A run's folder: config.json, timeseries.csv, summary.json, each written to a
// temporary name and renamed into place, so a reader never sees half a file.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "core/loop/closed_loop.h"
#include "tools/io/atomic_file.h"  // WriteFileAtomic

namespace softservo::io {

// One row per camera frame; columns documented in docs/outputs.md.
std::string TimeseriesCsv(const LoopResult& result);

// The summary of a run (status, errors, timing, identity).
nlohmann::json SummaryJson(const LoopResult& result, double wall_s, double simulated_s, uint64_t seed,
                           const std::string& config_sha256, const std::string& version);

}  // namespace softservo::io

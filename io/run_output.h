// A run's folder: config.json, timeseries.csv, summary.json, each written to a
// temporary name and renamed into place, so a reader never sees half a file.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"
#include "io/atomic_file.h"  // WriteFileAtomic

namespace softservo::io {

// One row per camera frame; columns documented in docs/outputs.md.
std::string TimeseriesCsv(const LoopResult& result);

// Table I's "final average error" as softservo reads it: the mean |e| over each run's
// last 2 s (docs/report.md#final-average). The loop's own final error (final_error_mm) is
// over /loop/final_window_s, the window its convergence rule uses.
constexpr double kFinalAverageWindowS = 2.0;

// Mean of values over the last window_s of a run whose frames start at times t (frame
// index x frame dt): its last lround(window_s / dt) frames, dt = t[1] - t[0] (every
// frame when fewer; the only one when there is one). NaN when there is no frame or a
// value in the window is NaN (the true error on a rig).
double MeanOverLastSeconds(const std::vector<double>& t, const std::vector<double>& values, double window_s);

// The summary of a run (status, errors, timing, identity).
nlohmann::json SummaryJson(const LoopResult& result, double wall_s, double simulated_s, uint64_t seed,
                           const std::string& config_sha256, const std::string& version);

}  // namespace softservo::io

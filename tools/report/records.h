// The data of `softservo report`, shared by its parts (tools/report/): the runs as the
// report sees them (collect.h fills them), the statistics (statistics.h), and the orders
// the tables follow. No I/O here.
#pragma once

#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/loop/closed_loop.h"

namespace softservo::report {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Bad input for the report as a whole (DIR missing, no run found): exit code 2.
class ReportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The plan made before a run (summary.json's "plan": `softservo run --plan`,
// docs/outputs.md#planjson): what it predicted.
struct PlanPrediction {
  bool feasible = false;   // predicted feasible (the residual within the band)
  bool converged = false;  // the plan itself converged (not ended by its budget)
  double residual_mm = kNaN;  // [mm] predicted_residual_mm
  double force_n = kNaN;      // [N] tool_force_norm_n: the predicted |F| at the plan's end
  std::string binding;        // the constraints binding at its end, "floor, force_limit" (or "")
  std::string reason;         // its reason
};

// One run as the report sees it.
struct RunRecord {
  std::string key;     // folder path relative to DIR ("." for DIR itself); unique, the sort key
  std::string run_id;  // run.json's run_id, else the key
  std::string folder;  // path of the run folder (DIR joined with key)
  std::map<std::string, std::string> labels;  // run.json's labels (non-strings dumped as JSON), or derived
  bool labels_from_run_json = false;          // false: case/controller derived (config.json, names)
  std::string case_name;    // "S-N", "S-F", "L-N", "L-F" or "unknown"
  std::string controller;   // "pa", "pid", "jacobian", another controller type, or "unknown"
  // config.json's /controller/type ("pa" for a run labelled pa-paper), else the controller
  std::string controller_type;
  std::string fig7_config;  // Fig. 7 configuration ("pid", "pa", "pa-2k-halfD", "pa-6k", "pa-2059", ...) or ""
  std::string variant;      // the other labels (not case/controller/config/run), "name=value, ..." by name; or ""
  bool has_summary = false;  // summary.json was read
  std::string status;        // summary's status; without a summary runs.csv's status, else "missing"
  // status parsed: the loop's RunStatus; none for the records of runs without a usable
  // summary (crashed, killed, pending, missing) and for any other word
  std::optional<RunStatus> run_status;
  std::string reason;        // summary's reason (why it stopped), or why there is no summary
  double final_error_mm = kNaN;        // [mm] mean |e| over the final window
  double final_true_error_mm = kNaN;   // [mm] the same over the true error (simulation only; NaN: none)
  double max_force_n = kNaN;           // [N] largest |F|
  // [mm] Table I's final average error: mean |e| over the last 2 s (io::kFinalAverageWindowS),
  // measured and true; from the summary, else from timeseries.csv (summaries older than the key)
  double final_average_error_mm = kNaN;
  double final_average_true_error_mm = kNaN;
  // [s] the longest stretch without progress of |e| as the stall rule sees it (summary's
  // longest_no_progress_s, else replayed from timeseries.csv), and the run's
  // /loop/stall_time_s (config.json; NaN when unknown): its margin to a stall is their ratio
  double longest_no_progress_s = kNaN;
  double stall_time_s = kNaN;
  std::optional<double> time_to_1mm_s;  // [s] first time in the band for good; none if never
  int frames = 0;                       // camera frames run (0: the run never started, e.g. unstable)
  double wall_s = kNaN;                 // [s] loop wall time
  std::string version;                  // softservo version that made the run
  std::string config_sha256;            // the summary's hash of the resolved scenario (checked against sweep.json)
  std::optional<uint64_t> seed;
  bool has_timeseries = false;  // timeseries.csv exists and is not empty
  std::string sensing;          // config.json's /sensing ("oracle", "oracle_visible", "camera"), or "unknown"
  std::optional<PlanPrediction> plan;  // the summary's plan; none without one
};

// A file that could not be used, with its path and what was wrong.
struct Problem {
  std::string path;     // relative to DIR
  std::string message;  // what was expected and what came
};

struct RunSet {
  std::vector<RunRecord> runs;  // in sweep.json's run order where there is one, else by key
  std::vector<Problem> problems;
  std::string layout;  // "single run", "sweep" (runs/ + runs.csv or sweep.json) or "folder of runs"
  // a sweep's runs not run yet (runs.csv says `pending`, or a summary of another
  // configuration): listed, never counted in a cell (a sweep in progress is not a result)
  std::vector<std::string> pending;
};

// Sample statistics: std with n - 1 (NaN for n < 2); all NaN for n == 0.
struct Stats {
  int n = 0;
  double mean = kNaN, std = kNaN, min = kNaN, max = kNaN;
};

// One cell of Table I (or of Fig. 7): every run of one (case, controller[, variant]).
struct CellStats {
  std::string case_name, controller, variant;  // variant: the other labels ("manip=m1"), "" when pooled
  std::string fig7_config;                     // Fig. 7 rows only
  int n = 0;          // runs in the cell, whatever their status
  int ran = 0;        // runs with a summary and frames > 0 (what error and force stats cover)
  int converged = 0;  // status == "converged"
  double convergence_rate = kNaN;  // converged / n
  Stats final_error_mm;  // over the runs that ran
  Stats final_true_error_mm;  // over the runs that ran and have it (simulation)
  Stats max_force_n;     // over the runs that ran
  Stats final_average_error_mm;       // over the runs that ran and have it
  Stats final_average_true_error_mm;  // over the runs that ran and have it (simulation)
  double converged_lo = kNaN, converged_hi = kNaN;  // 95 % Wilson score interval of the convergence rate
  std::string controller_type;  // the runs' /controller/type when they share one, else the controller
  // the stall rule's margin over the converged runs that have it (RunRecord::longest_no_progress_s)
  Stats converged_longest_no_progress_s;
  double min_stall_margin = kNaN;  // smallest stall_time_s / longest_no_progress_s
  std::string min_stall_margin_run;
  Stats time_to_1mm_s;   // over the runs that reached the band (n = how many did)
  std::map<std::string, int> status_counts;
  std::map<std::string, int> sensing_counts;  // runs per RunRecord::sensing
  std::vector<std::string> run_keys;  // the runs, in key order
};

// Predicted feasible / infeasible against the outcome, over the runs of one controller
// that carry a plan: converged; not converged (the loop ran and ended otherwise: LoopRan);
// no outcome (refused before motion, or the loop never ran: unstable, error, killed, ...).
struct PredictionCounts {
  int converged = 0, not_converged = 0, no_outcome = 0;
  int total() const { return converged + not_converged + no_outcome; }
};
struct PredictionTable {
  std::string controller;  // a controller label, or "all"
  PredictionCounts feasible, infeasible;
  // runs with an outcome whose outcome the prediction named: feasible and converged, or
  // infeasible and not converged
  int agree() const { return feasible.converged + infeasible.not_converged; }
  int with_outcome() const {
    return feasible.converged + feasible.not_converged + infeasible.converged + infeasible.not_converged;
  }
};

struct Report {
  RunSet set;
  // the plans beside the outcomes: one table per controller (the known order), then "all"
  // when there is more than one; empty when no run carries a plan
  std::vector<PredictionTable> prediction;
  int planned_runs = 0;
  // the stall rule's smallest margin over every converged run (Table I and Fig. 7 alike)
  int stall_margin_runs = 0;
  double min_stall_margin = kNaN;
  std::string min_stall_margin_run;  // its run id
  double min_stall_margin_longest_s = kNaN, min_stall_margin_stall_time_s = kNaN;
  std::vector<CellStats> table1;             // (case, controller), Fig. 7 runs excluded; paper order
  std::vector<CellStats> table1_by_variant;  // (case, controller, other labels); empty if no cell has > 1 such value
  std::vector<CellStats> fig7;               // per Fig. 7 configuration, paper order
  std::map<std::string, int> status_counts;  // over all runs
  std::vector<std::string> statuses;         // the known statuses, then any other present
  std::vector<std::string> versions;         // distinct summary versions, sorted
};

// Run statuses (docs/outputs.md), then the sweep's records of runs that left no summary
// (docs/sweep.md: crashed, killed); others present (pending, missing) are shown after them.
const std::vector<std::string>& KnownStatuses();

// The loop's status of that name (RunStatusName), or none.
std::optional<RunStatus> ParseRunStatus(const std::string& name);

// The statuses of runs whose loop ran (they have all four result numbers): converged,
// timeout, stalled, diverged, force_limit, sensing_lost; not unstable or error.
bool LoopRan(std::optional<RunStatus> status);

// Index of value in order, else order.size() (then sorted by value).
size_t RankIn(const std::vector<std::string>& order, const std::string& value);

// a before b: by their rank in order, then (both absent or equal rank) by value.
bool OrderedLess(const std::vector<std::string>& order, const std::string& a, const std::string& b);

}  // namespace softservo::report

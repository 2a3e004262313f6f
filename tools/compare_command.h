// `softservo compare RIG_RUN SIM_RUN --out DIR`: a rig run beside the simulator's
// prediction of the same task (the same scenario and coarse model run by `softservo
// run`). Writes DIR/compare.json and DIR/compare.md (each run's status, final error, time
// to 1 mm, max force and model drift, and the rig's minus the simulator's), and
// DIR/compare.png (tools/compare_plot.py: the error, force and drift curves overlaid).
// The numbers are computed here, the script only draws. See docs/commands.md#compare.
//
// The two runs must be of one task, else nothing is written (exit 2): the same coarse
// model (summary.json's /model/coarse: nodes, tets, springs, the manipulated node, the
// feature's embedding and the rest shape's hash) and desired points within
// --desired-tolerance-mm (the rig's /rig/desired_mm, a run's /desired_mm). The scenario's
// name alone is only reported. The curves are aligned by the frames' recorded stamps
// (timeseries.csv's stamp_s, each run's from its first frame), not by frame index x dt.
#pragma once

#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace softservo::compare {

// A run folder as the comparison reads it: summary.json's figures and timeseries.csv's
// curves. Missing or malformed files throw CompareError naming the file.
struct RunFigures {
  std::string folder;
  std::string scenario, status, reason;
  double final_error_mm = 0;               // [mm] summary.json
  std::optional<double> time_to_1mm_s;     // [s] summary.json; none: never in the band
  double max_force_n = 0;                  // [N] summary.json
  int frames = 0;                          // rows of timeseries.csv
  double final_window_s = 1.0;             // [s] config.json's /loop/final_window_s (else 1 s)
  double drift_final_mm = 0;               // [mm] mean model_drift_mm over the final window
  double drift_max_mm = 0;                 // [mm] largest model_drift_mm
  std::vector<double> t_s, error_mm, force_n, drift_mm;  // the curves (frames)
  std::vector<double> stamp_s;             // [s] the frames' stamps from the first (NaN: none)
  // the task: the desired point [mm] (NaN when the run had none) and the coarse model's
  // identity (summary.json's /model/coarse keys above)
  Eigen::Vector3d desired_mm = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  nlohmann::json model;
};

class CompareError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads `folder` (what: "RIG_RUN" or "SIM_RUN", for messages). Throws CompareError.
RunFigures ReadRunFigures(const std::string& folder, const std::string& what);

// |e_rig(t) - e_sim(t)| over the time both cover, t the frames' stamps (the simulator's
// curve interpolated linearly at the rig's stamps; frames without a stamp skipped): RMS
// and max [mm]; 0 frames when they share none.
struct CurveDifference {
  int frames = 0;
  double rms_mm = 0, max_mm = 0;
};
CurveDifference ErrorCurveDifference(const RunFigures& rig, const RunFigures& sim);

struct CompareOptions {
  std::string rig, sim, out;
  bool no_plot = false;
  std::string plot_script;  // "" = the source tree's tools/compare_plot.py
  std::string python = "/usr/bin/python3";
  bool quiet = false;
  double desired_tolerance_mm = 1.0;  // the desired points may differ by this much
};

// "" when rig and sim are runs of one task (above), else why not (names both folders).
std::string TaskMismatch(const RunFigures& rig, const RunFigures& sim, double desired_tolerance_mm);

// 0; 2 (a run folder missing or invalid: nothing written); 3 (the output could not be
// written, or the plot failed).
int RunCompare(const CompareOptions& opt);

}  // namespace softservo::compare

namespace softservo {
void AddCompareCommand(CLI::App& app);
}  // namespace softservo

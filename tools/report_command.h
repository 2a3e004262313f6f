// `softservo report DIR [--out REPORT_DIR] [--no-plots] [--strict]`: Table I, Fig. 7 and
// the plots of a sweep (or of any folder of run folders, or of one run folder).
//
// The numbers are computed here (CollectRuns -> ComputeReport), so they are tested in
// GoogleTest; tools/report_plots.py only draws the PNGs from the runs' timeseries.csv,
// following a manifest written by PlotManifest. The report is deterministic: the same
// runs give byte-identical report.md and report.json (no date, no absolute paths).
// See docs/report.md.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace softservo::report {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Bad input for the report as a whole (DIR missing, no run found): exit code 2.
class ReportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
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
  std::string fig7_config;  // Fig. 7 configuration ("pid", "pa", "pa-2k-halfD", "pa-6k", "pa-2059", ...) or ""
  std::string variant;      // the other labels (not case/controller/config/run), "name=value, ..." by name; or ""
  bool has_summary = false;  // summary.json was read
  std::string status;        // summary's status; without a summary runs.csv's status, else "missing"
  std::string reason;        // summary's reason (why it stopped), or why there is no summary
  double final_error_mm = kNaN;        // [mm] mean |e| over the final window
  double max_force_n = kNaN;           // [N] largest |F|
  std::optional<double> time_to_1mm_s;  // [s] first time in the band for good; none if never
  int frames = 0;                       // camera frames run (0: the run never started, e.g. unstable)
  double wall_s = kNaN;                 // [s] loop wall time
  std::string version;                  // softservo version that made the run
  std::string config_sha256;            // the summary's hash of the resolved scenario (checked against sweep.json)
  std::optional<uint64_t> seed;
  bool has_timeseries = false;  // timeseries.csv exists and is not empty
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
};

// Finds every run folder under dir (a folder holding summary.json or run.json; searched
// to depth 6, not below a run folder, skipping hidden folders and "plots"), and the
// runs listed in a runs.csv (next to its runs/ folder) that have no folder or no summary.
// A corrupt or ill-typed summary.json is reported in problems (path + what) and the run
// is skipped; a corrupt run.json or config.json is reported and the labels fall back.
// Throws ReportError if dir is not a folder or holds no run at all.
RunSet CollectRuns(const std::string& dir);

// Sample statistics: std with n - 1 (NaN for n < 2); all NaN for n == 0.
struct Stats {
  int n = 0;
  double mean = kNaN, std = kNaN, min = kNaN, max = kNaN;
};
Stats ComputeStats(const std::vector<double>& values);

// The paper's Table I (transcribed; see kPaperTable1 in report_command.cc).
struct PaperEntry {
  std::string case_name;         // "S-N", ...
  std::string initial_error_mm;  // as printed, e.g. "(15,10,-5)"
  std::string controller;        // "pa" (the proposed approach) or "pid" (the simple PID)
  std::string final_error_text;  // as printed: "0.7" or "Diverged"
  std::optional<double> final_error_mm;  // none when the paper says Diverged
  std::string max_force_text;    // as printed: "2" or "> 33"
  double max_force_n = kNaN;     // the number printed (a lower bound when max_force_text starts with ">")
};
const std::vector<PaperEntry>& PaperTable1();
// The paper's entry for (case, controller), or nullptr (no Jacobian baseline in the paper).
const PaperEntry* FindPaperEntry(const std::string& case_name, const std::string& controller);

// One cell of Table I (or of Fig. 7): every run of one (case, controller[, variant]).
struct CellStats {
  std::string case_name, controller, variant;  // variant: the other labels ("manip=m1"), "" when pooled
  std::string fig7_config;                     // Fig. 7 rows only
  int n = 0;          // runs in the cell, whatever their status
  int ran = 0;        // runs with a summary and frames > 0 (what error and force stats cover)
  int converged = 0;  // status == "converged"
  double convergence_rate = kNaN;  // converged / n
  Stats final_error_mm;  // over the runs that ran
  Stats max_force_n;     // over the runs that ran
  Stats time_to_1mm_s;   // over the runs that reached the band (n = how many did)
  std::map<std::string, int> status_counts;
  std::vector<std::string> run_keys;  // the runs, in key order
};

struct Report {
  RunSet set;
  std::vector<CellStats> table1;             // (case, controller), Fig. 7 runs excluded; paper order
  std::vector<CellStats> table1_by_variant;  // (case, controller, other labels); empty if no cell has > 1 such value
  std::vector<CellStats> fig7;               // per Fig. 7 configuration, paper order
  std::map<std::string, int> status_counts;  // over all runs
  std::vector<std::string> statuses;         // the known statuses, then any other present
  std::vector<std::string> versions;         // distinct summary versions, sorted
};

Report ComputeReport(RunSet set);

// What report.md says about how it was made and which plots exist.
struct MarkdownContext {
  std::string command;                 // the command line that regenerates the report
  std::vector<std::string> plots;      // PNG paths relative to the report folder, drawn
  std::string plots_note;              // why there are no plots (when plots is empty), or ""
};
std::string ReportMarkdown(const Report& report, const MarkdownContext& context);
nlohmann::json ReportJson(const Report& report, const MarkdownContext& context);

// The manifest for tools/report_plots.py: which runs go in which panel of which PNG.
// Paths are relative to manifest_dir (where the manifest will be written); the PNGs go to
// plots_dir. Plots with no run that has a time series are left out.
nlohmann::json PlotManifest(const Report& report, const std::string& manifest_dir, const std::string& plots_dir);

struct ReportOptions {
  std::string dir;
  std::string out;           // report folder; "" = dir
  bool no_plots = false;
  bool strict = false;       // any problem (unreadable file) is an error: exit 2, nothing written
  std::string plot_script;   // "" = $SOFTSERVO_REPORT_PLOTS, else the source tree's tools/report_plots.py
  std::string python = "/usr/bin/python3";  // Debian's python3 with python3-matplotlib
  bool quiet = false;
};

// Exit codes: 0 report written; 2 bad input (no runs, DIR missing, --strict with problems;
// nothing written); 3 could not write, or the plots failed (report.md is still written,
// saying so).
int RunReport(const ReportOptions& options);

}  // namespace softservo::report

namespace softservo {
void AddReportCommand(CLI::App& app);
}  // namespace softservo

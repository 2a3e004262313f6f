// `softservo report DIR [--out REPORT_DIR] [--no-plots] [--strict]`: Table I, Fig. 7 and
// the plots of a sweep (or of any folder of run folders, or of one run folder).
//
// The report in parts (tools/report/): the paper's data (paper.h), the collection of run
// folders (collect.h: CollectRuns), the statistics (statistics.h: ComputeReport), the
// rendering of report.md and report.json (render.h) and the plots (plots.h: the manifest
// for tools/report_plots.py and its spawn). The numbers are computed in C++, so they are
// tested in GoogleTest; the Python script only draws. The report is deterministic: the
// same runs give byte-identical report.md and report.json (no date, no absolute paths).
// See docs/report.md.
#pragma once

#include <CLI/CLI.hpp>
#include <string>

#include "tools/report/collect.h"
#include "tools/report/paper.h"
#include "tools/report/plots.h"
#include "tools/report/records.h"
#include "tools/report/render.h"
#include "tools/report/statistics.h"

namespace softservo::report {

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

// Collection: the run folders of a sweep, of a folder of runs, or one run folder, read
// into RunRecords (summary.json, run.json, config.json, the sweep's runs.csv and
// sweep.json). Every unusable file becomes a Problem naming it.
#pragma once

#include <string>

#include "tools/report/records.h"

namespace softservo::report {

// Finds every run folder under dir (a folder holding summary.json or run.json; searched
// to depth 6, not below a run folder, skipping hidden folders and "plots"), and the
// runs listed in a runs.csv (next to its runs/ folder) that have no folder or no summary.
// A corrupt or ill-typed summary.json is reported in problems (path + what) and the run
// is skipped; a corrupt run.json or config.json is reported and the labels fall back.
// Throws ReportError if dir is not a folder or holds no run at all.
RunSet CollectRuns(const std::string& dir);

}  // namespace softservo::report

// Plots: the manifest for tools/report_plots.py (which runs go in which panel of which
// PNG) and the spawn of that script (/usr/bin/python3, no shell).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tools/report/records.h"

namespace softservo::report {

// The manifest for tools/report_plots.py: which runs go in which panel of which PNG.
// Paths are relative to manifest_dir (where the manifest will be written); the PNGs go to
// plots_dir. Plots with no run that has a time series are left out.
nlohmann::json PlotManifest(const Report& report, const std::string& manifest_dir, const std::string& plots_dir);

// What drawing the plots gave: the PNGs made (relative to the report folder) or why none.
struct PlotsDrawn {
  std::vector<std::string> plots;
  std::string note;     // why there are no plots, or ""
  bool failed = false;  // the script was missing, could not start or failed (exit code 3)
};

// Runs args[0] with args (no shell, the environment inherited) and waits; returns its
// exit code, 128 + the signal that ended it, or -1 if it could not start.
int Spawn(const std::vector<std::string>& args);

// Writes REPORT_DIR/plots/plots.json and runs `python script plots.json --quiet`.
// script "": $SOFTSERVO_REPORT_PLOTS, else the source tree's tools/report_plots.py.
// Throws std::runtime_error if the plots folder cannot be made or the manifest written.
PlotsDrawn DrawPlots(const Report& report, const std::string& report_dir, const std::string& script,
                     const std::string& python);

}  // namespace softservo::report

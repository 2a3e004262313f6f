// Rendering: report.md (Markdown) and report.json from a computed Report. Deterministic:
// the same report gives the same bytes (no date, no absolute paths).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tools/report/records.h"

namespace softservo::report {

// What report.md says about how it was made and which plots exist.
struct MarkdownContext {
  std::string command;                 // the command line that regenerates the report
  std::vector<std::string> plots;      // PNG paths relative to the report folder, drawn
  std::string plots_note;              // why there are no plots (when plots is empty), or ""
};
std::string ReportMarkdown(const Report& report, const MarkdownContext& context);
nlohmann::json ReportJson(const Report& report, const MarkdownContext& context);

// The runs' statuses of a cell, "2 converged, 1 timeout" (or "–").
std::string StatusSummary(const CellStats& cell);

}  // namespace softservo::report

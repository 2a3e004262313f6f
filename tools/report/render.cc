#include "tools/report/render.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "tools/report/paper.h"

namespace softservo::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string Fmt(double v, int digits) {
  if (!std::isfinite(v)) return "–";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

std::string MeanStd(const Stats& s, int digits) {
  if (s.n == 0) return "–";
  if (s.n == 1) return Fmt(s.mean, digits);
  return Fmt(s.mean, digits) + " ± " + Fmt(s.std, digits);
}

std::string Percent(int k, int n) {
  if (n == 0) return "–";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%d/%d (%.0f %%)", k, n, 100.0 * k / n);
  return buf;
}

// Markdown table cell: no newlines, pipes escaped.
std::string Cellify(std::string s) {
  for (char& ch : s)
    if (ch == '\n' || ch == '\r') ch = ' ';
  std::string out;
  for (char ch : s) {
    if (ch == '|') out += '\\';
    out += ch;
  }
  return out;
}

json StatsJson(const Stats& s) {
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  return {{"n", s.n}, {"mean", num(s.mean)}, {"std", num(s.std)}, {"min", num(s.min)}, {"max", num(s.max)}};
}

// A stall margin: "inf" (no converged run ever went a frame without progress), null
// (no converged run has one), else the number.
json MarginJson(double margin) {
  if (std::isinf(margin)) return "inf";
  return std::isnan(margin) ? json(nullptr) : json(margin);
}

json CellJson(const CellStats& c) {
  json j = {{"case", c.case_name},
            {"controller", c.controller},
            {"n", c.n},
            {"ran", c.ran},
            {"converged", c.converged},
            {"convergence_rate", std::isfinite(c.convergence_rate) ? json(c.convergence_rate) : json(nullptr)},
            {"final_error_mm", StatsJson(c.final_error_mm)},
            {"final_true_error_mm", StatsJson(c.final_true_error_mm)},
            {"max_force_n", StatsJson(c.max_force_n)},
            {"final_average_error_mm", StatsJson(c.final_average_error_mm)},
            {"final_average_true_error_mm", StatsJson(c.final_average_true_error_mm)},
            {"converged_interval_95", {std::isfinite(c.converged_lo) ? json(c.converged_lo) : json(nullptr),
                                       std::isfinite(c.converged_hi) ? json(c.converged_hi) : json(nullptr)}},
            {"controller_type", c.controller_type},
            {"time_to_1mm_s", StatsJson(c.time_to_1mm_s)},
            {"converged_longest_no_progress_s", StatsJson(c.converged_longest_no_progress_s)},
            {"min_stall_margin", MarginJson(c.min_stall_margin)},
            {"min_stall_margin_run", c.min_stall_margin_run},
            {"status_counts", c.status_counts},
            {"sensing_counts", c.sensing_counts},
            {"runs", c.run_keys}};
  if (!c.variant.empty()) j["variant"] = c.variant;
  if (!c.fig7_config.empty()) j["config"] = c.fig7_config;
  return j;
}

// "agrees" / "differs" with the paper's entry, cell by cell (docs/report.md#final-average):
// a converged entry is matched by at least 8 of 9 runs converged (the rate kAgreeRate)
// and a final average error at most the paper's; a "Diverged" entry by no run converged.
constexpr double kAgreeRate = 8.0 / 9.0;

std::string AgainstPaper(const CellStats& c, const PaperEntry* p) {
  if (!p) return "not in the paper";
  if (c.ran == 0) return "no run has results yet";
  const std::string runs = std::to_string(c.converged) + "/" + std::to_string(c.n) + " converged";
  if (!p->final_error_mm) {
    if (c.converged == 0) return "agrees: none converged (the paper's diverged)";
    return "differs: " + runs + " where the paper's diverged (docs/findings.md#table1)";
  }
  const double err = c.final_average_error_mm.mean;
  const bool rate_ok = c.n > 0 && c.converged >= kAgreeRate * c.n - 1e-9;
  const bool err_ok = std::isfinite(err) && err <= *p->final_error_mm;
  if (rate_ok && err_ok) return "agrees: " + runs + ", ‖ē‖ " + Fmt(err, 2) + " ≤ " + p->final_error_text + " mm";
  std::string why;
  if (!rate_ok) why = runs + " (< 8/9)";
  if (!std::isfinite(err)) why += std::string(why.empty() ? "" : ", ") + "no final average error";
  else if (!err_ok) why += std::string(why.empty() ? "" : ", ") + "‖ē‖ " + Fmt(err, 2) + " > " + p->final_error_text + " mm";
  return "differs: " + why + " (docs/findings.md#table1)";
}

std::string Interval(const CellStats& c) {
  if (c.n == 0 || !std::isfinite(c.converged_lo)) return "–";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.0f–%.0f %%", 100.0 * c.converged_lo, 100.0 * c.converged_hi);
  return buf;
}

// Table I beside the paper: one row per cell that has runs.
void Table1PaperRows(std::ostringstream& md, const std::vector<CellStats>& cells) {
  md << "| case | controller | n | converged | 95 % interval | final average ‖e‖, last 2 s (mm) | true (mm) | max ‖F‖ (N) "
        "| max of max ‖F‖ (N) | time to 1 mm (s) | reached 1 mm | paper ‖ē‖ (mm) | paper max ‖F‖ (N) | against the paper |\n";
  md << "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
  for (const auto& c : cells) {
    if (c.n == 0) continue;
    const PaperEntry* p = FindPaperEntry(c.case_name, c.controller_type);
    md << "| " << Cellify(c.case_name) << " | " << Cellify(ControllerTitle(c.controller)) << " | " << c.n << " | "
       << Percent(c.converged, c.n) << " | " << Interval(c) << " | " << MeanStd(c.final_average_error_mm, 2) << " | "
       << MeanStd(c.final_average_true_error_mm, 2) << " | " << MeanStd(c.max_force_n, 1) << " | "
       << Fmt(c.max_force_n.max, 1) << " | " << MeanStd(c.time_to_1mm_s, 1) << " | " << c.time_to_1mm_s.n << "/" << c.n
       << " |";
    if (p) md << " " << p->final_error_text << " | " << Cellify(p->max_force_text) << " |";
    else md << " not in the paper | not in the paper |";
    md << " " << Cellify(AgainstPaper(c, p)) << " |\n";
  }
}

// The cells split by their other labels (seeds pooled).
void Table1VariantRows(std::ostringstream& md, const std::vector<CellStats>& cells) {
  md << "| case | controller | other labels | n | converged | final ‖e‖ (mm) | true final ‖e‖ (mm) | max ‖F‖ (N) | "
        "max of max ‖F‖ (N) | time to 1 mm (s) | reached 1 mm |\n";
  md << "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& c : cells) {
    if (c.n == 0) continue;
    md << "| " << Cellify(c.case_name) << " | " << Cellify(ControllerTitle(c.controller)) << " | "
       << Cellify(c.variant.empty() ? "–" : c.variant) << " | " << c.n << " | " << Percent(c.converged, c.n) << " | "
       << MeanStd(c.final_error_mm, 2) << " | " << MeanStd(c.final_true_error_mm, 2) << " | "
       << MeanStd(c.max_force_n, 1) << " | " << Fmt(c.max_force_n.max, 1) << " | " << MeanStd(c.time_to_1mm_s, 1)
       << " | " << c.time_to_1mm_s.n << "/" << c.n << " |\n";
  }
}

void Preamble(std::ostringstream& md, const Report& rep, const MarkdownContext& ctx) {
  const auto& runs = rep.set.runs;
  md << "# softservo report\n\n";
  md << "Generated by `" << ctx.command << "` from " << runs.size() << " run" << (runs.size() == 1 ? "" : "s")
     << " (" << rep.set.layout << ")";
  if (!rep.set.pending.empty())
    md << "; " << rep.set.pending.size() << " more pending (not run yet, or a summary of another "
       << "configuration): not counted anywhere below";
  if (!rep.set.problems.empty())
    md << "; " << rep.set.problems.size() << " file" << (rep.set.problems.size() == 1 ? "" : "s")
       << " could not be used (see *Problems*)";
  md << ".\n";
  md << "softservo version of the runs: ";
  if (rep.versions.empty()) md << "unknown (no summary gives one)";
  for (size_t i = 0; i < rep.versions.size(); ++i) md << (i ? ", " : "") << "`" << rep.versions[i] << "`";
  md << ".\n\n";
  // (report.md names tools/report_command.cc, the command, as it always has: the report's
  // bytes do not change with the layout of tools/report/)
  md << "All numbers are computed by `softservo report` from each run's `summary.json` "
        "(tools/report_command.cc); the plots are drawn from the runs' `timeseries.csv` by "
        "tools/report_plots.py (matplotlib, Debian's python3-matplotlib via /usr/bin/python3). "
        "± is the sample standard deviation (n − 1), shown only with two values or more. "
        "Final error and max force are over the runs that ran (at least one frame; a model refused as "
        "unstable runs none); time to 1 mm over the runs that reached the 1 mm band and stayed in it. "
        "Convergence = status `converged`. See docs/report.md.\n\n";
}

// Which sensing the cells' runs used (config.json's /sensing), one sentence.
void SensingSentence(std::ostringstream& md, const std::vector<CellStats>& cells) {
  std::map<std::string, int> counts;
  for (const auto& c : cells)
    for (const auto& [sensing, n] : c.sensing_counts) counts[sensing] += n;
  md << "Sensing (`/sensing`): ";
  bool first = true;
  for (const auto& [sensing, n] : counts) {
    md << (first ? "" : ", ") << "`" << sensing << "` " << n << " run" << (n == 1 ? "" : "s");
    first = false;
  }
  md << " (oracle: every surface node above the table corrected from the truth; oracle_visible: only those the "
        "camera would see; camera: the virtual RGB-D camera and perception).\n\n";
}

void TableOneSection(std::ostringstream& md, const Report& rep) {
  if (rep.table1.empty()) return;
  md << "## Table I reproduced\n\n";
  md << "Per case and controller, all runs of the cell pooled (seeds, manipulated points and any other "
        "label); Fig. 7 runs are not included.\n\n";
  SensingSentence(md, rep.table1);
  md << "Only the cells with runs are shown. *Final average ‖e‖* is the paper's measure as read here: the "
        "mean ‖e‖ over each run's last 2 s, averaged over the cell's runs, as sensing measured it, and the "
        "same of the true error beside it (simulation only). The 95 % interval is Wilson's for the "
        "converged fraction. *Against the paper*: agrees when at least 8 of 9 runs converged and the final "
        "average error is at most the paper's (for the paper's \"Diverged\": when none converged); the "
        "differences are explained in docs/findings.md#table1 (docs/report.md#final-average).\n\n";
  Table1PaperRows(md, rep.table1);
  md << "\n**What the paper reports.** " << PaperTable1Text() << "\n\n";
  md << "Initial errors of Table I (mm): ";
  std::string last;
  bool first = true;
  for (const auto& e : PaperTable1())
    if (e.case_name != last) {
      md << (first ? "" : ", ") << e.case_name << " " << e.initial_error_mm;
      last = e.case_name;
      first = false;
    }
  md << ". The paper's PID entries \"> 33\" and \"> 30\" are lower bounds (the run diverged).\n\n";
  if (!rep.table1_by_variant.empty()) {
    md << "### By other labels\n\nThe cells above split by the runs' other labels (manipulated point, "
          "variant, ...), seeds pooled.\n\n";
    Table1VariantRows(md, rep.table1_by_variant);
    md << "\n";
  }
}

void StatusSection(std::ostringstream& md, const Report& rep) {
  md << "## Status of the runs\n\n";
  const auto& known = KnownStatuses();
  std::vector<std::string> shown;
  for (const auto& s : rep.statuses)
    if (RankIn(known, s) < known.size() || rep.status_counts.count(s)) shown.push_back(s);
  md << "| runs |";
  for (const auto& s : shown) md << " " << s << " |";
  md << " total |\n|---|";
  for (size_t i = 0; i <= shown.size(); ++i) md << "---:|";
  md << "\n";
  auto status_row = [&](const std::string& title, const std::map<std::string, int>& counts, int total) {
    md << "| " << Cellify(title) << " |";
    for (const auto& s : shown) {
      const auto it = counts.find(s);
      md << " " << (it == counts.end() ? 0 : it->second) << " |";
    }
    md << " " << total << " |\n";
  };
  for (const auto& c : rep.table1)
    if (c.n > 0) status_row(c.case_name + " " + ControllerTitle(c.controller), c.status_counts, c.n);
  for (const auto& c : rep.fig7)
    if (c.n > 0) status_row("Fig. 7 " + c.fig7_config, c.status_counts, c.n);
  status_row("all", rep.status_counts, static_cast<int>(rep.set.runs.size()));
  md << "\n";
}

// The plans beside the outcomes (docs/report.md#prediction): the confusion table per
// controller, then each planned run's prediction beside what it did.
void PredictionSection(std::ostringstream& md, const Report& rep) {
  if (rep.planned_runs == 0) return;
  md << "## Prediction beside outcome\n\n";
  md << rep.planned_runs << " run" << (rep.planned_runs == 1 ? "" : "s")
     << " carry the plan made before them from the coarse model alone (`softservo run --plan`, summary.json "
        "`plan`): predicted feasible (the predicted residual within the band) or infeasible, against what the run "
        "did: converged; not converged (the loop ran and ended otherwise); no outcome (refused before motion, or "
        "the loop never ran).\n\n";
  md << "| controller | predicted | converged | not converged | no outcome | runs |\n";
  md << "|---|---|---:|---:|---:|---:|\n";
  for (const auto& t : rep.prediction) {
    const std::string title = t.controller == "all" ? "all" : ControllerTitle(t.controller);
    for (const auto& [name, c] : {std::pair<const char*, const PredictionCounts&>{"feasible", t.feasible},
                                  std::pair<const char*, const PredictionCounts&>{"infeasible", t.infeasible}})
      md << "| " << Cellify(title) << " | " << name << " | " << c.converged << " | " << c.not_converged << " | "
         << c.no_outcome << " | " << c.total() << " |\n";
  }
  md << "\n";
  for (const auto& t : rep.prediction)
    md << "- " << Cellify(t.controller == "all" ? "all" : ControllerTitle(t.controller)) << ": the prediction named "
       << "the outcome of " << t.agree() << " of " << t.with_outcome() << " runs with an outcome ("
       << t.feasible.converged << " feasible and converged, " << t.infeasible.not_converged
       << " infeasible and not converged; " << t.feasible.not_converged << " predicted feasible did not converge, "
       << t.infeasible.converged << " predicted infeasible converged).\n";
  md << "\n| run | case | controller | predicted | residual (mm) | ‖F‖ (N) | binds | status | final ‖e‖ (mm) | "
        "max ‖F‖ (N) |\n";
  md << "|---|---|---|---|---:|---:|---|---|---:|---:|\n";
  for (const auto& r : rep.set.runs) {
    if (!r.plan) continue;
    const bool ran = r.has_summary && r.frames > 0;
    md << "| " << Cellify(r.run_id) << " | " << Cellify(r.case_name) << " | " << Cellify(ControllerTitle(r.controller))
       << " | " << (r.plan->feasible ? "feasible" : "infeasible") << (r.plan->converged ? "" : " (not converged)")
       << " | " << Fmt(r.plan->residual_mm, 2) << " | " << Fmt(r.plan->force_n, 1) << " | "
       << Cellify(r.plan->binding.empty() ? "–" : r.plan->binding) << " | " << Cellify(r.status) << " | "
       << (ran ? Fmt(r.final_error_mm, 2) : "–") << " | " << (ran ? Fmt(r.max_force_n, 1) : "–") << " |\n";
  }
  md << "\n";
}

// The stall rule's margin (docs/report.md#stall-margin): over the converged runs, the
// longest stretch without progress against /loop/stall_time_s.
void StallMarginSection(std::ostringstream& md, const Report& rep) {
  if (rep.stall_margin_runs == 0) return;
  md << "## The stall rule's margin\n\n";
  md << "Over the " << rep.stall_margin_runs << " converged run" << (rep.stall_margin_runs == 1 ? "" : "s")
     << " with a time series or the summary's key: the longest stretch without progress of ‖e‖ (the stall "
        "rule's watch: ‖e‖ above 2 × the band and not 10 % below its value at the last progress) against "
        "`/loop/stall_time_s`. A converged run that comes close to the rule's time could have been stopped "
        "as `stalled`. **Smallest margin: ";
  if (std::isinf(rep.min_stall_margin)) md << "no converged run ever went a frame without progress";
  else
    md << Fmt(rep.min_stall_margin, 1) << "×** (" << Cellify(rep.min_stall_margin_run) << ": "
       << Fmt(rep.min_stall_margin_longest_s, 2) << " s of " << Fmt(rep.min_stall_margin_stall_time_s, 1) << " s)";
  md << ".\n\n";
  md << "| case | controller | converged runs | longest without progress (s) | max (s) | smallest margin | its run |\n";
  md << "|---|---|---:|---:|---:|---:|---|\n";
  for (const auto& c : rep.table1) {
    if (c.converged_longest_no_progress_s.n == 0) continue;
    md << "| " << Cellify(c.case_name) << " | " << Cellify(ControllerTitle(c.controller)) << " | "
       << c.converged_longest_no_progress_s.n << " | " << MeanStd(c.converged_longest_no_progress_s, 2) << " | "
       << Fmt(c.converged_longest_no_progress_s.max, 2) << " | "
       << (std::isinf(c.min_stall_margin) ? std::string("∞") : Fmt(c.min_stall_margin, 1) + "×") << " | "
       << Cellify(c.min_stall_margin_run.empty() ? "–" : c.min_stall_margin_run) << " |\n";
  }
  md << "\n";
}

void FigSevenSection(std::ostringstream& md, const Report& rep) {
  if (rep.fig7.empty()) return;
  md << "## Fig. 7: five controller configurations on L-F\n\n";
  md << "The paper gives Fig. 7 as curves only (no numbers); its words for each curve (Section IV) are in "
        "the last column.\n\n";
  SensingSentence(md, rep.fig7);
  md << "| configuration | paper colour | n | status | final ‖e‖ (mm) | true final ‖e‖ (mm) | time to 1 mm (s) | "
        "max ‖F‖ (N) | "
        "the paper says |\n";
  md << "|---|---|---:|---|---:|---:|---:|---:|---|\n";
  for (const auto& c : rep.fig7) {
    const Fig7Paper* p = FindFig7(c.fig7_config);
    md << "| " << Cellify(c.fig7_config) << (p ? std::string(" (") + p->what + ")" : "") << " | "
       << (p ? p->colour : "–") << " | " << c.n << " | ";
    if (c.n == 0) md << "no runs | | | | |";
    else
      md << Cellify(StatusSummary(c)) << " | " << MeanStd(c.final_error_mm, 2) << " | "
         << MeanStd(c.final_true_error_mm, 2) << " | " << MeanStd(c.time_to_1mm_s, 1) << " (" << c.time_to_1mm_s.n << "/" << c.n << ") | "
         << MeanStd(c.max_force_n, 1) << " |";
    md << " " << (p ? std::string("\"") + p->paper_says + "\"" : "not in the paper") << " |\n";
  }
  md << "\n";
}

void FailedSection(std::ostringstream& md, const Report& rep) {
  std::vector<const RunRecord*> failed;
  for (const auto& r : rep.set.runs)
    if (r.run_status != RunStatus::kConverged) failed.push_back(&r);
  md << "## Runs that did not converge\n\n";
  if (failed.empty()) {
    md << "None: every run converged.\n\n";
    return;
  }
  md << "| run | case | controller | status | final ‖e‖ (mm) | true final ‖e‖ (mm) | max ‖F‖ (N) | reason |\n";
  md << "|---|---|---|---|---:|---:|---:|---|\n";
  for (const RunRecord* r : failed) {
    const bool ran = r->has_summary && r->frames > 0;
    md << "| " << Cellify(r->run_id) << " | " << Cellify(r->case_name) << " | "
       << Cellify(r->fig7_config.empty() ? ControllerTitle(r->controller) : "Fig. 7 " + r->fig7_config) << " | "
       << Cellify(r->status) << " | " << (ran ? Fmt(r->final_error_mm, 2) : "–") << " | "
       << (ran && std::isfinite(r->final_true_error_mm) ? Fmt(r->final_true_error_mm, 2) : "–") << " | "
       << (ran ? Fmt(r->max_force_n, 1) : "–") << " | " << Cellify(r->reason.empty() ? "–" : r->reason) << " |\n";
  }
  md << "\n";
}

// The labels fallback and the problems.
void ProblemsSection(std::ostringstream& md, const Report& rep) {
  int derived = 0;
  for (const auto& r : rep.set.runs)
    if (!r.labels_from_run_json) ++derived;
  if (derived > 0)
    md << derived << " run" << (derived == 1 ? "" : "s")
       << " had no usable run.json: case taken from the folder or scenario name (S-N, S-F, L-N, L-F, "
          "else unknown), controller from config.json /controller/type.\n\n";
  if (!rep.set.problems.empty()) {
    md << "## Problems\n\nThese files could not be used; a run whose summary.json is unusable is left out of "
          "every number above.\n\n";
    for (const auto& p : rep.set.problems) md << "- `" << p.path << "`: " << Cellify(p.message) << "\n";
    md << "\n";
  }
}

void PlotsSection(std::ostringstream& md, const MarkdownContext& ctx) {
  md << "## Plots\n\n";
  if (ctx.plots.empty()) {
    md << "No plots: " << (ctx.plots_note.empty() ? "no run has a time series" : ctx.plots_note) << ".\n";
    return;
  }
  md << "Error norm on a log scale (the errors span 0.1–60 mm and the band is 1 mm), the 1 mm band "
        "shaded and its edge dashed as in the paper's Fig. 5c; one line per run, coloured by controller "
        "(PA blue, PID red dashed, Jacobian green dash-dot), ending in a dot if the run converged and a "
        "cross otherwise. Force on a linear scale with the paper's max ‖F‖ of PA and PID dotted. Fig. 7: "
        "mean over the runs (seeds) of each configuration, in the paper's colours, the min–max range "
        "shaded; thin where some runs have already stopped.\n\n";
  for (const auto& p : ctx.plots) {
    const std::string name = fs::path(p).stem().string();
    md << "![" << name << "](" << p << ")\n\n";
  }
}

json PaperEntryJson(const PaperEntry& p) {
  return {{"initial_error_mm", p.initial_error_mm},
          {"final_error_text", p.final_error_text},
          {"final_error_mm", p.final_error_mm ? json(*p.final_error_mm) : json(nullptr)},
          {"max_force_text", p.max_force_text},
          {"max_force_n", p.max_force_n}};
}

json RunJson(const RunRecord& r) {
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  json rj = {{"key", r.key},
             {"run_id", r.run_id},
             {"case", r.case_name},
             {"controller", r.controller},
             {"labels", r.labels},
             {"labels_from_run_json", r.labels_from_run_json},
             {"status", r.status},
             {"reason", r.reason},
             {"final_error_mm", r.has_summary ? num(r.final_error_mm) : json(nullptr)},
             {"final_true_error_mm", r.has_summary ? num(r.final_true_error_mm) : json(nullptr)},
             {"max_force_n", r.has_summary ? num(r.max_force_n) : json(nullptr)},
             {"final_average_error_mm", num(r.final_average_error_mm)},
             {"final_average_true_error_mm", num(r.final_average_true_error_mm)},
             {"longest_no_progress_s", num(r.longest_no_progress_s)},
             {"stall_time_s", num(r.stall_time_s)},
             {"time_to_1mm_s", r.time_to_1mm_s ? json(*r.time_to_1mm_s) : json(nullptr)},
             {"frames", r.frames}};
  if (!r.fig7_config.empty()) rj["fig7_config"] = r.fig7_config;
  if (!r.variant.empty()) rj["variant"] = r.variant;
  if (r.plan)
    rj["plan"] = {{"feasible", r.plan->feasible},     {"converged", r.plan->converged},
                  {"residual_mm", num(r.plan->residual_mm)}, {"force_n", num(r.plan->force_n)},
                  {"binding", r.plan->binding},       {"reason", r.plan->reason}};
  return rj;
}

}  // namespace

std::string StatusSummary(const CellStats& c) {
  std::string s;
  for (const auto& [k, v] : c.status_counts) s += (s.empty() ? "" : ", ") + std::to_string(v) + " " + k;
  return s.empty() ? "–" : s;
}

std::string ReportMarkdown(const Report& rep, const MarkdownContext& ctx) {
  std::ostringstream md;
  Preamble(md, rep, ctx);
  TableOneSection(md, rep);
  StatusSection(md, rep);
  PredictionSection(md, rep);
  StallMarginSection(md, rep);
  FigSevenSection(md, rep);
  FailedSection(md, rep);
  ProblemsSection(md, rep);
  PlotsSection(md, ctx);
  return md.str();
}

json ReportJson(const Report& rep, const MarkdownContext& ctx) {
  json j;
  j["command"] = ctx.command;
  j["layout"] = rep.set.layout;
  j["versions"] = rep.versions;
  j["num_runs"] = rep.set.runs.size();
  if (!rep.set.pending.empty()) j["pending_runs"] = rep.set.pending.size();  // not counted in num_runs
  j["status_counts"] = rep.status_counts;
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  j["stall_margin"] = {{"converged_runs", rep.stall_margin_runs},
                       {"min", MarginJson(rep.min_stall_margin)},
                       {"run", rep.min_stall_margin_run},
                       {"longest_no_progress_s", num(rep.min_stall_margin_longest_s)},
                       {"stall_time_s", num(rep.min_stall_margin_stall_time_s)}};
  auto counts = [](const PredictionCounts& c) {
    return json{{"converged", c.converged}, {"not_converged", c.not_converged}, {"no_outcome", c.no_outcome}};
  };
  j["prediction"] = {{"planned_runs", rep.planned_runs}, {"tables", json::array()}};
  for (const auto& t : rep.prediction)
    j["prediction"]["tables"].push_back({{"controller", t.controller},
                                         {"feasible", counts(t.feasible)},
                                         {"infeasible", counts(t.infeasible)},
                                         {"agree", t.agree()},
                                         {"with_outcome", t.with_outcome()}});
  j["table1"] = json::array();
  for (const auto& c : rep.table1) {
    json cj = CellJson(c);
    const PaperEntry* p = FindPaperEntry(c.case_name, c.controller_type);
    if (p) cj["paper"] = PaperEntryJson(*p);
    if (c.n > 0) cj["against_paper"] = AgainstPaper(c, p);
    j["table1"].push_back(cj);
  }
  j["table1_by_variant"] = json::array();
  for (const auto& c : rep.table1_by_variant)
    if (c.n > 0) j["table1_by_variant"].push_back(CellJson(c));
  j["fig7"] = json::array();
  for (const auto& c : rep.fig7) {
    json cj = CellJson(c);
    if (const Fig7Paper* p = FindFig7(c.fig7_config)) cj["paper"] = {{"colour", p->colour}, {"says", p->paper_says}};
    j["fig7"].push_back(cj);
  }
  j["runs"] = json::array();
  for (const auto& r : rep.set.runs) j["runs"].push_back(RunJson(r));
  j["problems"] = json::array();
  for (const auto& p : rep.set.problems) j["problems"].push_back({{"path", p.path}, {"message", p.message}});
  j["plots"] = ctx.plots;
  if (!ctx.plots_note.empty()) j["plots_note"] = ctx.plots_note;
  return j;
}

}  // namespace softservo::report

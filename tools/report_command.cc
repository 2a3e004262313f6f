#include "tools/report_command.h"

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>

#include "io/run_output.h"

namespace softservo::report {
namespace {

namespace fs = std::filesystem;

std::string ShellQuote(const std::string& s) {
  bool plain = !s.empty();
  for (char ch : s)
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || std::string("/._-+=:,@").find(ch) != std::string::npos))
      plain = false;
  if (plain) return s;
  std::string out = "'";
  for (char ch : s) out += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return out + "'";
}

// The command line that regenerates the report (in report.md and report.json).
std::string CommandLine(const ReportOptions& opt) {
  std::string command = "softservo report " + ShellQuote(opt.dir);
  if (!opt.out.empty()) command += " --out " + ShellQuote(opt.out);
  if (opt.no_plots) command += " --no-plots";
  return command;
}

// The runs, or nullopt with the exit code's message printed (no runs; --strict with problems).
std::optional<RunSet> Collect(const ReportOptions& opt) {
  RunSet set;
  try {
    set = CollectRuns(opt.dir);
  } catch (const ReportError& e) {
    std::cerr << "softservo report: " << e.what() << "\n";
    return std::nullopt;
  }
  for (const auto& p : set.problems)
    std::cerr << "softservo report: " << (opt.strict ? "error" : "warning") << ": "
              << (fs::path(opt.dir) / p.path).generic_string() << ": " << p.message << "\n";
  if (opt.strict && !set.problems.empty()) {
    std::cerr << "softservo report: --strict: " << set.problems.size() << " unusable file(s); nothing written\n";
    return std::nullopt;
  }
  return set;
}

void PrintSummaryLine(const Report& rep, const fs::path& out, const MarkdownContext& ctx) {
  int converged = 0;
  for (const auto& r : rep.set.runs) converged += r.run_status == RunStatus::kConverged;
  std::printf("%zu run%s (%d converged), %zu problem(s); wrote %s/report.md, report.json%s\n", rep.set.runs.size(),
              rep.set.runs.size() == 1 ? "" : "s",
              converged, rep.set.problems.size(), out.generic_string().c_str(),
              ctx.plots.empty() ? "" : (" and " + std::to_string(ctx.plots.size()) + " plot(s)").c_str());
}

}  // namespace

int RunReport(const ReportOptions& opt) {
  std::optional<RunSet> set = Collect(opt);
  if (!set) return 2;
  const Report rep = ComputeReport(std::move(*set));
  const fs::path out = opt.out.empty() ? fs::path(opt.dir) : fs::path(opt.out);
  MarkdownContext ctx;
  ctx.command = CommandLine(opt);
  int code = 0;
  try {
    std::error_code ec;
    fs::create_directories(out, ec);
    if (ec) throw std::runtime_error(out.string() + ": cannot create: " + ec.message());
    if (opt.no_plots) {
      ctx.plots_note = "--no-plots";
    } else {
      PlotsDrawn drawn = DrawPlots(rep, out.string(), opt.plot_script, opt.python);
      ctx.plots = std::move(drawn.plots);
      ctx.plots_note = drawn.note;
      if (drawn.failed) code = 3;
    }
    io::WriteFileAtomic((out / "report.json").string(), ReportJson(rep, ctx).dump(2) + "\n");
    io::WriteFileAtomic((out / "report.md").string(), ReportMarkdown(rep, ctx));
  } catch (const std::exception& e) {
    std::cerr << "softservo report: " << e.what() << "\n";
    return 3;
  }
  if (!opt.quiet) PrintSummaryLine(rep, out, ctx);
  return code;
}

}  // namespace softservo::report

namespace softservo {

void AddReportCommand(CLI::App& app) {
  auto opt = std::make_shared<report::ReportOptions>();
  CLI::App* cmd = app.add_subcommand(
      "report", "Summarise a sweep (or run folders): report.md with Table I, Fig. 7, statuses, plots; report.json");
  cmd->add_option("dir", opt->dir, "Sweep folder, folder of run folders, or one run folder")->required();
  cmd->add_option("--out,-o", opt->out, "Report folder (default: DIR)");
  cmd->add_flag("--no-plots", opt->no_plots, "Do not draw the PNG plots");
  cmd->add_flag("--strict", opt->strict, "Fail (exit 2) if any run file is unusable, instead of skipping it");
  cmd->add_option("--plot-script", opt->plot_script,
                  "Plotting script (default $SOFTSERVO_REPORT_PLOTS, else the source tree's tools/report_plots.py)");
  cmd->add_option("--python", opt->python, "Python interpreter with matplotlib (default /usr/bin/python3)");
  cmd->add_flag("--quiet,-q", opt->quiet, "No summary line");
  cmd->callback([opt] {
    const int code = report::RunReport(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

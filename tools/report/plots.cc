#include "tools/report/plots.h"

#include <spawn.h>
#include <sys/wait.h>

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <iterator>
#include <map>
#include <set>

#include "io/run_output.h"
#include "tools/report/paper.h"
#include "tools/report/render.h"

#ifndef SOFTSERVO_SOURCE_DIR
#define SOFTSERVO_SOURCE_DIR "."
#endif

extern char** environ;

namespace softservo::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using RelPath = std::function<std::string(const fs::path&)>;
using RunsByKey = std::map<std::string, const RunRecord*>;

// The controller groups (colour, line style, legend order). A controller label beyond the
// three (a variant such as "pa-dls") gets its own group, colour and legend entry, in the
// order of the table; "other" stays as the fallback. Returns those extra groups.
std::set<std::string> AddGroups(const Report& rep, json& m) {
  m["groups"] = {
      {"pa", {{"label", "PA (proposed)"}, {"short", "PA"}, {"color", "#1f77b4"}, {"style", "-"}}},
      {"pid", {{"label", "PID"}, {"short", "PID"}, {"color", "#d62728"}, {"style", "--"}}},
      {"jacobian", {{"label", "Jacobian (model-free)"}, {"short", "Jacobian"}, {"color", "#2ca02c"}, {"style", "-."}}},
      {"other", {{"label", "other controller"}, {"short", "other"}, {"color", "#7f7f7f"}, {"style", ":"}}},
  };
  m["group_order"] = {"pa", "pid", "jacobian"};  // legend order (JSON objects are sorted)
  const auto& known = PaperControllers();
  const char* palette[] = {"#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#ff7f0e"};
  std::set<std::string> extra;
  for (const auto& c : rep.table1) {
    const std::string& ct = c.controller;
    if (RankIn(known, ct) < known.size() || ct.empty() || ct == "other" || extra.count(ct)) continue;
    const std::string colour = palette[extra.size() % std::size(palette)];
    m["groups"][ct] = {{"label", ct}, {"short", ct}, {"color", colour}, {"style", "-"}};
    m["group_order"].push_back(ct);
    extra.insert(ct);
  }
  m["group_order"].push_back("other");
  return extra;
}

// One panel of the per-case plots: the case's runs that have a time series, and the
// paper's max |F| of this case as reference lines on the force plot. null if no series.
json CasePanel(const Report& rep, const std::string& cs, const std::set<std::string>& extra, RunsByKey& by_key,
               const RelPath& rel) {
  const auto& known = PaperControllers();
  json series = json::array();
  for (const auto& c : rep.table1) {
    if (c.case_name != cs) continue;
    for (const auto& k : c.run_keys) {
      const RunRecord* r = by_key[k];
      if (!r->has_timeseries) continue;
      const std::string group =
          RankIn(known, r->controller) < known.size() || extra.count(r->controller) ? r->controller : "other";
      series.push_back({{"path", rel(r->folder)}, {"label", r->run_id}, {"group", group}, {"status", r->status}});
    }
  }
  if (series.empty()) return nullptr;
  std::string title = cs;
  if (const PaperEntry* p = FindPaperEntry(cs, "pa")) title += ", initial error " + p->initial_error_mm + " mm";
  json refs = json::array();
  for (const auto& ct : {"pa", "pid"})
    if (const PaperEntry* p = FindPaperEntry(cs, ct))
      refs.push_back({{"value", p->max_force_n},
                      {"group", ct},
                      {"label", std::string("paper ") + ControllerTitle(ct) + " " + p->max_force_text + " N"}});
  return {{"title", title}, {"series", series}, {"refs", refs}};
}

// Per case: error and force, one panel per case that has a time series.
void AddCasePlots(const Report& rep, const std::set<std::string>& extra, RunsByKey& by_key, const RelPath& rel,
                  const fs::path& pdir, json& m) {
  std::vector<std::string> order;
  for (const auto& c : rep.table1)
    if (RankIn(order, c.case_name) == order.size()) order.push_back(c.case_name);
  json panels = json::array();
  for (const std::string& cs : order)
    if (json panel = CasePanel(rep, cs, extra, by_key, rel); !panel.is_null()) panels.push_back(panel);
  if (panels.empty()) return;
  m["plots"].push_back({{"kind", "by_case"},
                        {"quantity", "error"},
                        {"file", rel(pdir / "error_vs_time.png")},
                        {"title", "Feature error norm vs time (Table I runs)"},
                        {"ylabel", "‖e‖ (mm)"},
                        {"logy", true},
                        {"panels", panels}});
  m["plots"].push_back({{"kind", "by_case"},
                        {"quantity", "force"},
                        {"file", rel(pdir / "force_vs_time.png")},
                        {"title", "Contact force vs time (Table I runs)"},
                        {"ylabel", "‖F‖ (N)"},
                        {"logy", false},
                        {"panels", panels}});
}

// Fig. 7: one curve per configuration (mean over its runs).
void AddFigSevenPlot(const Report& rep, RunsByKey& by_key, const RelPath& rel, const fs::path& pdir, json& m) {
  json curves = json::array();
  bool any_series = false;
  for (const auto& c : rep.fig7) {
    const Fig7Paper* p = FindFig7(c.fig7_config);
    json paths = json::array();
    for (const auto& k : c.run_keys)
      if (by_key[k]->has_timeseries) paths.push_back(rel(by_key[k]->folder));
    any_series = any_series || !paths.empty();
    std::string note;
    if (c.n == 0) note = "no runs";
    else if (paths.empty()) note = StatusSummary(c) + ", no time series";
    curves.push_back({{"config", c.fig7_config},
                      {"label", c.fig7_config + (p ? std::string(" (") + p->what + ")" : "")},
                      {"color", p ? p->colour : "#7f7f7f"},
                      {"paths", paths},
                      {"note", note}});
  }
  if (!any_series) return;
  m["plots"].push_back({{"kind", "fig7"},
                        {"quantity", "error"},
                        {"file", rel(pdir / "fig7_error.png")},
                        {"title", "Fig. 7: error norm on L-F, five controller configurations"},
                        {"ylabel", "‖e‖ (mm)"},
                        {"logy", true},
                        {"curves", curves}});
}

std::string PlotScript(const std::string& script) {
  if (!script.empty()) return script;
  if (const char* e = std::getenv("SOFTSERVO_REPORT_PLOTS"); e && *e) return e;
  return std::string(SOFTSERVO_SOURCE_DIR) + "/tools/report_plots.py";
}

}  // namespace

int Spawn(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = 0;
  if (posix_spawn(&pid, argv[0], nullptr, nullptr, argv.data(), environ) != 0) return -1;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return -1;
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  return 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
}

json PlotManifest(const Report& rep, const std::string& manifest_dir, const std::string& plots_dir) {
  const fs::path mdir = fs::absolute(manifest_dir).lexically_normal();
  const fs::path pdir = fs::absolute(plots_dir).lexically_normal();
  const RelPath rel = [&](const fs::path& p) {
    std::string r = fs::absolute(p).lexically_normal().lexically_relative(mdir).generic_string();
    return r.empty() ? std::string(".") : r;
  };
  json m;
  m["band_mm"] = 1.0;
  m["dpi"] = 150;
  const std::set<std::string> extra = AddGroups(rep, m);
  m["plots"] = json::array();
  RunsByKey by_key;
  for (const auto& r : rep.set.runs) by_key[r.key] = &r;
  AddCasePlots(rep, extra, by_key, rel, pdir, m);
  AddFigSevenPlot(rep, by_key, rel, pdir, m);
  return m;
}

PlotsDrawn DrawPlots(const Report& rep, const std::string& report_dir, const std::string& script_option,
                     const std::string& python) {
  PlotsDrawn drawn;
  std::error_code ec;
  const fs::path out(report_dir);
  const fs::path plots = out / "plots";
  fs::create_directories(plots, ec);
  if (ec) throw std::runtime_error(plots.string() + ": cannot create: " + ec.message());
  const json manifest = PlotManifest(rep, plots.string(), plots.string());
  if (manifest["plots"].empty()) {
    drawn.note = "no run has a time series";
    return drawn;
  }
  const std::string manifest_path = (plots / "plots.json").string();
  io::WriteFileAtomic(manifest_path, manifest.dump(2) + "\n");
  const std::string script = PlotScript(script_option);
  const std::vector<std::string> args = {python, script, manifest_path, "--quiet"};
  const int rc = fs::exists(script, ec) ? Spawn(args) : -2;
  if (rc != 0) {
    drawn.note = rc == -2   ? "the plotting script " + script + " is missing"
                 : rc == -1 ? "could not start " + python
                            : "tools/report_plots.py failed (exit " + std::to_string(rc) + ", see stderr)";
    std::cerr << "softservo report: plots not made: " << drawn.note << "\n";
    drawn.failed = true;
    return drawn;
  }
  for (const auto& p : manifest["plots"]) {
    const fs::path png = plots / p["file"].get<std::string>();
    if (fs::is_regular_file(png, ec) && fs::file_size(png, ec) > 0)
      drawn.plots.push_back(png.lexically_normal().lexically_relative(out).generic_string());
  }
  return drawn;
}

}  // namespace softservo::report

#include "tools/compare_command.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/csv.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "tools/report/plots.h"

#ifndef SOFTSERVO_SOURCE_DIR
#define SOFTSERVO_SOURCE_DIR "."
#endif

namespace softservo::compare {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CompareError(path.string() + ": cannot read");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// summary.json's /model/coarse keys that say which coarse model and feature a run used
constexpr const char* kModelIdentity[] = {"nodes", "tets", "springs", "manipulated_node", "feature", "rest_state_hash"};

double SummaryNumber(const json& s, const std::string& key, const std::string& path) {
  if (!s.contains(key) || !s[key].is_number())
    throw CompareError(path + ": /" + key + ": expected a number, got " + (s.contains(key) ? s[key].dump() : "nothing"));
  return s[key].get<double>();
}

std::string SummaryString(const json& s, const std::string& key) {
  return s.contains(key) && s[key].is_string() ? s[key].get<std::string>() : std::string();
}

void ReadSummary(const fs::path& folder, RunFigures& r) {
  const std::string path = (folder / "summary.json").string();
  if (!fs::is_regular_file(path)) throw CompareError(path + ": missing (is " + folder.string() + " a run folder?)");
  json s;
  try {
    s = io::ReadJsonFile(path);
  } catch (const io::ScenarioError& e) {
    throw CompareError(e.what());
  }
  if (!s.is_object()) throw CompareError(path + ": expected a JSON object");
  r.status = SummaryString(s, "status");
  if (r.status.empty()) throw CompareError(path + ": /status: expected a string");
  r.reason = SummaryString(s, "reason");
  r.scenario = SummaryString(s, "scenario");
  r.final_error_mm = SummaryNumber(s, "final_error_mm", path);
  r.max_force_n = SummaryNumber(s, "max_force_n", path);
  if (!s.contains("time_to_1mm_s")) throw CompareError(path + ": /time_to_1mm_s: missing (a number or null)");
  if (!s["time_to_1mm_s"].is_null()) r.time_to_1mm_s = SummaryNumber(s, "time_to_1mm_s", path);
  // the task: the rig's desired point, or a run's
  const json::json_pointer rig_desired("/rig/desired_mm"), run_desired("/desired_mm");
  const json::json_pointer at = s.contains(rig_desired) ? rig_desired : run_desired;
  if (s.contains(at)) {
    const json& d = s[at];
    if (!d.is_array() || d.size() != 3) throw CompareError(path + ": " + at.to_string() + ": expected [x, y, z] (mm), got " + d.dump());
    for (int c = 0; c < 3; ++c) r.desired_mm[c] = d[c].is_number() ? d[c].get<double>() : std::nan("");
  }
  const json::json_pointer model("/model/coarse");
  if (s.contains(model) && s[model].is_object())
    for (const char* key : kModelIdentity)
      if (s[model].contains(key)) r.model[key] = s[model][key];
}

void ReadFinalWindow(const fs::path& folder, RunFigures& r) {
  const fs::path path = folder / "config.json";
  if (!fs::is_regular_file(path)) return;
  try {
    const json c = io::ReadJsonFile(path.string());
    const json::json_pointer p("/loop/final_window_s");
    if (c.is_object() && c.contains(p) && c[p].is_number() && c[p].get<double>() > 0) r.final_window_s = c[p].get<double>();
  } catch (const io::ScenarioError& e) {
    throw CompareError(e.what());
  }
}

void ReadTimeseries(const fs::path& folder, RunFigures& r) {
  const fs::path path = folder / "timeseries.csv";
  if (!fs::is_regular_file(path)) throw CompareError(path.string() + ": missing (is " + folder.string() + " a run folder?)");
  const std::vector<std::vector<std::string>> rows = io::ParseCsv(ReadText(path));
  if (rows.empty()) throw CompareError(path.string() + ":1: empty file (expected a header line)");
  const std::vector<std::string>& header = rows[0];
  std::vector<int> col;
  for (const char* name : {"t_s", "err_norm_mm", "force_n", "model_drift_mm", "stamp_s"}) {
    const auto it = std::find(header.begin(), header.end(), name);
    if (it == header.end()) throw CompareError(path.string() + ":1: header lacks column " + name);
    col.push_back(static_cast<int>(it - header.begin()));
  }
  std::vector<double>* series[] = {&r.t_s, &r.error_mm, &r.force_n, &r.drift_mm, &r.stamp_s};
  for (size_t k = 1; k < rows.size(); ++k) {
    if (rows[k].size() != header.size())
      throw CompareError(path.string() + ":" + std::to_string(k + 1) + ": expected " + std::to_string(header.size()) +
                         " fields, got " + std::to_string(rows[k].size()));
    for (int c = 0; c < 5; ++c) {
      const std::string& field = rows[k][col[c]];
      char* end = nullptr;
      const double v = std::strtod(field.c_str(), &end);
      if (field.empty() || *end != '\0')
        throw CompareError(path.string() + ":" + std::to_string(k + 1) + ": column " + header[col[c]] +
                           ": not a number: '" + field + "'");
      series[c]->push_back(v);
    }
    if (k > 1 && !(r.t_s[k - 1] >= r.t_s[k - 2]))
      throw CompareError(path.string() + ":" + std::to_string(k + 1) + ": t_s goes backwards");
  }
  r.frames = static_cast<int>(r.t_s.size());
  // the stamps from the first one (the writer's own origin; a hand-made file's may differ)
  double first = std::nan(""), last = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < r.frames; ++k) {
    double& s = r.stamp_s[k];
    if (!std::isfinite(s)) {
      s = std::nan("");
      continue;
    }
    if (std::isnan(first)) first = s;
    s -= first;
    if (s < last) throw CompareError(path.string() + ":" + std::to_string(k + 2) + ": stamp_s goes backwards");
    last = s;
  }
  if (r.frames > 0 && std::isnan(first))
    throw CompareError(path.string() + ": no frame has a stamp (column stamp_s all nan)");
}

// The drift's final (mean over the final window, as final_error_mm is) and largest values,
// over the frames that have one.
void DriftFigures(RunFigures& r) {
  if (r.frames == 0) return;
  const double from = r.t_s.back() - r.final_window_s;
  double sum = 0;
  int n = 0;
  for (int k = 0; k < r.frames; ++k) {
    if (!std::isfinite(r.drift_mm[k])) continue;  // a frame without a correction
    r.drift_max_mm = std::max(r.drift_max_mm, r.drift_mm[k]);
    if (r.t_s[k] > from - 1e-12) sum += r.drift_mm[k], ++n;
  }
  r.drift_final_mm = n > 0 ? sum / n : 0.0;
}

json Optional(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }

json RunJson(const RunFigures& r) {
  return {{"folder", r.folder},          {"scenario", r.scenario},
          {"status", r.status},          {"reason", r.reason},
          {"final_error_mm", r.final_error_mm}, {"time_to_1mm_s", Optional(r.time_to_1mm_s)},
          {"max_force_n", r.max_force_n}, {"frames", r.frames},
          {"simulated_s", r.frames ? r.t_s.back() : 0.0},
          {"model_drift_final_mm", r.drift_final_mm}, {"model_drift_max_mm", r.drift_max_mm}};
}

json CompareJson(const RunFigures& rig, const RunFigures& sim, const CurveDifference& d, const std::string& plot,
                 const std::string& plot_note) {
  std::optional<double> dt;
  if (rig.time_to_1mm_s && sim.time_to_1mm_s) dt = *rig.time_to_1mm_s - *sim.time_to_1mm_s;
  return {{"format", "softservo-compare"},
          {"version", 1},
          {"same_scenario", rig.scenario == sim.scenario},
          {"task",
           {{"note", "checked before comparing: the coarse model (/model/coarse) and the desired point"},
            {"model", rig.model},
            {"desired_mm_rig", {rig.desired_mm.x(), rig.desired_mm.y(), rig.desired_mm.z()}},
            {"desired_mm_sim", {sim.desired_mm.x(), sim.desired_mm.y(), sim.desired_mm.z()}},
            {"desired_gap_mm", (rig.desired_mm - sim.desired_mm).norm()}}},
          {"aligned_by", "stamp_s (each run's frame stamps from its first)"},
          {"rig", RunJson(rig)},
          {"sim", RunJson(sim)},
          {"difference",
           {{"note", "rig minus sim; time_to_1mm_s null unless both converged into the band"},
            {"final_error_mm", rig.final_error_mm - sim.final_error_mm},
            {"time_to_1mm_s", Optional(dt)},
            {"max_force_n", rig.max_force_n - sim.max_force_n},
            {"model_drift_final_mm", rig.drift_final_mm - sim.drift_final_mm},
            {"model_drift_max_mm", rig.drift_max_mm - sim.drift_max_mm}}},
          {"error_curves", {{"frames", d.frames}, {"rms_diff_mm", d.rms_mm}, {"max_diff_mm", d.max_mm}}},
          {"plot", plot},
          {"plot_note", plot_note}};
}

std::string Fmt(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}
std::string Fmt(const std::optional<double>& v, int digits) { return v ? Fmt(*v, digits) : "never"; }
std::string Signed(double v, int digits) { return (v >= 0 ? "+" : "") + Fmt(v, digits); }

std::string CompareMarkdown(const RunFigures& rig, const RunFigures& sim, const CurveDifference& d,
                            const std::string& plot, const std::string& plot_note) {
  std::ostringstream md;
  md << "# Rig run beside the simulator's prediction\n\n"
     << "- rig: `" << rig.folder << "` (" << (rig.scenario.empty() ? "?" : rig.scenario) << ")\n"
     << "- simulator: `" << sim.folder << "` (" << (sim.scenario.empty() ? "?" : sim.scenario) << ")\n";
  if (rig.scenario != sim.scenario) md << "- **the two runs name different scenarios**\n";
  md << "\n| | rig | simulator | rig − simulator |\n|---|---:|---:|---:|\n"
     << "| status | " << rig.status << " | " << sim.status << " | |\n"
     << "| final \\|e\\| (mm) | " << Fmt(rig.final_error_mm, 3) << " | " << Fmt(sim.final_error_mm, 3) << " | "
     << Signed(rig.final_error_mm - sim.final_error_mm, 3) << " |\n"
     << "| time to 1 mm (s) | " << Fmt(rig.time_to_1mm_s, 2) << " | " << Fmt(sim.time_to_1mm_s, 2) << " | "
     << (rig.time_to_1mm_s && sim.time_to_1mm_s ? Signed(*rig.time_to_1mm_s - *sim.time_to_1mm_s, 2) : "–") << " |\n"
     << "| max \\|F\\| (N) | " << Fmt(rig.max_force_n, 3) << " | " << Fmt(sim.max_force_n, 3) << " | "
     << Signed(rig.max_force_n - sim.max_force_n, 3) << " |\n"
     << "| model drift, final (mm) | " << Fmt(rig.drift_final_mm, 3) << " | " << Fmt(sim.drift_final_mm, 3) << " | "
     << Signed(rig.drift_final_mm - sim.drift_final_mm, 3) << " |\n"
     << "| model drift, max (mm) | " << Fmt(rig.drift_max_mm, 3) << " | " << Fmt(sim.drift_max_mm, 3) << " | "
     << Signed(rig.drift_max_mm - sim.drift_max_mm, 3) << " |\n"
     << "| frames | " << rig.frames << " | " << sim.frames << " | |\n\n";
  md << "One task: the same coarse model (`/model/coarse`), desired points " << Fmt((rig.desired_mm - sim.desired_mm).norm(), 3)
     << " mm apart.\n\n";
  if (d.frames > 0)
    md << "Error curves over the " << d.frames << " rig frames both runs cover, aligned by the frames' stamps "
       << "(`stamp_s`): |e_rig − e_sim| " << Fmt(d.rms_mm, 3) << " mm RMS, " << Fmt(d.max_mm, 3) << " mm at most.\n\n";
  md << "Final \\|e\\| and the drift's final value: means over the last `/loop/final_window_s`; the drift is "
        "`model_drift_mm` (RMS |p̂ − x_s| over the observed surface nodes).\n\n";
  if (!plot.empty()) md << "![error, force and drift](" << plot << ")\n";
  else md << "No plot: " << plot_note << ".\n";
  md << "\nRig: " << rig.reason << "  \nSimulator: " << sim.reason << "\n";
  return md.str();
}

std::string PlotScript(const std::string& script) {
  if (!script.empty()) return script;
  return std::string(SOFTSERVO_SOURCE_DIR) + "/tools/compare_plot.py";
}

}  // namespace

RunFigures ReadRunFigures(const std::string& folder, const std::string& what) {
  const fs::path dir(folder);
  if (!fs::exists(dir)) throw CompareError(what + " " + folder + ": no such run folder");
  if (!fs::is_directory(dir)) throw CompareError(what + " " + folder + ": not a folder");
  RunFigures r;
  r.folder = folder;
  ReadSummary(dir, r);
  ReadFinalWindow(dir, r);
  ReadTimeseries(dir, r);
  DriftFigures(r);
  return r;
}

CurveDifference ErrorCurveDifference(const RunFigures& rig, const RunFigures& sim) {
  CurveDifference d;
  // the simulator's curve over its stamped frames
  std::vector<double> ts, es;
  for (int k = 0; k < sim.frames; ++k)
    if (std::isfinite(sim.stamp_s[k])) ts.push_back(sim.stamp_s[k]), es.push_back(sim.error_mm[k]);
  if (ts.empty()) return d;
  double sum = 0;
  size_t j = 0;
  for (int k = 0; k < rig.frames; ++k) {
    const double t = rig.stamp_s[k];
    if (!std::isfinite(t) || t < ts.front() - 1e-9 || t > ts.back() + 1e-9) continue;
    while (j + 1 < ts.size() && ts[j + 1] < t) ++j;
    double e = es[j];
    if (j + 1 < ts.size() && ts[j + 1] > ts[j]) {
      const double a = std::clamp((t - ts[j]) / (ts[j + 1] - ts[j]), 0.0, 1.0);
      e = (1 - a) * es[j] + a * es[j + 1];
    }
    const double diff = std::abs(rig.error_mm[k] - e);
    if (!std::isfinite(diff)) continue;
    sum += diff * diff;
    d.max_mm = std::max(d.max_mm, diff);
    ++d.frames;
  }
  if (d.frames > 0) d.rms_mm = std::sqrt(sum / d.frames);
  return d;
}

std::string TaskMismatch(const RunFigures& rig, const RunFigures& sim, double desired_tolerance_mm) {
  const std::string both = " (RIG_RUN " + rig.folder + ", SIM_RUN " + sim.folder + ")";
  for (const RunFigures* r : {&rig, &sim})
    for (const char* key : kModelIdentity)
      if (!r->model.contains(key))
        return "cannot tell whether the runs are of one task: " + r->folder + "/summary.json: /model/coarse/" + key +
               ": missing (a run folder of an older softservo?)";
  for (const char* key : kModelIdentity)
    if (rig.model[key] != sim.model[key])
      return std::string("not the same task: the coarse models differ in /model/coarse/") + key + ": rig " +
             rig.model[key].dump() + ", sim " + sim.model[key].dump() + both +
             "; run the prediction on the rig's coarse mesh (--set /coarse/mesh_file=...) and scenario";
  for (const RunFigures* r : {&rig, &sim})
    if (!r->desired_mm.allFinite())
      return "cannot tell whether the runs are of one task: " + r->folder +
             "/summary.json: no finite desired point (/rig/desired_mm or /desired_mm)";
  const double gap = (rig.desired_mm - sim.desired_mm).norm();
  if (!(gap <= desired_tolerance_mm)) {
    char line[400];
    std::snprintf(line, sizeof line,
                  "not the same task: the desired points are %.3f mm apart (rig %.3f %.3f %.3f mm, sim %.3f %.3f %.3f "
                  "mm; at most %g mm, --desired-tolerance-mm)",
                  gap, rig.desired_mm.x(), rig.desired_mm.y(), rig.desired_mm.z(), sim.desired_mm.x(),
                  sim.desired_mm.y(), sim.desired_mm.z(), desired_tolerance_mm);
    char hint[200];
    std::snprintf(hint, sizeof hint, "; run the prediction with --set '/task/desired_mm=[%.17g, %.17g, %.17g]'",
                  rig.desired_mm.x(), rig.desired_mm.y(), rig.desired_mm.z());
    return line + both + hint;
  }
  return "";
}

int RunCompare(const CompareOptions& opt) {
  RunFigures rig, sim;
  try {
    rig = ReadRunFigures(opt.rig, "RIG_RUN");
    sim = ReadRunFigures(opt.sim, "SIM_RUN");
  } catch (const CompareError& e) {
    std::cerr << "softservo compare: " << e.what() << "; nothing written\n";
    return 2;
  }
  if (const std::string why = TaskMismatch(rig, sim, opt.desired_tolerance_mm); !why.empty()) {
    std::cerr << "softservo compare: " << why << "; nothing written\n";
    return 2;
  }
  const CurveDifference d = ErrorCurveDifference(rig, sim);
  const fs::path out(opt.out);
  int code = 0;
  try {
    std::error_code ec;
    fs::create_directories(out, ec);
    if (ec) throw std::runtime_error(out.string() + ": cannot create: " + ec.message());
    std::string plot, note = "--no-plot";
    if (!opt.no_plot) {
      const std::string script = PlotScript(opt.plot_script);
      const std::string png = (out / "compare.png").string();
      const int rc = fs::exists(script, ec) ? report::Spawn({opt.python, script, opt.rig, opt.sim, "--out", png}) : -2;
      if (rc == 0) {
        plot = "compare.png";
        note.clear();
      } else {
        note = rc == -2   ? "the plotting script " + script + " is missing"
               : rc == -1 ? "could not start " + opt.python
                          : "tools/compare_plot.py failed (exit " + std::to_string(rc) + ", see stderr)";
        std::cerr << "softservo compare: plot not made: " << note << "\n";
        code = 3;
      }
    }
    io::WriteFileAtomic((out / "compare.json").string(), CompareJson(rig, sim, d, plot, note).dump(2) + "\n");
    io::WriteFileAtomic((out / "compare.md").string(), CompareMarkdown(rig, sim, d, plot, note));
  } catch (const std::exception& e) {
    std::cerr << "softservo compare: " << e.what() << "\n";
    return 3;
  }
  if (!opt.quiet)
    std::printf("compare: final |e| rig %.3f mm, sim %.3f mm (%+.3f); max |F| %.3f / %.3f N; drift %.3f / %.3f mm -> %s\n",
                rig.final_error_mm, sim.final_error_mm, rig.final_error_mm - sim.final_error_mm, rig.max_force_n,
                sim.max_force_n, rig.drift_final_mm, sim.drift_final_mm, (out / "compare.md").string().c_str());
  return code;
}

}  // namespace softservo::compare

namespace softservo {

void AddCompareCommand(CLI::App& app) {
  auto opt = std::make_shared<compare::CompareOptions>();
  CLI::App* cmd = app.add_subcommand(
      "compare", "A rig run beside the simulator's prediction of the same task: compare.md, compare.json, compare.png");
  cmd->add_option("rig_run", opt->rig, "Run folder of `softservo rig`")->required();
  cmd->add_option("sim_run", opt->sim, "Run folder of `softservo run` on the same scenario and coarse model")->required();
  cmd->add_option("--out,-o", opt->out, "Folder to write compare.md, compare.json and compare.png to")->required();
  cmd->add_flag("--no-plot", opt->no_plot, "Do not draw compare.png");
  cmd->add_option("--plot-script", opt->plot_script, "Plotting script (default: the source tree's tools/compare_plot.py)");
  cmd->add_option("--python", opt->python, "Python interpreter with matplotlib (default /usr/bin/python3)");
  cmd->add_option("--desired-tolerance-mm", opt->desired_tolerance_mm,
                  "Refuse when the two runs' desired points are farther apart [mm]")
      ->check(CLI::Range(0.0, 100.0));
  cmd->add_flag("--quiet,-q", opt->quiet, "No summary line");
  cmd->callback([opt] {
    const int code = compare::RunCompare(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

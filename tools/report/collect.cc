#include "tools/report/collect.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "io/csv.h"
#include "io/run_output.h"

namespace softservo::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Parses a JSON object; on failure returns nullopt and adds a problem naming the file.
std::optional<json> ReadJsonObject(const fs::path& path, const std::string& rel, std::vector<Problem>& problems) {
  std::string text;
  try {
    text = ReadText(path);
  } catch (const std::exception&) {
    problems.push_back({rel, "cannot read the file"});
    return std::nullopt;
  }
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::parse_error& e) {
    // e.what() is "[json.exception.parse_error.101] parse error at line L, column C: ..."
    std::string what = e.what();
    const size_t at = what.find("] ");
    problems.push_back({rel, "invalid JSON: " + (at == std::string::npos ? what : what.substr(at + 2))});
    return std::nullopt;
  }
  if (!doc.is_object()) {
    problems.push_back({rel, std::string("expected a JSON object, got ") + doc.type_name()});
    return std::nullopt;
  }
  return doc;
}

std::string LabelText(const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

// "S-N" etc. as a separate token in name (not inside a longer word), else "".
std::string CaseToken(const std::string& name) {
  for (size_t i = 0; i + 3 <= name.size(); ++i) {
    const char a = name[i], b = name[i + 1], c = name[i + 2];
    if ((a != 'S' && a != 'L') || b != '-' || (c != 'N' && c != 'F')) continue;
    const bool left_ok = i == 0 || !std::isalnum(static_cast<unsigned char>(name[i - 1]));
    const bool right_ok = i + 3 == name.size() || !std::isalnum(static_cast<unsigned char>(name[i + 3]));
    if (left_ok && right_ok) return name.substr(i, 3);
  }
  return "";
}

struct IndexRow {
  std::string status, exit;
};

// runs.csv: run_id -> (status, exit). Problems if it cannot be read or lacks run_id.
std::map<std::string, IndexRow> ReadRunsCsv(const fs::path& path, const std::string& rel,
                                            std::vector<Problem>& problems) {
  std::map<std::string, IndexRow> out;
  std::string text;
  try {
    text = ReadText(path);
  } catch (const std::exception&) {
    problems.push_back({rel, "cannot read the file"});
    return out;
  }
  const auto rows = io::ParseCsv(text);
  if (rows.empty()) return out;
  const auto& header = rows[0];
  auto col = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  };
  const int id_col = col("run_id"), status_col = col("status"), exit_col = col("exit");
  if (id_col < 0) {
    problems.push_back({rel, "header has no run_id column (ignored)"});
    return out;
  }
  for (size_t r = 1; r < rows.size(); ++r) {
    const auto& row = rows[r];
    auto get = [&](int c) { return c >= 0 && c < static_cast<int>(row.size()) ? row[c] : std::string(); };
    if (get(id_col).empty()) continue;
    out[get(id_col)] = {get(status_col), get(exit_col)};
  }
  return out;
}

bool IsRunFolder(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p / "summary.json", ec) || fs::is_regular_file(p / "run.json", ec);
}

std::string Rel(const fs::path& p, const fs::path& root) {
  std::string r = p.lexically_relative(root).generic_string();
  return r.empty() ? "." : r;
}

// The results of a summary.json into r. Keys SummaryJson always writes must be there,
// typed; false (with a problem naming the file, the run skipped) if not.
bool ApplySummary(const json& s, const std::string& rel, RunRecord& r, std::vector<Problem>& problems) {
  std::vector<std::string> bad;
  // A run that ran its loop (converged, timeout, stalled, diverged, force_limit, sensing_lost)
  // has all four result keys, as `softservo run` writes them; a run that never ran
  // (unstable, error, or a record the sweep wrote for a crash) may lack them. A key
  // that is there must have its type whatever the status.
  if (!s.contains("status") || !s["status"].is_string() || s["status"].get<std::string>().empty())
    bad.push_back("status: expected a non-empty string, got " + (s.contains("status") ? s["status"].dump() : "nothing"));
  const std::string status = bad.empty() ? s["status"].get<std::string>() : "";
  const std::optional<RunStatus> run_status = ParseRunStatus(status);
  const bool loop_ran = LoopRan(run_status);
  auto number = [&](const char* key, bool allow_null) -> std::optional<double> {
    if (!s.contains(key)) {
      if (loop_ran) bad.push_back(std::string(key) + ": missing (status " + status + " needs it)");
      return std::nullopt;
    }
    const json& v = s[key];
    if (v.is_null() && (allow_null || !loop_ran)) return std::nullopt;
    if (!v.is_number() || !std::isfinite(v.get<double>())) {
      bad.push_back(std::string(key) + ": expected a finite number" + (allow_null ? " or null" : "") + ", got " +
                    v.dump());
      return std::nullopt;
    }
    return v.get<double>();
  };
  const auto fe = number("final_error_mm", false);
  const auto mf = number("max_force_n", false);
  const auto tt = number("time_to_1mm_s", true);
  // the truth's final error: simulation only (null on the rig, absent in older summaries)
  std::optional<double> fte;
  if (s.contains("final_true_error_mm") && !s["final_true_error_mm"].is_null()) fte = number("final_true_error_mm", true);
  // Table I's final average error (newer summaries; else taken from timeseries.csv)
  std::optional<double> fae, fate;
  if (s.contains("final_average_error_mm") && !s["final_average_error_mm"].is_null())
    fae = number("final_average_error_mm", true);
  if (s.contains("final_average_true_error_mm") && !s["final_average_true_error_mm"].is_null())
    fate = number("final_average_true_error_mm", true);
  std::optional<double> lnp;
  if (s.contains("longest_no_progress_s") && !s["longest_no_progress_s"].is_null())
    lnp = number("longest_no_progress_s", true);
  const bool frames_absent = !s.contains("frames") || (s["frames"].is_null() && !loop_ran);
  if (frames_absent ? loop_ran : !s["frames"].is_number_integer() || s["frames"].get<int64_t>() < 0)
    bad.push_back("frames: expected an integer >= 0, got " + (s.contains("frames") ? s["frames"].dump() : "nothing"));
  if (!bad.empty()) {
    std::string msg;
    for (const auto& b : bad) msg += (msg.empty() ? "" : "; ") + b;
    problems.push_back({rel, msg + " (run skipped)"});
    return false;
  }
  r.has_summary = true;
  r.status = status;
  r.run_status = run_status;
  r.final_error_mm = fe.value_or(kNaN);
  r.final_true_error_mm = fte.value_or(kNaN);
  r.max_force_n = mf.value_or(kNaN);
  r.final_average_error_mm = fae.value_or(kNaN);
  r.final_average_true_error_mm = fate.value_or(kNaN);
  r.longest_no_progress_s = lnp.value_or(kNaN);
  r.time_to_1mm_s = tt;
  r.frames = frames_absent ? 0 : static_cast<int>(s["frames"].get<int64_t>());
  return true;
}

// The summary's descriptive keys (reason, wall time, version, hash, seed), where typed.
void ApplySummaryIdentity(const json& s, RunRecord& r) {
  if (s.contains("reason") && s["reason"].is_string()) r.reason = s["reason"].get<std::string>();
  if (s.contains("wall_s") && s["wall_s"].is_number()) r.wall_s = s["wall_s"].get<double>();
  if (s.contains("version") && s["version"].is_string()) r.version = s["version"].get<std::string>();
  if (s.contains("config_sha256") && s["config_sha256"].is_string())
    r.config_sha256 = s["config_sha256"].get<std::string>();
  if (s.contains("seed") && s["seed"].is_number_unsigned()) r.seed = s["seed"].get<uint64_t>();
}

// The summary's plan (`softservo run --plan`): an object with a boolean "feasible"; the
// numbers where typed. Anything else is a problem naming the file (the run is kept, without
// its plan).
void ApplySummaryPlan(const json& s, const std::string& rel, RunRecord& r, std::vector<Problem>& problems) {
  if (!s.contains("plan")) return;
  const json& p = s["plan"];
  if (!p.is_object() || !p.contains("feasible") || !p["feasible"].is_boolean()) {
    problems.push_back({rel, "plan: expected an object with a boolean \"feasible\" (softservo run --plan), got " +
                                 std::string(p.is_object() ? "an object without it" : p.type_name()) +
                                 " (the run is counted without its plan)"});
    return;
  }
  PlanPrediction plan;
  plan.feasible = p["feasible"].get<bool>();
  if (p.contains("converged") && p["converged"].is_boolean()) plan.converged = p["converged"].get<bool>();
  auto number = [&](const char* key) {
    return p.contains(key) && p[key].is_number() ? p[key].get<double>() : kNaN;
  };
  plan.residual_mm = number("predicted_residual_mm");
  plan.force_n = number("tool_force_norm_n");
  if (p.contains("binding") && p["binding"].is_array())
    for (const json& b : p["binding"])
      if (b.is_string()) plan.binding += (plan.binding.empty() ? "" : ", ") + b.get<std::string>();
  if (p.contains("reason") && p["reason"].is_string()) plan.reason = p["reason"].get<std::string>();
  r.plan = plan;
}

// run.json: the run id, labels and seed from the sweep.
void ApplyRunJson(const json& j, const std::string& rel, RunRecord& r, std::vector<Problem>& problems) {
  if (j.contains("run_id") && j["run_id"].is_string() && !j["run_id"].get<std::string>().empty())
    r.run_id = j["run_id"].get<std::string>();
  if (j.contains("labels") && j["labels"].is_object()) {
    for (const auto& [k, v] : j["labels"].items()) r.labels[k] = LabelText(v);
    r.labels_from_run_json = true;
  } else {
    problems.push_back({rel, "expected an object at /labels (labels derived instead)"});
  }
  if (!r.seed && j.contains("seed") && j["seed"].is_number_unsigned()) r.seed = j["seed"].get<uint64_t>();
}

// What names a run that has no labels: config.json's controller type and scenario name,
// the summary's controller and scenario.
struct NameSources {
  std::string config_controller, config_name, summary_controller, summary_scenario;
};

std::string StringAt(const json& j, const char* key) {
  return j.contains(key) && j[key].is_string() ? j[key].get<std::string>() : std::string();
}

NameSources ReadNameSources(const std::optional<json>& config, const std::optional<json>& summary) {
  NameSources n;
  if (config) {
    const json& cj = *config;
    if (cj.contains("controller") && cj["controller"].is_object()) n.config_controller = StringAt(cj["controller"], "type");
    n.config_name = StringAt(cj, "name");
  }
  if (summary) {
    n.summary_controller = StringAt(*summary, "controller");
    n.summary_scenario = StringAt(*summary, "scenario");
  }
  return n;
}

// controller, Fig. 7 configuration, case and variant: from the labels, else derived.
void DeriveLabels(const NameSources& n, RunRecord& r) {
  auto label = [&](const char* k) {
    const auto it = r.labels.find(k);
    return it == r.labels.end() ? std::string() : it->second;
  };
  const std::string folder_name = r.key == "." ? r.run_id : fs::path(r.key).filename().string();
  const std::vector<std::string> names = {folder_name, n.config_name, n.summary_scenario};

  // controller: labels, else config.json /controller/type, else the summary's
  r.controller = label("controller");
  if (r.controller.empty()) r.controller = n.config_controller;
  if (r.controller.empty()) r.controller = n.summary_controller;
  if (r.controller.empty()) r.controller = "unknown";

  // Fig. 7: a "config" label, else a scenario named fig7-<config>
  if (r.labels.count("config")) {
    r.fig7_config = label("config");
  } else if (!r.labels_from_run_json) {
    for (const auto& name : {n.config_name, n.summary_scenario, folder_name})
      if (name.rfind("fig7-", 0) == 0 && name.size() > 5) {
        r.fig7_config = name.substr(5);
        break;
      }
  }

  // case: labels, else a S-N/S-F/L-N/L-F token in the folder or scenario name
  r.case_name = label("case");
  for (const auto& name : names) {
    if (!r.case_name.empty()) break;
    r.case_name = CaseToken(name);
  }
  if (r.case_name.empty() && !r.fig7_config.empty()) r.case_name = "L-F";  // Fig. 7 is an L-F case
  if (r.case_name.empty()) r.case_name = "unknown";
  // the other labels (manipulated point, variant, ...) split a cell in "By other labels"
  for (const auto& [k, v] : r.labels)
    if (k != "case" && k != "controller" && k != "config" && k != "run")
      r.variant += (r.variant.empty() ? "" : ", ") + k + "=" + v;
}

// config.json's /loop/<key> when it is a number.
std::optional<double> ConfigLoopNumber(const std::optional<json>& config, const char* key) {
  if (!config || !config->contains("loop") || !(*config)["loop"].is_object()) return std::nullopt;
  const json& loop = (*config)["loop"];
  if (!loop.contains(key) || !loop[key].is_number()) return std::nullopt;
  return loop[key].get<double>();
}

// A summary older than final_average_error_mm or longest_no_progress_s: both from the
// time series (t_s, err_norm_mm, true_err_norm_mm, sensing_valid) as the loop and
// io::SummaryJson compute them: the mean over the last 2 s, and the stall rule's watch
// replayed (LongestNoProgress) with the run's band and stall time (config.json) and the
// rule's other constants at their defaults.
void FromTimeseries(const fs::path& path, const std::string& rel, const std::optional<json>& config, RunRecord& r,
                    std::vector<Problem>& problems) {
  std::vector<std::vector<std::string>> rows;
  try {
    rows = io::ParseCsv(ReadText(path));
  } catch (const std::exception& e) {
    problems.push_back({rel, std::string(e.what()) + " (final average error and stall margin not computed)"});
    return;
  }
  if (rows.empty()) return;
  auto column = [&](const char* name) -> std::optional<size_t> {
    for (size_t i = 0; i < rows[0].size(); ++i)
      if (rows[0][i] == name) return i;
    return std::nullopt;
  };
  const auto ct = column("t_s"), ce = column("err_norm_mm"), cte = column("true_err_norm_mm");
  const auto cv = column("sensing_valid");
  if (!ct || !ce) {
    problems.push_back({rel, "expected columns t_s and err_norm_mm (final average error and stall margin not computed)"});
    return;
  }
  std::vector<double> t, e, te;
  std::vector<FrameRecord> frames;
  for (size_t k = 1; k < rows.size(); ++k) {
    const auto& row = rows[k];
    auto value = [&](std::optional<size_t> c) {
      if (!c || *c >= row.size()) return kNaN;
      char* end = nullptr;
      const double v = std::strtod(row[*c].c_str(), &end);
      return end && *end == '\0' && end != row[*c].c_str() ? v : kNaN;
    };
    t.push_back(value(ct));
    e.push_back(value(ce));
    te.push_back(value(cte));
    FrameRecord rec;
    rec.t = t.back();
    rec.error = Eigen::Vector3d(1e-3 * e.back(), 0, 0);
    rec.sensing_valid = !cv || value(cv) != 0;
    frames.push_back(rec);
  }
  if (std::isnan(r.final_average_error_mm)) {
    r.final_average_error_mm = io::MeanOverLastSeconds(t, e, io::kFinalAverageWindowS);
    r.final_average_true_error_mm = io::MeanOverLastSeconds(t, te, io::kFinalAverageWindowS);
  }
  if (std::isnan(r.longest_no_progress_s)) {
    LoopConfig cfg;
    if (const auto band_mm = ConfigLoopNumber(config, "band_mm")) cfg.band = 1e-3 * *band_mm;
    r.longest_no_progress_s = LongestNoProgress(cfg, frames);
  }
}

// Reads one run folder; returns nullopt (with a problem) if its summary is unusable.
std::optional<RunRecord> ReadRun(const fs::path& root, const fs::path& folder, std::vector<Problem>& problems) {
  RunRecord r;
  r.key = Rel(folder, root);
  r.folder = folder.generic_string();
  r.run_id = r.key == "." ? folder.filename().generic_string() : r.key;
  if (r.run_id.empty() || r.run_id == ".") r.run_id = fs::absolute(folder).lexically_normal().filename().string();
  auto rel = [&](const char* file) { return r.key == "." ? std::string(file) : r.key + "/" + file; };
  std::error_code ec;
  std::optional<json> summary;
  if (fs::is_regular_file(folder / "summary.json", ec)) {
    summary = ReadJsonObject(folder / "summary.json", rel("summary.json"), problems);
    if (!summary) {
      problems.back().message += " (run skipped)";
      return std::nullopt;
    }
    if (!ApplySummary(*summary, rel("summary.json"), r, problems)) return std::nullopt;
    ApplySummaryIdentity(*summary, r);
    ApplySummaryPlan(*summary, rel("summary.json"), r, problems);
  } else {
    r.status = "missing";
    r.reason = "no summary.json (the run did not finish: not run yet, killed or crashed)";
  }
  if (fs::is_regular_file(folder / "run.json", ec))
    if (auto run_json = ReadJsonObject(folder / "run.json", rel("run.json"), problems))
      ApplyRunJson(*run_json, rel("run.json"), r, problems);
  std::optional<json> config;
  if (fs::is_regular_file(folder / "config.json", ec))
    config = ReadJsonObject(folder / "config.json", rel("config.json"), problems);
  const NameSources names = ReadNameSources(config, summary);
  DeriveLabels(names, r);
  r.sensing = config ? StringAt(*config, "sensing") : std::string();
  if (r.sensing.empty()) r.sensing = "unknown";
  r.controller_type = names.config_controller.empty() ? r.controller : names.config_controller;
  const fs::path ts = folder / "timeseries.csv";
  r.has_timeseries = fs::is_regular_file(ts, ec) && fs::file_size(ts, ec) > 0;
  r.stall_time_s = ConfigLoopNumber(config, "stall_time_s").value_or(kNaN);
  if (r.has_summary && r.frames > 0 && r.has_timeseries &&
      (std::isnan(r.final_average_error_mm) || std::isnan(r.longest_no_progress_s)))
    FromTimeseries(ts, rel("timeseries.csv"), config, r, problems);
  return r;
}

// What the walk found besides the runs: each sweep's runs.csv and sweep.json.
struct SweepIndexes {
  std::vector<std::pair<fs::path, std::map<std::string, IndexRow>>> runs_csv;     // folder -> run_id -> row
  std::vector<std::pair<fs::path, std::map<std::string, std::string>>> sweep_sha;  // folder -> run_id -> config_sha256
  std::map<std::string, size_t> order;  // run key -> position in its sweep.json (the sweep's run order)
  bool sweep_seen = false;
};

// sweep.json: the sweep's run order and the configuration each run must have (a summary
// of another one is stale).
void ReadSweepJson(const fs::path& root, const fs::path& folder, RunSet& set, SweepIndexes& idx) {
  auto sj = ReadJsonObject(folder / "sweep.json", Rel(folder / "sweep.json", root), set.problems);
  if (!sj) return;
  std::map<std::string, std::string> sha;
  if (sj->contains("runs") && (*sj)["runs"].is_array())
    for (const auto& run : (*sj)["runs"]) {
      if (!run.is_object() || !run.contains("run_id") || !run["run_id"].is_string()) continue;
      const std::string id = run["run_id"].get<std::string>();
      idx.order.emplace(Rel(folder / "runs" / id, root), idx.order.size());
      if (run.contains("config_sha256") && run["config_sha256"].is_string())
        sha[id] = run["config_sha256"].get<std::string>();
    }
  idx.sweep_sha.emplace_back(folder, std::move(sha));
}

void Walk(const fs::path& root, const fs::path& folder, int depth, RunSet& set, SweepIndexes& idx) {
  std::error_code ec;
  if (IsRunFolder(folder)) {
    if (auto r = ReadRun(root, folder, set.problems)) set.runs.push_back(std::move(*r));
    return;
  }
  if (fs::is_regular_file(folder / "runs.csv", ec)) {
    const std::string rel = Rel(folder / "runs.csv", root);
    idx.runs_csv.emplace_back(folder, ReadRunsCsv(folder / "runs.csv", rel, set.problems));
    idx.sweep_seen = true;
  }
  if (fs::is_regular_file(folder / "sweep.json", ec)) {
    idx.sweep_seen = true;
    ReadSweepJson(root, folder, set, idx);
  }
  if (depth >= 6) return;
  std::vector<fs::path> subs;
  for (const auto& e : fs::directory_iterator(folder, ec)) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name[0] == '.' || name == "plots") continue;
    if (e.is_directory(ec)) subs.push_back(e.path());
  }
  std::sort(subs.begin(), subs.end());
  for (const auto& s : subs) Walk(root, s, depth + 1, set, idx);
}

// A summary of another configuration than sweep.json's is stale: the run is pending.
void MarkStaleSummaries(const fs::path& root, const SweepIndexes& idx, RunSet& set) {
  for (const auto& [folder, sha] : idx.sweep_sha)
    for (auto& r : set.runs) {
      if (!r.has_summary || r.config_sha256.empty()) continue;
      const auto it = sha.find(r.run_id);
      if (it == sha.end() || Rel(folder / "runs" / r.run_id, root) != r.key || it->second == r.config_sha256) continue;
      r.has_summary = false;
      r.status = "pending";
      r.run_status.reset();
      r.reason = "summary.json is of another configuration (config_sha256 " + r.config_sha256.substr(0, 12) +
                 "..., sweep.json expects " + it->second.substr(0, 12) + "...): not counted";
      r.final_error_mm = r.max_force_n = kNaN;
      r.time_to_1mm_s.reset();
      r.frames = 0;
      r.plan.reset();
    }
}

// runs.csv rows with no summary: the run's record comes from the index.
void MergeRunsCsv(const fs::path& root, const SweepIndexes& idx, RunSet& set) {
  for (const auto& [folder, index] : idx.runs_csv) {
    for (const auto& [run_id, row] : index) {
      const std::string key = Rel(folder / "runs" / run_id, root);
      auto it = std::find_if(set.runs.begin(), set.runs.end(), [&](const RunRecord& r) { return r.key == key; });
      const bool skipped = std::any_of(set.problems.begin(), set.problems.end(),
                                       [&](const Problem& p) { return p.path == key + "/summary.json"; });
      if (skipped) continue;  // its summary is corrupt: reported as a problem already
      if (it == set.runs.end()) {
        RunRecord r;
        r.key = key;
        r.run_id = run_id;
        r.folder = (folder / "runs" / run_id).generic_string();
        r.case_name = CaseToken(run_id).empty() ? "unknown" : CaseToken(run_id);
        r.controller = "unknown";
        r.status = row.status.empty() ? "missing" : row.status;
        r.run_status = ParseRunStatus(r.status);
        r.reason = "listed in runs.csv but no run folder";
        if (!row.exit.empty()) r.reason += " (exit " + row.exit + ")";
        set.runs.push_back(std::move(r));
      } else if (!it->has_summary && !row.status.empty()) {
        it->status = row.status;
        it->run_status = ParseRunStatus(row.status);
        it->reason = "no summary.json; runs.csv says " + row.status + (row.exit.empty() ? "" : " (exit " + row.exit + ")");
      }
    }
  }
}

// Runs not run yet leave the cells: a report of a sweep in progress counts only what ran.
void SetPendingAside(RunSet& set) {
  auto pending = [](const RunRecord& r) { return !r.has_summary && r.status == "pending"; };
  for (const auto& r : set.runs)
    if (pending(r)) set.pending.push_back(r.run_id);
  set.runs.erase(std::remove_if(set.runs.begin(), set.runs.end(), pending), set.runs.end());
}

// The sweeps' run order (sweep.json), then the others by folder.
void SortRuns(const SweepIndexes& idx, RunSet& set) {
  auto rank = [&](const RunRecord& r) {
    const auto it = idx.order.find(r.key);
    return it == idx.order.end() ? idx.order.size() : it->second;
  };
  std::sort(set.runs.begin(), set.runs.end(), [&](const RunRecord& a, const RunRecord& b) {
    const size_t ra = rank(a), rb = rank(b);
    return ra != rb ? ra < rb : a.key < b.key;
  });
}

}  // namespace

RunSet CollectRuns(const std::string& dir) {
  std::error_code ec;
  const fs::path root(dir);
  if (!fs::exists(root, ec)) throw ReportError(dir + ": no such folder");
  if (!fs::is_directory(root, ec)) throw ReportError(dir + ": not a folder (expected a sweep or run folder)");
  RunSet set;
  SweepIndexes idx;
  Walk(root, root, 0, set, idx);
  MarkStaleSummaries(root, idx, set);
  MergeRunsCsv(root, idx, set);
  SetPendingAside(set);
  SortRuns(idx, set);
  if (set.runs.empty()) {
    std::string msg = set.pending.empty()
                          ? dir + ": no run found (expected run folders holding summary.json or run.json: a sweep's "
                                  "runs/<run_id>/, a folder of run folders, or one run folder)"
                          : dir + ": no run has finished yet (" + std::to_string(set.pending.size()) +
                                " pending; finish the sweep with `softservo sweep ... --resume`)";
    if (!set.problems.empty()) {
      msg += "; unusable files:";
      for (const auto& p : set.problems) msg += "\n  " + p.path + ": " + p.message;
    }
    throw ReportError(msg);
  }
  set.layout = set.runs.size() == 1 && set.runs[0].key == "." ? "single run" : idx.sweep_seen ? "sweep" : "folder of runs";
  return set;
}

}  // namespace softservo::report

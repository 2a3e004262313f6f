#include "tools/report_command.h"

#include <spawn.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>

#include "tools/io/run_output.h"

#ifndef SOFTSERVO_SOURCE_DIR
#define SOFTSERVO_SOURCE_DIR "."
#endif

extern char** environ;

namespace softservo::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// ---------------------------------------------------------------------------------
// The paper's numbers
//
// Table I of "Indirect Positioning of a 3D Point on a Soft Object Using RGB-D Visual
// Servoing and a Mass-Spring Model" (/work/shared/paper/indirect-positioning-msm.txt,
// Section IV, "TABLE I: PA versus a simple PID for different experiments with different
// initial errors, in terms of final average error ||e_bar|| and the maximal norm of the
// measured force max ||F|| (N)"), transcribed exactly. The paper reports, per case, the
// initial error (mm) and, for the proposed approach (PA) and the simple PID only, the
// final average error (mm) and the maximal force (N). It does not report the number of
// runs ("many experiments have been done for each case"), any spread, a convergence
// rate or a time to 1 mm, and it has no model-free Jacobian baseline.
const std::vector<PaperEntry> kPaperTable1 = {
    {"S-N", "(15,10,-5)", "pa", "0.7", 0.7, "2", 2.0},
    {"S-N", "(15,10,-5)", "pid", "0.7", 0.7, "4", 4.0},
    {"S-F", "(10,10,0)", "pa", "0.9", 0.9, "5", 5.0},
    {"S-F", "(10,10,0)", "pid", "Diverged", std::nullopt, "> 33", 33.0},
    {"L-N", "(35,-30,10)", "pa", "0.9", 0.9, "10", 10.0},
    {"L-N", "(35,-30,10)", "pid", "0.9", 0.9, "12.25", 12.25},
    {"L-F", "(35,-30,10)", "pa", "1.1", 1.1, "13", 13.0},
    {"L-F", "(35,-30,10)", "pid", "Diverged", std::nullopt, "> 30", 30.0},
};

// What Section IV says besides Table I that a reader compares against (same file).
constexpr const char* kPaperTable1Text =
    "The paper (Section IV) ran these cases on the real robot (Viper 850, RGB-D camera). "
    "It reports only the final average error and the maximal force of PA and of the simple "
    "PID per case (below, as printed); it does not give the number of runs, their spread, a "
    "convergence rate or a time to 1 mm, and it has no model-free Jacobian baseline. Its text "
    "adds: \"when the manipulated point is near the feature point, the proposed method and the "
    "PID converge similarly\"; \"for the other cases, our method ensures the convergence of the "
    "error norm while it is not the case for the simple PID\"; PA applies \"sometimes half and "
    "sometimes quarter\" of the PID's force; in the L-F example of Fig. 5 (initial error about "
    "55 mm) PA \"reached [the desired position] in about 12 seconds\" and the PID error "
    "\"initially decreased and then diverged\". Convergence is taken as an error norm "
    "within 1 mm (the depth noise is about 2 mm).";

// Fig. 7 (Section IV): five controller configurations on an L-F case. The paper gives
// the curves only (no numbers); these are its words for each curve, with its colour.
struct Fig7Paper {
  const char* config;
  const char* colour;
  const char* what;
  const char* paper_says;
};
const std::vector<Fig7Paper> kFig7Paper = {
    {"pid", "red", "simple PID", "the error oscillates around a local minimum, then a divergence occurs"},
    {"pa", "blue", "PA, identified model parameters", "the error converges with a nice exponential decrease"},
    {"pa-2k-halfD", "green", "PA, stiffness doubled and damping halved",
     "the error norm converged to zero, but with some perturbations in the exponential decrease"},
    {"pa-6k", "black", "PA, stiffness multiplied by 6", "the system failed in a local minimum"},
    {"pa-2059", "cyan", "PA, 2059-node mesh instead of 7103",
     "such reduction induces perturbations (but no divergence), while the error still converges"},
};

const std::vector<std::string> kCases = {"S-N", "S-F", "L-N", "L-F"};
const std::vector<std::string> kControllers = {"pa", "pid", "jacobian"};
// run statuses (docs/outputs.md), then the sweep's records of runs that left no summary
// (docs/sweep.md: crashed, killed); others present (pending, missing) are shown after them
const std::vector<std::string> kStatuses = {"converged",    "timeout", "force_limit", "diverged", "unstable",
                                            "sensing_lost", "error",   "crashed",     "killed"};

std::string ControllerTitle(const std::string& c) {
  if (c == "pa") return "PA";
  if (c == "pid") return "PID";
  if (c == "jacobian") return "Jacobian (model-free)";
  return c;
}

// Index of value in order, else order.size() (then sorted by value).
size_t RankIn(const std::vector<std::string>& order, const std::string& value) {
  return static_cast<size_t>(std::find(order.begin(), order.end(), value) - order.begin());
}

template <typename T>
bool OrderedLess(const std::vector<std::string>& order, const T& a, const T& b) {
  const size_t ra = RankIn(order, a), rb = RankIn(order, b);
  return ra != rb ? ra < rb : a < b;
}

// ---------------------------------------------------------------------------------
// Reading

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

// Minimal RFC 4180 CSV: quoted fields with "" escapes; returns rows of fields.
std::vector<std::vector<std::string>> ParseCsv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> row;
  std::string field;
  bool quoted = false, any = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char ch = text[i];
    if (quoted) {
      if (ch == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        field += '"';
        ++i;
      } else if (ch == '"') {
        quoted = false;
      } else {
        field += ch;
      }
    } else if (ch == '"') {
      quoted = any = true;
    } else if (ch == ',') {
      row.push_back(field);
      field.clear();
      any = true;
    } else if (ch == '\n' || ch == '\r') {
      if (ch == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      if (any || !field.empty()) {
        row.push_back(field);
        rows.push_back(row);
      }
      row.clear();
      field.clear();
      any = false;
    } else {
      field += ch;
      any = true;
    }
  }
  if (any || !field.empty()) {
    row.push_back(field);
    rows.push_back(row);
  }
  return rows;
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
  const auto rows = ParseCsv(text);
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

// Reads one run folder; returns nullopt (with a problem) if its summary is unusable.
std::optional<RunRecord> ReadRun(const fs::path& root, const fs::path& folder, std::vector<Problem>& problems) {
  RunRecord r;
  r.key = Rel(folder, root);
  r.folder = folder.generic_string();
  r.run_id = r.key == "." ? folder.filename().generic_string() : r.key;
  if (r.run_id.empty() || r.run_id == ".") r.run_id = fs::absolute(folder).lexically_normal().filename().string();
  auto rel = [&](const char* file) { return r.key == "." ? std::string(file) : r.key + "/" + file; };
  std::error_code ec;

  // summary.json: the results. Keys SummaryJson always writes must be there, typed.
  std::optional<json> summary;
  if (fs::is_regular_file(folder / "summary.json", ec)) {
    summary = ReadJsonObject(folder / "summary.json", rel("summary.json"), problems);
    if (!summary) {
      problems.back().message += " (run skipped)";
      return std::nullopt;
    }
    const json& s = *summary;
    std::vector<std::string> bad;
    // A run that ran its loop (converged, timeout, diverged, force_limit, sensing_lost)
    // has all four result keys, as `softservo run` writes them; a run that never ran
    // (unstable, error, or a record the sweep wrote for a crash) may lack them. A key
    // that is there must have its type whatever the status.
    if (!s.contains("status") || !s["status"].is_string() || s["status"].get<std::string>().empty())
      bad.push_back("status: expected a non-empty string, got " + (s.contains("status") ? s["status"].dump() : "nothing"));
    const std::string status = bad.empty() ? s["status"].get<std::string>() : "";
    const bool loop_ran = status == "converged" || status == "timeout" || status == "diverged" ||
                          status == "force_limit" || status == "sensing_lost";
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
    const bool frames_absent = !s.contains("frames") || (s["frames"].is_null() && !loop_ran);
    if (frames_absent ? loop_ran : !s["frames"].is_number_integer() || s["frames"].get<int64_t>() < 0)
      bad.push_back("frames: expected an integer >= 0, got " + (s.contains("frames") ? s["frames"].dump() : "nothing"));
    if (!bad.empty()) {
      std::string msg;
      for (const auto& b : bad) msg += (msg.empty() ? "" : "; ") + b;
      problems.push_back({rel("summary.json"), msg + " (run skipped)"});
      return std::nullopt;
    }
    r.has_summary = true;
    r.status = status;
    r.final_error_mm = fe.value_or(kNaN);
    r.max_force_n = mf.value_or(kNaN);
    r.time_to_1mm_s = tt;
    r.frames = frames_absent ? 0 : static_cast<int>(s["frames"].get<int64_t>());
    if (s.contains("reason") && s["reason"].is_string()) r.reason = s["reason"].get<std::string>();
    if (s.contains("wall_s") && s["wall_s"].is_number()) r.wall_s = s["wall_s"].get<double>();
    if (s.contains("version") && s["version"].is_string()) r.version = s["version"].get<std::string>();
    if (s.contains("config_sha256") && s["config_sha256"].is_string())
      r.config_sha256 = s["config_sha256"].get<std::string>();
    if (s.contains("seed") && s["seed"].is_number_unsigned()) r.seed = s["seed"].get<uint64_t>();
  } else {
    r.status = "missing";
    r.reason = "no summary.json (the run did not finish: not run yet, killed or crashed)";
  }

  // run.json: labels from the sweep
  std::optional<json> run_json;
  if (fs::is_regular_file(folder / "run.json", ec)) {
    run_json = ReadJsonObject(folder / "run.json", rel("run.json"), problems);
    if (run_json) {
      const json& j = *run_json;
      if (j.contains("run_id") && j["run_id"].is_string() && !j["run_id"].get<std::string>().empty())
        r.run_id = j["run_id"].get<std::string>();
      if (j.contains("labels") && j["labels"].is_object()) {
        for (const auto& [k, v] : j["labels"].items()) r.labels[k] = LabelText(v);
        r.labels_from_run_json = true;
      } else {
        problems.push_back({rel("run.json"), "expected an object at /labels (labels derived instead)"});
      }
      if (!r.seed && j.contains("seed") && j["seed"].is_number_unsigned()) r.seed = j["seed"].get<uint64_t>();
    }
  }

  // config.json: the controller type and the scenario name, for runs without labels
  std::string config_controller, config_name;
  if (fs::is_regular_file(folder / "config.json", ec)) {
    if (auto c = ReadJsonObject(folder / "config.json", rel("config.json"), problems)) {
      const json& cj = *c;
      if (cj.contains("controller") && cj["controller"].is_object() && cj["controller"].contains("type") &&
          cj["controller"]["type"].is_string())
        config_controller = cj["controller"]["type"].get<std::string>();
      if (cj.contains("name") && cj["name"].is_string()) config_name = cj["name"].get<std::string>();
    }
  }
  std::string summary_controller, summary_scenario;
  if (summary) {
    if (summary->contains("controller") && (*summary)["controller"].is_string())
      summary_controller = (*summary)["controller"].get<std::string>();
    if (summary->contains("scenario") && (*summary)["scenario"].is_string())
      summary_scenario = (*summary)["scenario"].get<std::string>();
  }

  auto label = [&](const char* k) {
    const auto it = r.labels.find(k);
    return it == r.labels.end() ? std::string() : it->second;
  };
  const std::string folder_name = r.key == "." ? r.run_id : fs::path(r.key).filename().string();
  const std::vector<std::string> names = {folder_name, config_name, summary_scenario};

  // controller: labels, else config.json /controller/type, else the summary's
  r.controller = label("controller");
  if (r.controller.empty()) r.controller = config_controller;
  if (r.controller.empty()) r.controller = summary_controller;
  if (r.controller.empty()) r.controller = "unknown";

  // Fig. 7: a "config" label, else a scenario named fig7-<config>
  if (r.labels.count("config")) {
    r.fig7_config = label("config");
  } else if (!r.labels_from_run_json) {
    for (const auto& n : {config_name, summary_scenario, folder_name})
      if (n.rfind("fig7-", 0) == 0 && n.size() > 5) {
        r.fig7_config = n.substr(5);
        break;
      }
  }

  // case: labels, else a S-N/S-F/L-N/L-F token in the folder or scenario name
  r.case_name = label("case");
  for (const auto& n : names) {
    if (!r.case_name.empty()) break;
    r.case_name = CaseToken(n);
  }
  if (r.case_name.empty() && !r.fig7_config.empty()) r.case_name = "L-F";  // Fig. 7 is an L-F case
  if (r.case_name.empty()) r.case_name = "unknown";
  // the other labels (manipulated point, variant, ...) split a cell in "By other labels"
  for (const auto& [k, v] : r.labels)
    if (k != "case" && k != "controller" && k != "config" && k != "run")
      r.variant += (r.variant.empty() ? "" : ", ") + k + "=" + v;

  const fs::path ts = folder / "timeseries.csv";
  r.has_timeseries = fs::is_regular_file(ts, ec) && fs::file_size(ts, ec) > 0;
  return r;
}

// What the walk found besides the runs: each sweep's runs.csv and sweep.json.
struct SweepIndexes {
  std::vector<std::pair<fs::path, std::map<std::string, IndexRow>>> runs_csv;     // folder -> run_id -> row
  std::vector<std::pair<fs::path, std::map<std::string, std::string>>> sweep_sha;  // folder -> run_id -> config_sha256
  std::map<std::string, size_t> order;  // run key -> position in its sweep.json (the sweep's run order)
  bool sweep_seen = false;
};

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
    // the configuration each run must have: a summary of another one is stale
    if (auto sj = ReadJsonObject(folder / "sweep.json", Rel(folder / "sweep.json", root), set.problems)) {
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

}  // namespace

const std::vector<PaperEntry>& PaperTable1() { return kPaperTable1; }

const PaperEntry* FindPaperEntry(const std::string& case_name, const std::string& controller) {
  for (const auto& e : kPaperTable1)
    if (e.case_name == case_name && e.controller == controller) return &e;
  return nullptr;
}

RunSet CollectRuns(const std::string& dir) {
  std::error_code ec;
  const fs::path root(dir);
  if (!fs::exists(root, ec)) throw ReportError(dir + ": no such folder");
  if (!fs::is_directory(root, ec)) throw ReportError(dir + ": not a folder (expected a sweep or run folder)");
  RunSet set;
  SweepIndexes idx;
  Walk(root, root, 0, set, idx);

  // a summary of another configuration than sweep.json's is stale: the run is pending
  for (const auto& [folder, sha] : idx.sweep_sha)
    for (auto& r : set.runs) {
      if (!r.has_summary || r.config_sha256.empty()) continue;
      const auto it = sha.find(r.run_id);
      if (it == sha.end() || Rel(folder / "runs" / r.run_id, root) != r.key || it->second == r.config_sha256) continue;
      r.has_summary = false;
      r.status = "pending";
      r.reason = "summary.json is of another configuration (config_sha256 " + r.config_sha256.substr(0, 12) +
                 "..., sweep.json expects " + it->second.substr(0, 12) + "...): not counted";
      r.final_error_mm = r.max_force_n = kNaN;
      r.time_to_1mm_s.reset();
      r.frames = 0;
    }

  // runs.csv rows with no summary: the run's record comes from the index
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
        r.reason = "listed in runs.csv but no run folder";
        if (!row.exit.empty()) r.reason += " (exit " + row.exit + ")";
        set.runs.push_back(std::move(r));
      } else if (!it->has_summary && !row.status.empty()) {
        it->status = row.status;
        it->reason = "no summary.json; runs.csv says " + row.status + (row.exit.empty() ? "" : " (exit " + row.exit + ")");
      }
    }
  }
  // the sweeps' run order (sweep.json), then the others by folder
  auto rank = [&](const RunRecord& r) {
    const auto it = idx.order.find(r.key);
    return it == idx.order.end() ? idx.order.size() : it->second;
  };
  std::sort(set.runs.begin(), set.runs.end(), [&](const RunRecord& a, const RunRecord& b) {
    const size_t ra = rank(a), rb = rank(b);
    return ra != rb ? ra < rb : a.key < b.key;
  });
  if (set.runs.empty()) {
    std::string msg = dir + ": no run found (expected run folders holding summary.json or run.json: a sweep's "
                            "runs/<run_id>/, a folder of run folders, or one run folder)";
    if (!set.problems.empty()) {
      msg += "; unusable files:";
      for (const auto& p : set.problems) msg += "\n  " + p.path + ": " + p.message;
    }
    throw ReportError(msg);
  }
  set.layout = set.runs.size() == 1 && set.runs[0].key == "." ? "single run" : idx.sweep_seen ? "sweep" : "folder of runs";
  return set;
}

Stats ComputeStats(const std::vector<double>& v) {
  Stats s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / s.n;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  if (s.n >= 2) {
    double ss = 0.0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.std = std::sqrt(ss / (s.n - 1));
  }
  return s;
}

namespace {

CellStats Cell(const std::vector<const RunRecord*>& runs) {
  CellStats c;
  std::vector<double> fe, mf, tt;
  for (const RunRecord* r : runs) {
    ++c.n;
    c.run_keys.push_back(r->key);
    ++c.status_counts[r->status];
    if (r->status == "converged") ++c.converged;
    if (r->has_summary && r->frames > 0 && std::isfinite(r->final_error_mm) && std::isfinite(r->max_force_n)) {
      ++c.ran;
      fe.push_back(r->final_error_mm);
      mf.push_back(r->max_force_n);
    }
    if (r->time_to_1mm_s) tt.push_back(*r->time_to_1mm_s);
  }
  if (c.n > 0) c.convergence_rate = static_cast<double>(c.converged) / c.n;
  c.final_error_mm = ComputeStats(fe);
  c.max_force_n = ComputeStats(mf);
  c.time_to_1mm_s = ComputeStats(tt);
  return c;
}

}  // namespace

Report ComputeReport(RunSet set) {
  Report rep;
  rep.set = std::move(set);
  const auto& runs = rep.set.runs;
  std::set<std::string> versions, extra_statuses;
  std::set<std::string> cases, controllers, fig7_configs;
  bool any_table = false;
  for (const auto& r : runs) {
    ++rep.status_counts[r.status];
    if (RankIn(kStatuses, r.status) == kStatuses.size()) extra_statuses.insert(r.status);
    if (!r.version.empty()) versions.insert(r.version);
    if (r.fig7_config.empty()) {
      any_table = true;
      cases.insert(r.case_name);
      controllers.insert(r.controller);
    } else {
      fig7_configs.insert(r.fig7_config);
    }
  }
  rep.versions.assign(versions.begin(), versions.end());
  rep.statuses = kStatuses;
  rep.statuses.insert(rep.statuses.end(), extra_statuses.begin(), extra_statuses.end());

  // Table I: the paper's grid (4 cases x PA, PID, Jacobian) always, plus any other present
  if (any_table) {
    std::vector<std::string> case_list = kCases, ctrl_list = kControllers;
    for (const auto& c : cases)
      if (RankIn(kCases, c) == kCases.size()) case_list.push_back(c);
    for (const auto& c : controllers)
      if (RankIn(kControllers, c) == kControllers.size()) ctrl_list.push_back(c);
    std::sort(case_list.begin(), case_list.end(), [](auto& a, auto& b) { return OrderedLess(kCases, a, b); });
    std::sort(ctrl_list.begin(), ctrl_list.end(), [](auto& a, auto& b) { return OrderedLess(kControllers, a, b); });
    bool any_multi_variant = false;
    for (const auto& cs : case_list)
      for (const auto& ct : ctrl_list) {
        std::vector<const RunRecord*> in;
        std::set<std::string> variants;
        for (const auto& r : runs)
          if (r.fig7_config.empty() && r.case_name == cs && r.controller == ct) {
            in.push_back(&r);
            variants.insert(r.variant);
          }
        CellStats c = Cell(in);
        c.case_name = cs;
        c.controller = ct;
        rep.table1.push_back(std::move(c));
        if (variants.size() > 1) any_multi_variant = true;
      }
    if (any_multi_variant) {
      for (const auto& cs : case_list)
        for (const auto& ct : ctrl_list) {
          std::map<std::string, std::vector<const RunRecord*>> by;
          for (const auto& r : runs)
            if (r.fig7_config.empty() && r.case_name == cs && r.controller == ct) by[r.variant].push_back(&r);
          for (const auto& [v, in] : by) {
            CellStats c = Cell(in);
            c.case_name = cs;
            c.controller = ct;
            c.variant = v;
            rep.table1_by_variant.push_back(std::move(c));
          }
        }
    }
  }

  // Fig. 7: the paper's five configurations always (when any Fig. 7 run exists), then others
  if (!fig7_configs.empty()) {
    std::vector<std::string> order;
    for (const auto& f : kFig7Paper) order.push_back(f.config);
    std::vector<std::string> list = order;
    for (const auto& c : fig7_configs)
      if (RankIn(order, c) == order.size()) list.push_back(c);
    for (const auto& cfg : list) {
      std::vector<const RunRecord*> in;
      for (const auto& r : runs)
        if (r.fig7_config == cfg) in.push_back(&r);
      CellStats c = Cell(in);
      c.fig7_config = cfg;
      c.case_name = "L-F";
      for (const RunRecord* r : in) {
        c.case_name = r->case_name;
        c.controller = r->controller;
        break;
      }
      rep.fig7.push_back(std::move(c));
    }
  }
  return rep;
}

// ---------------------------------------------------------------------------------
// Writing

namespace {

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

json CellJson(const CellStats& c) {
  json j = {{"case", c.case_name},
            {"controller", c.controller},
            {"n", c.n},
            {"ran", c.ran},
            {"converged", c.converged},
            {"convergence_rate", std::isfinite(c.convergence_rate) ? json(c.convergence_rate) : json(nullptr)},
            {"final_error_mm", StatsJson(c.final_error_mm)},
            {"max_force_n", StatsJson(c.max_force_n)},
            {"time_to_1mm_s", StatsJson(c.time_to_1mm_s)},
            {"status_counts", c.status_counts},
            {"runs", c.run_keys}};
  if (!c.variant.empty()) j["variant"] = c.variant;
  if (!c.fig7_config.empty()) j["config"] = c.fig7_config;
  return j;
}

const Fig7Paper* FindFig7(const std::string& config) {
  for (const auto& f : kFig7Paper)
    if (config == f.config) return &f;
  return nullptr;
}

std::string StatusSummary(const CellStats& c) {
  std::string s;
  for (const auto& [k, v] : c.status_counts) s += (s.empty() ? "" : ", ") + std::to_string(v) + " " + k;
  return s.empty() ? "–" : s;
}

void Table1Rows(std::ostringstream& md, const std::vector<CellStats>& cells, bool with_variant) {
  md << "| case | controller |" << (with_variant ? " other labels |" : "")
     << " n | converged | final ‖e‖ (mm) | max ‖F‖ (N) | max of max ‖F‖ (N) | time to 1 mm (s) | reached 1 mm |"
     << (with_variant ? "" : " paper ‖ē‖ (mm) | paper max ‖F‖ (N) |") << "\n";
  md << "|---|---|" << (with_variant ? "---|" : "") << "---:|---:|---:|---:|---:|---:|---:|"
     << (with_variant ? "" : "---:|---:|") << "\n";
  for (const auto& c : cells) {
    const PaperEntry* p = FindPaperEntry(c.case_name, c.controller);
    md << "| " << Cellify(c.case_name) << " | " << Cellify(ControllerTitle(c.controller)) << " |";
    if (with_variant) md << " " << Cellify(c.variant.empty() ? "–" : c.variant) << " |";
    if (c.n == 0) {
      md << " 0 | no runs | | | | | |";
    } else {
      md << " " << c.n << " | " << Percent(c.converged, c.n) << " | " << MeanStd(c.final_error_mm, 2) << " | "
         << MeanStd(c.max_force_n, 1) << " | " << Fmt(c.max_force_n.max, 1) << " | " << MeanStd(c.time_to_1mm_s, 1)
         << " | " << c.time_to_1mm_s.n << "/" << c.n << " |";
    }
    if (!with_variant) {
      if (p) md << " " << p->final_error_text << " | " << Cellify(p->max_force_text) << " |";
      else md << " not in the paper | not in the paper |";
    }
    md << "\n";
  }
}

}  // namespace

std::string ReportMarkdown(const Report& rep, const MarkdownContext& ctx) {
  const auto& runs = rep.set.runs;
  std::ostringstream md;
  md << "# softservo report\n\n";
  md << "Generated by `" << ctx.command << "` from " << runs.size() << " run" << (runs.size() == 1 ? "" : "s")
     << " (" << rep.set.layout << ")";
  if (!rep.set.problems.empty())
    md << "; " << rep.set.problems.size() << " file" << (rep.set.problems.size() == 1 ? "" : "s")
       << " could not be used (see *Problems*)";
  md << ".\n";
  md << "softservo version of the runs: ";
  if (rep.versions.empty()) md << "unknown (no summary gives one)";
  for (size_t i = 0; i < rep.versions.size(); ++i) md << (i ? ", " : "") << "`" << rep.versions[i] << "`";
  md << ".\n\n";
  md << "All numbers are computed by `softservo report` from each run's `summary.json` "
        "(tools/report_command.cc); the plots are drawn from the runs' `timeseries.csv` by "
        "tools/report_plots.py (matplotlib, Debian's python3-matplotlib via /usr/bin/python3). "
        "± is the sample standard deviation (n − 1), shown only with two values or more. "
        "Final error and max force are over the runs that ran (at least one frame; a model refused as "
        "unstable runs none); time to 1 mm over the runs that reached the 1 mm band and stayed in it. "
        "Convergence = status `converged`. See docs/report.md.\n\n";

  // Table I
  if (!rep.table1.empty()) {
    md << "## Table I reproduced\n\n";
    md << "Per case and controller, all runs of the cell pooled (seeds, manipulated points and any other "
          "label); Fig. 7 runs are not included.\n\n";
    Table1Rows(md, rep.table1, false);
    md << "\n**What the paper reports.** " << kPaperTable1Text << "\n\n";
    md << "Initial errors of Table I (mm): ";
    std::string last;
    bool first = true;
    for (const auto& e : kPaperTable1)
      if (e.case_name != last) {
        md << (first ? "" : ", ") << e.case_name << " " << e.initial_error_mm;
        last = e.case_name;
        first = false;
      }
    md << ". The paper's PID entries \"> 33\" and \"> 30\" are lower bounds (the run diverged).\n\n";
    if (!rep.table1_by_variant.empty()) {
      md << "### By other labels\n\nThe cells above split by the runs' other labels (manipulated point, "
            "variant, ...), seeds pooled.\n\n";
      std::vector<CellStats> nonempty;
      for (const auto& c : rep.table1_by_variant)
        if (c.n > 0) nonempty.push_back(c);
      Table1Rows(md, nonempty, true);
      md << "\n";
    }
  }

  // status breakdown
  md << "## Status of the runs\n\n";
  std::vector<std::string> shown;
  for (const auto& s : rep.statuses)
    if (RankIn(kStatuses, s) < kStatuses.size() || rep.status_counts.count(s)) shown.push_back(s);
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
  status_row("all", rep.status_counts, static_cast<int>(runs.size()));
  md << "\n";

  // Fig. 7
  if (!rep.fig7.empty()) {
    md << "## Fig. 7: five controller configurations on L-F\n\n";
    md << "The paper gives Fig. 7 as curves only (no numbers); its words for each curve (Section IV) are in "
          "the last column.\n\n";
    md << "| configuration | paper colour | n | status | final ‖e‖ (mm) | time to 1 mm (s) | max ‖F‖ (N) | "
          "the paper says |\n";
    md << "|---|---|---:|---|---:|---:|---:|---|\n";
    for (const auto& c : rep.fig7) {
      const Fig7Paper* p = FindFig7(c.fig7_config);
      md << "| " << Cellify(c.fig7_config) << (p ? std::string(" (") + p->what + ")" : "") << " | "
         << (p ? p->colour : "–") << " | " << c.n << " | ";
      if (c.n == 0) md << "no runs | | | |";
      else
        md << Cellify(StatusSummary(c)) << " | " << MeanStd(c.final_error_mm, 2) << " | "
           << MeanStd(c.time_to_1mm_s, 1) << " (" << c.time_to_1mm_s.n << "/" << c.n << ") | "
           << MeanStd(c.max_force_n, 1) << " |";
      md << " " << (p ? std::string("\"") + p->paper_says + "\"" : "not in the paper") << " |\n";
    }
    md << "\n";
  }

  // failed runs
  std::vector<const RunRecord*> failed;
  for (const auto& r : runs)
    if (r.status != "converged") failed.push_back(&r);
  md << "## Runs that did not converge\n\n";
  if (failed.empty()) {
    md << "None: every run converged.\n\n";
  } else {
    md << "| run | case | controller | status | final ‖e‖ (mm) | max ‖F‖ (N) | reason |\n";
    md << "|---|---|---|---|---:|---:|---|\n";
    for (const RunRecord* r : failed) {
      const bool ran = r->has_summary && r->frames > 0;
      md << "| " << Cellify(r->run_id) << " | " << Cellify(r->case_name) << " | "
         << Cellify(r->fig7_config.empty() ? ControllerTitle(r->controller) : "Fig. 7 " + r->fig7_config) << " | "
         << Cellify(r->status) << " | " << (ran ? Fmt(r->final_error_mm, 2) : "–") << " | "
         << (ran ? Fmt(r->max_force_n, 1) : "–") << " | " << Cellify(r->reason.empty() ? "–" : r->reason) << " |\n";
    }
    md << "\n";
  }

  // labels fallback and problems
  int derived = 0;
  for (const auto& r : runs)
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

  // plots
  md << "## Plots\n\n";
  if (ctx.plots.empty()) {
    md << "No plots: " << (ctx.plots_note.empty() ? "no run has a time series" : ctx.plots_note) << ".\n";
  } else {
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
  return md.str();
}

json ReportJson(const Report& rep, const MarkdownContext& ctx) {
  json j;
  j["command"] = ctx.command;
  j["layout"] = rep.set.layout;
  j["versions"] = rep.versions;
  j["num_runs"] = rep.set.runs.size();
  j["status_counts"] = rep.status_counts;
  j["table1"] = json::array();
  for (const auto& c : rep.table1) {
    json cj = CellJson(c);
    if (const PaperEntry* p = FindPaperEntry(c.case_name, c.controller)) {
      cj["paper"] = {{"initial_error_mm", p->initial_error_mm},
                     {"final_error_text", p->final_error_text},
                     {"final_error_mm", p->final_error_mm ? json(*p->final_error_mm) : json(nullptr)},
                     {"max_force_text", p->max_force_text},
                     {"max_force_n", p->max_force_n}};
    }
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
  for (const auto& r : rep.set.runs) {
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
               {"max_force_n", r.has_summary ? num(r.max_force_n) : json(nullptr)},
               {"time_to_1mm_s", r.time_to_1mm_s ? json(*r.time_to_1mm_s) : json(nullptr)},
               {"frames", r.frames}};
    if (!r.fig7_config.empty()) rj["fig7_config"] = r.fig7_config;
    if (!r.variant.empty()) rj["variant"] = r.variant;
    j["runs"].push_back(rj);
  }
  j["problems"] = json::array();
  for (const auto& p : rep.set.problems) j["problems"].push_back({{"path", p.path}, {"message", p.message}});
  j["plots"] = ctx.plots;
  if (!ctx.plots_note.empty()) j["plots_note"] = ctx.plots_note;
  return j;
}

json PlotManifest(const Report& rep, const std::string& manifest_dir, const std::string& plots_dir) {
  const fs::path mdir = fs::absolute(manifest_dir).lexically_normal();
  const fs::path pdir = fs::absolute(plots_dir).lexically_normal();
  auto rel = [&](const fs::path& p) {
    std::string r = fs::absolute(p).lexically_normal().lexically_relative(mdir).generic_string();
    return r.empty() ? std::string(".") : r;
  };
  json m;
  m["band_mm"] = 1.0;
  m["dpi"] = 150;
  m["groups"] = {
      {"pa", {{"label", "PA (proposed)"}, {"short", "PA"}, {"color", "#1f77b4"}, {"style", "-"}}},
      {"pid", {{"label", "PID"}, {"short", "PID"}, {"color", "#d62728"}, {"style", "--"}}},
      {"jacobian", {{"label", "Jacobian (model-free)"}, {"short", "Jacobian"}, {"color", "#2ca02c"}, {"style", "-."}}},
      {"other", {{"label", "other controller"}, {"short", "other"}, {"color", "#7f7f7f"}, {"style", ":"}}},
  };
  m["group_order"] = {"pa", "pid", "jacobian"};  // legend order (JSON objects are sorted)
  // a controller label beyond the three (a variant such as "pa-dls") gets its own group,
  // colour and legend entry, in the order of the table; "other" stays as the fallback
  const char* palette[] = {"#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#ff7f0e"};
  std::set<std::string> extra;
  for (const auto& c : rep.table1) {
    const std::string& ct = c.controller;
    if (RankIn(kControllers, ct) < kControllers.size() || ct.empty() || ct == "other" || extra.count(ct)) continue;
    const std::string colour = palette[extra.size() % std::size(palette)];
    m["groups"][ct] = {{"label", ct}, {"short", ct}, {"color", colour}, {"style", "-"}};
    m["group_order"].push_back(ct);
    extra.insert(ct);
  }
  m["group_order"].push_back("other");
  m["plots"] = json::array();
  std::map<std::string, const RunRecord*> by_key;
  for (const auto& r : rep.set.runs) by_key[r.key] = &r;

  // per case: error and force, one panel per case that has a time series
  json panels = json::array();
  for (const std::string& cs : [&] {
         std::vector<std::string> order;
         for (const auto& c : rep.table1)
           if (RankIn(order, c.case_name) == order.size()) order.push_back(c.case_name);
         return order;
       }()) {
    json series = json::array();
    for (const auto& c : rep.table1) {
      if (c.case_name != cs) continue;
      for (const auto& k : c.run_keys) {
        const RunRecord* r = by_key[k];
        if (!r->has_timeseries) continue;
        const std::string group =
            RankIn(kControllers, r->controller) < kControllers.size() || extra.count(r->controller) ? r->controller
                                                                                                     : "other";
        series.push_back({{"path", rel(r->folder)}, {"label", r->run_id}, {"group", group}, {"status", r->status}});
      }
    }
    if (series.empty()) continue;
    std::string title = cs;
    if (const PaperEntry* p = FindPaperEntry(cs, "pa")) title += ", initial error " + p->initial_error_mm + " mm";
    // the paper's max |F| of this case as reference lines on the force plot
    json refs = json::array();
    for (const auto& ct : {"pa", "pid"})
      if (const PaperEntry* p = FindPaperEntry(cs, ct))
        refs.push_back({{"value", p->max_force_n},
                        {"group", ct},
                        {"label", std::string("paper ") + ControllerTitle(ct) + " " + p->max_force_text + " N"}});
    panels.push_back({{"title", title}, {"series", series}, {"refs", refs}});
  }
  if (!panels.empty()) {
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

  // Fig. 7: one curve per configuration (mean over its runs)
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
  if (any_series) {
    m["plots"].push_back({{"kind", "fig7"},
                          {"quantity", "error"},
                          {"file", rel(pdir / "fig7_error.png")},
                          {"title", "Fig. 7: error norm on L-F, five controller configurations"},
                          {"ylabel", "‖e‖ (mm)"},
                          {"logy", true},
                          {"curves", curves}});
  }
  return m;
}

namespace {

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

// Runs argv[0] with argv (no shell); returns its exit code, or -1 if it could not start.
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

}  // namespace

int RunReport(const ReportOptions& opt) {
  RunSet set;
  try {
    set = CollectRuns(opt.dir);
  } catch (const ReportError& e) {
    std::cerr << "softservo report: " << e.what() << "\n";
    return 2;
  }
  for (const auto& p : set.problems)
    std::cerr << "softservo report: " << (opt.strict ? "error" : "warning") << ": "
              << (fs::path(opt.dir) / p.path).generic_string() << ": " << p.message << "\n";
  if (opt.strict && !set.problems.empty()) {
    std::cerr << "softservo report: --strict: " << set.problems.size() << " unusable file(s); nothing written\n";
    return 2;
  }
  const Report rep = ComputeReport(std::move(set));
  const fs::path out = opt.out.empty() ? fs::path(opt.dir) : fs::path(opt.out);

  MarkdownContext ctx;
  ctx.command = "softservo report " + ShellQuote(opt.dir);
  if (!opt.out.empty()) ctx.command += " --out " + ShellQuote(opt.out);
  if (opt.no_plots) ctx.command += " --no-plots";
  int code = 0;
  try {
    std::error_code ec;
    fs::create_directories(out, ec);
    if (ec) throw std::runtime_error(out.string() + ": cannot create: " + ec.message());
    if (opt.no_plots) {
      ctx.plots_note = "--no-plots";
    } else {
      const fs::path plots = out / "plots";
      fs::create_directories(plots, ec);
      if (ec) throw std::runtime_error(plots.string() + ": cannot create: " + ec.message());
      const json manifest = PlotManifest(rep, plots.string(), plots.string());
      if (manifest["plots"].empty()) {
        ctx.plots_note = "no run has a time series";
      } else {
        const std::string manifest_path = (plots / "plots.json").string();
        io::WriteFileAtomic(manifest_path, manifest.dump(2) + "\n");
        std::string script = opt.plot_script;
        if (script.empty())
          if (const char* e = std::getenv("SOFTSERVO_REPORT_PLOTS"); e && *e) script = e;
        if (script.empty()) script = std::string(SOFTSERVO_SOURCE_DIR) + "/tools/report_plots.py";
        const std::vector<std::string> args = {opt.python, script, manifest_path, "--quiet"};
        const int rc = fs::exists(script, ec) ? Spawn(args) : -2;
        if (rc != 0) {
          ctx.plots_note = rc == -2   ? "the plotting script " + script + " is missing"
                           : rc == -1 ? "could not start " + opt.python
                                      : "tools/report_plots.py failed (exit " + std::to_string(rc) + ", see stderr)";
          std::cerr << "softservo report: plots not made: " << ctx.plots_note << "\n";
          code = 3;
        } else {
          for (const auto& p : manifest["plots"]) {
            const fs::path png = plots / p["file"].get<std::string>();
            if (fs::is_regular_file(png, ec) && fs::file_size(png, ec) > 0)
              ctx.plots.push_back(png.lexically_normal().lexically_relative(out).generic_string());
          }
        }
      }
    }
    io::WriteFileAtomic((out / "report.json").string(), ReportJson(rep, ctx).dump(2) + "\n");
    io::WriteFileAtomic((out / "report.md").string(), ReportMarkdown(rep, ctx));
  } catch (const std::exception& e) {
    std::cerr << "softservo report: " << e.what() << "\n";
    return 3;
  }
  if (!opt.quiet) {
    int converged = 0;
    for (const auto& r : rep.set.runs) converged += r.status == "converged";
    std::printf("%zu run%s (%d converged), %zu problem(s); wrote %s/report.md, report.json%s\n", rep.set.runs.size(),
                rep.set.runs.size() == 1 ? "" : "s",
                converged, rep.set.problems.size(), out.generic_string().c_str(),
                ctx.plots.empty() ? "" : (" and " + std::to_string(ctx.plots.size()) + " plot(s)").c_str());
  }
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

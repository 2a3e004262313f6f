#include "tools/sweep/spec.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <stdexcept>

#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/digest.h"
#include "scenario/scenario_file.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// The keys of each object of a sweep file (SweepKeys() and the unknown-key check use
// the same lists).
const std::vector<std::string> kTopKeys = {"name", "description", "notes", "base", "set",
                                           "axes", "variants",    "runs",  "seeds", "plan"};
const std::vector<std::string> kAxisKeys = {"name", "path", "values", "labels", "description"};
const std::vector<std::string> kValueKeys = {"label", "set", "axes", "description"};
const std::vector<std::string> kVariantKeys = {"name", "set", "description"};
const std::vector<std::string> kRunKeys = {"name", "set", "labels", "description"};
// label names that would clash with runs.csv's own columns or the generated labels
const std::set<std::string> kReservedLabels = {"run_id", "seed",  "status",        "final_error_mm", "time_to_1mm_s",
                                               "max_force_n", "frames", "wall_s", "config_sha256", "exit",
                                               "variant", "run"};

std::string Describe(const json& v) {
  std::string text = v.dump();
  if (text.size() > 60) text = text.substr(0, 57) + "...";
  return std::string(v.type_name()) + " " + text;
}

bool IsPrefix(const std::string& prefix, const std::string& path) {
  return path.size() > prefix.size() && path.compare(0, prefix.size(), prefix) == 0 && path[prefix.size()] == '/';
}
bool Related(const std::string& a, const std::string& b) { return a == b || IsPrefix(a, b) || IsPrefix(b, a); }

bool ValidName(const std::string& name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

// A run-id part: [A-Za-z0-9.+-] kept, anything else (the '_' separator included) -> '-'
std::string Sanitize(const std::string& label) {
  std::string out;
  for (char c : label) {
    const bool keep = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                      c == '+' || c == '-';
    out += keep ? c : '-';
  }
  if (!out.empty() && out[0] == '.') out[0] = '-';  // never "." / ".." / a hidden folder
  return out;
}

// A label, its overrides: one point of an axis (or of a product of axes)
struct Combo {
  std::vector<std::pair<std::string, std::string>> labels;
  std::vector<SweepSet> sets;
};

Combo Join(const Combo& a, const Combo& b) {
  Combo c = a;
  c.labels.insert(c.labels.end(), b.labels.begin(), b.labels.end());
  c.sets.insert(c.sets.end(), b.sets.begin(), b.sets.end());
  return c;
}

class SweepParser {
 public:
  explicit SweepParser(std::string file) : file_(std::move(file)) {}

  void Error(const std::string& pointer, const std::string& message) {
    errors_.push_back(file_ + ": " + (pointer.empty() ? "" : pointer + ": ") + message);
  }
  const std::vector<std::string>& errors() const { return errors_; }

  // An object with only `keys`; unknown keys are errors. False when not an object.
  bool Object(const json& v, const std::string& pointer, const std::vector<std::string>& keys,
              const std::string& what) {
    if (!v.is_object()) {
      Error(pointer.empty() ? "/" : pointer, "expected " + what + " (a JSON object), got " + Describe(v));
      return false;
    }
    for (const auto& [key, child] : v.items()) {
      if (std::find(keys.begin(), keys.end(), key) != keys.end()) continue;
      std::string list;
      for (const auto& k : keys) list += (list.empty() ? "\"" : ", \"") + k + "\"";
      Error(pointer + "/" + key, "unknown key (expected one of " + list + "; see docs/sweep.md)");
    }
    return true;
  }

  // A non-empty string at obj[key]; "" when absent (error if required) or wrong.
  std::string String(const json& obj, const std::string& pointer, const std::string& key, bool required) {
    if (!obj.contains(key)) {
      if (required) Error(pointer + "/" + key, "required key missing (expected a string)");
      return "";
    }
    const json& v = obj[key];
    if (!v.is_string() || v.get<std::string>().empty()) {
      Error(pointer + "/" + key, "expected a non-empty string, got " + Describe(v));
      return "";
    }
    return v.get<std::string>();
  }

  // A label name (axis name, explicit run's label key).
  void CheckName(const std::string& name, const std::string& pointer) {
    if (!ValidName(name))
      Error(pointer, "expected a name of letters, digits, '_' and '-', got \"" + name + "\"");
    else if (kReservedLabels.count(name))
      Error(pointer, "\"" + name + "\" is reserved (a runs.csv column or a generated label); choose another name");
  }

  // A scenario pointer key of a "set" object.
  bool CheckPointer(const std::string& pointer, const std::string& at) {
    if (pointer.size() < 2 || pointer[0] != '/') {
      Error(at, "expected a scenario JSON pointer such as \"/controller/type\", got \"" + pointer + "\"");
      return false;
    }
    try {
      const json::json_pointer p(pointer);
    } catch (const json::exception& e) {
      Error(at, "invalid JSON pointer \"" + pointer + "\": " + e.what());
      return false;
    }
    return true;
  }

  // {"/pointer": value, ...} at `pointer`
  std::vector<SweepSet> Sets(const json& v, const std::string& pointer) {
    std::vector<SweepSet> out;
    if (!v.is_object()) {
      Error(pointer, "expected an object of scenario keys {\"/json/pointer\": value, ...}, got " + Describe(v));
      return out;
    }
    for (const auto& [key, value] : v.items())
      if (CheckPointer(key, pointer)) out.push_back({key, value, pointer});
    return out;
  }

  // A list of axes crossed with one another; `scope`: axis names already in use above.
  std::vector<Combo> Axes(const json& axes, const std::string& pointer, std::set<std::string> scope) {
    std::vector<Combo> product = {Combo{}};
    if (!axes.is_array() || axes.empty()) {
      Error(pointer, "expected a non-empty array of axes, got " + Describe(axes));
      return product;
    }
    std::vector<std::string> names;
    for (size_t i = 0; i < axes.size(); ++i) {
      const std::string at = pointer + "/" + std::to_string(i);
      if (!Object(axes[i], at, kAxisKeys, "an axis {\"name\", \"values\", ...}")) continue;
      const std::string name = String(axes[i], at, "name", true);
      if (!name.empty()) {
        CheckName(name, at + "/name");
        if (scope.count(name)) Error(at + "/name", "axis \"" + name + "\" is already an axis of this sweep");
        scope.insert(name);
      }
      names.push_back(name);
    }
    for (size_t i = 0; i < axes.size(); ++i) {
      if (!axes[i].is_object()) continue;
      const std::vector<Combo> points = Axis(axes[i], pointer + "/" + std::to_string(i), names[i], scope);
      std::vector<Combo> next;
      for (const Combo& a : product)
        for (const Combo& b : points) next.push_back(Join(a, b));
      product = std::move(next);
    }
    return product;
  }

  // One axis: either "path" + plain "values" (+ "labels"), or values {"label", "set", "axes"}.
  std::vector<Combo> Axis(const json& axis, const std::string& at, const std::string& name,
                          const std::set<std::string>& scope) {
    std::vector<Combo> points;
    if (!axis.contains("values")) {
      Error(at + "/values", "required key missing (expected a non-empty array)");
      return points;
    }
    const json& values = axis["values"];
    if (!values.is_array() || values.empty()) {
      Error(at + "/values", "expected a non-empty array, got " + Describe(values));
      return points;
    }
    std::set<std::string> seen;
    auto label_once = [&](const std::string& label, const std::string& where) {
      if (!seen.insert(label).second) Error(where, "label \"" + label + "\" appears twice in this axis");
    };
    if (axis.contains("path")) {
      const std::string path = String(axis, at, "path", true);
      if (!path.empty()) CheckPointer(path, at + "/path");
      std::vector<std::string> labels;
      if (axis.contains("labels")) {
        const json& l = axis["labels"];
        if (!l.is_array() || l.size() != values.size()) {
          Error(at + "/labels", "expected an array of " + std::to_string(values.size()) +
                                    " strings (one per value), got " + Describe(l));
        } else {
          for (size_t j = 0; j < l.size(); ++j) {
            if (!l[j].is_string() || l[j].get<std::string>().empty())
              Error(at + "/labels/" + std::to_string(j), "expected a non-empty string, got " + Describe(l[j]));
            labels.push_back(l[j].is_string() ? l[j].get<std::string>() : "?");
          }
        }
      }
      for (size_t j = 0; j < values.size(); ++j) {
        const json& v = values[j];
        const std::string label = !labels.empty() ? labels[j] : v.is_string() ? v.get<std::string>() : v.dump();
        label_once(label, at + (labels.empty() ? "/values/" : "/labels/") + std::to_string(j));
        points.push_back(Combo{{{name, label}}, {{path, v, at + "/values/" + std::to_string(j)}}});
      }
      return points;
    }
    if (axis.contains("labels"))
      Error(at + "/labels", "\"labels\" goes with \"path\"; values that are {\"label\", \"set\"} blocks carry their own label");
    std::set<std::string> inner_scope = scope;
    for (size_t j = 0; j < values.size(); ++j) {
      const std::string vat = at + "/values/" + std::to_string(j);
      if (!Object(values[j], vat, kValueKeys,
                  "a value {\"label\": ..., \"set\": {\"/pointer\": value, ...}} (or give the axis a \"path\")"))
        continue;
      const std::string label = String(values[j], vat, "label", true);
      if (!label.empty()) label_once(label, vat + "/label");
      Combo own{{{name, label}}, {}};
      if (values[j].contains("set")) own.sets = Sets(values[j]["set"], vat + "/set");
      if (!values[j].contains("axes")) {
        points.push_back(own);
        continue;
      }
      for (const Combo& inner : Axes(values[j]["axes"], vat + "/axes", inner_scope)) points.push_back(Join(own, inner));
    }
    return points;
  }

  // A non-empty array of named blocks at `path` (/variants, /runs): each an object with
  // `keys` and a unique "name", which labels its Combo as `kind`; `fields` (the keys as
  // the messages show them) and `fill` (the rest of one block into its Combo) differ.
  template <class Fill>
  std::vector<Combo> NamedBlocks(const json& blocks, const std::string& path, const std::vector<std::string>& keys,
                                 const std::string& kind, const std::string& fields, Fill fill) {
    std::vector<Combo> out;
    std::set<std::string> seen;
    if (!blocks.is_array() || blocks.empty()) {
      Error(path, "expected a non-empty array of " + fields + ", got " + Describe(blocks));
      return out;
    }
    for (size_t i = 0; i < blocks.size(); ++i) {
      const std::string at = path + "/" + std::to_string(i);
      if (!Object(blocks[i], at, keys, "a " + kind + " " + fields)) continue;
      const std::string name = String(blocks[i], at, "name", true);
      if (!name.empty() && !seen.insert(name).second) Error(at + "/name", kind + " \"" + name + "\" appears twice");
      Combo c{{{kind, name}}, {}};
      fill(blocks[i], at, c);
      out.push_back(c);
    }
    return out;
  }

  // /variants: named blocks of keys, crossed with the axes.
  std::vector<Combo> Variants(const json& variants) {
    return NamedBlocks(variants, "/variants", kVariantKeys, "variant", "{\"name\", \"set\"}",
                       [this](const json& v, const std::string& at, Combo& c) {
                         if (v.contains("set")) c.sets = Sets(v["set"], at + "/set");
                       });
  }

  // /runs: explicit runs, each with its own name, keys and labels.
  std::vector<Combo> Runs(const json& runs) {
    return NamedBlocks(runs, "/runs", kRunKeys, "run", "{\"name\", \"set\", \"labels\"}",
                       [this](const json& r, const std::string& at, Combo& c) {
                         if (r.contains("labels")) RunLabels(r["labels"], at + "/labels", c);
                         if (r.contains("set")) c.sets = Sets(r["set"], at + "/set");
                       });
  }

  // An explicit run's {"label name": "label", ...} at `at`, appended to c's labels.
  void RunLabels(const json& labels, const std::string& at, Combo& c) {
    if (!labels.is_object()) {
      Error(at, "expected an object {\"label name\": \"label\", ...}, got " + Describe(labels));
      return;
    }
    for (const auto& [key, value] : labels.items()) {
      CheckName(key, at + "/" + key);
      if (!value.is_string() || value.get<std::string>().empty())
        Error(at + "/" + key, "expected a non-empty string, got " + Describe(value));
      else
        c.labels.push_back({key, value.get<std::string>()});
    }
  }

  // /seeds: distinct integers in [0, 2^31 - 1].
  std::vector<int64_t> Seeds(const json& s) {
    std::vector<int64_t> seeds;
    if (!s.is_array() || s.empty()) {
      Error("/seeds", "expected a non-empty array of integers, got " + Describe(s));
      return seeds;
    }
    std::set<int64_t> seen;
    for (size_t i = 0; i < s.size(); ++i) {
      const std::string at = "/seeds/" + std::to_string(i);
      if (!s[i].is_number_integer() || s[i].get<int64_t>() < 0 || s[i].get<int64_t>() > 2147483647)
        Error(at, "expected an integer in [0, 2147483647], got " + Describe(s[i]));
      else if (!seen.insert(s[i].get<int64_t>()).second)
        Error(at, "seed " + s[i].dump() + " appears twice");
      else
        seeds.push_back(s[i].get<int64_t>());
    }
    return seeds;
  }

 private:
  std::string file_;
  std::vector<std::string> errors_;
};

// Adds one override to a run's list. The sweep's "set" gives defaults: a later key equal
// to or above one of them replaces it. Two other sources setting related keys (the same,
// or one inside the other) are an error, returned as text.
std::string AddSet(std::vector<SweepSet>& sets, const SweepSet& s) {
  const bool command_line = s.source.rfind("--set", 0) == 0;  // wins over the file
  for (auto it = sets.begin(); it != sets.end();) {
    if (!Related(it->pointer, s.pointer) || it->source == s.source) {
      ++it;
      continue;
    }
    if (it->source == "/set" || command_line) {
      if (it->pointer == s.pointer || IsPrefix(s.pointer, it->pointer)) {
        it = sets.erase(it);
        continue;
      }
      ++it;  // a default block that s refines: applied first, kept
      continue;
    }
    return s.source + ": " + s.pointer + ": also set by " + it->source +
           (it->pointer == s.pointer ? "" : " (" + it->pointer + ")") + "; a run must get each key from one place";
  }
  sets.push_back(s);
  return "";
}

// Errors common to many runs are reported once, with the runs they concern.
class GroupedErrors {
 public:
  void Add(const std::string& message, const std::string& run_id) {
    auto [it, fresh] = index_.emplace(message, order_.size());
    if (fresh) order_.push_back({message, {}});
    auto& runs = order_[it->second].second;
    if (runs.empty() || runs.back() != run_id) runs.push_back(run_id);
  }
  std::vector<std::string> Lines(size_t total_runs) const {
    std::vector<std::string> out;
    for (const auto& [message, runs] : order_) {
      std::string note;
      if (runs.size() == 1 && total_runs == 1) note = "";
      else if (runs.size() == total_runs) note = " [all " + std::to_string(total_runs) + " runs]";
      else if (runs.size() == 1) note = " [run " + runs[0] + "]";
      else {
        note = " [runs ";
        for (size_t i = 0; i < std::min<size_t>(3, runs.size()); ++i) note += (i ? ", " : "") + runs[i];
        if (runs.size() > 3) note += " and " + std::to_string(runs.size() - 3) + " more";
        note += "]";
      }
      out.push_back(message + note);
    }
    return out;
  }
  bool empty() const { return order_.empty(); }

 private:
  std::map<std::string, size_t> index_;
  std::vector<std::pair<std::string, std::vector<std::string>>> order_;
};

nlohmann::ordered_json Ordered(const json& v) { return nlohmann::ordered_json::parse(v.dump()); }

// What LoadSweep's steps share: the sweep file read and checked, its runs before expansion.
struct SweepSource {
  std::string file;                  // the sweep file as given (the messages' prefix)
  std::vector<SweepSet> forced;      // --set overrides, applied last
  std::vector<SweepSet> defaults;    // the sweep's "set"
  std::vector<Combo> combos;         // axes x variants, then explicit runs
  std::vector<bool> explicit_run;    // per combo
  std::vector<int64_t> seeds;        // empty: the scenario's seed
  fs::path base_path;                // the base scenario, relative to the sweep file
  json base_doc;                     // ... loaded once
};

// The command-line overrides "/pointer=value" (the value JSON, else a string).
std::vector<SweepSet> ParseOverrides(const std::vector<std::string>& overrides) {
  std::vector<SweepSet> forced;
  std::vector<std::string> errors;
  for (const std::string& o : overrides) {
    const auto eq = o.find('=');
    const std::string pointer = o.substr(0, eq);
    bool valid = eq != std::string::npos && pointer.size() >= 2 && pointer[0] == '/';
    if (valid) {
      try {
        const json::json_pointer p(pointer);
      } catch (const json::exception&) {
        valid = false;
      }
    }
    if (!valid) {
      errors.push_back("--set " + o + ": expected /json/pointer=value");
      continue;
    }
    try {
      forced.push_back({pointer, io::ParseSetValue(o.substr(eq + 1), "--set " + o + ": " + pointer), "--set " + o});
    } catch (const io::ScenarioError& e) {
      errors.push_back(e.what());
    }
  }
  if (!errors.empty()) throw io::ScenarioError(errors);
  return forced;
}

// The same reader as scenarios (limits, parse errors with line and column), without "base"
// handling: a sweep's "base" names its scenario.
json ReadSweepFile(const std::string& path) { return io::ReadJsonFile(path); }

// The runs of the file: axes x variants, then explicit runs (each later x seeds).
void ReadCombos(SweepParser& p, const json& doc, SweepSource& src) {
  const bool product = doc.contains("axes") || doc.contains("variants") || !doc.contains("runs");
  if (product) {
    std::vector<Combo> points = doc.contains("axes") ? p.Axes(doc["axes"], "/axes", {}) : std::vector<Combo>{Combo{}};
    if (doc.contains("variants")) {
      const std::vector<Combo> named = p.Variants(doc["variants"]);
      std::vector<Combo> crossed;
      for (const Combo& a : points)
        for (const Combo& b : named) crossed.push_back(Join(a, b));
      points = std::move(crossed);
    }
    src.combos = points;
    src.explicit_run.assign(src.combos.size(), false);
  }
  if (doc.contains("runs")) {
    for (const Combo& c : p.Runs(doc["runs"])) {
      src.combos.push_back(c);
      src.explicit_run.push_back(true);
    }
  }
}

// The base scenario (its errors prefixed with the sweep file's /base).
json LoadBase(const SweepSource& src) {
  try {
    return io::LoadJsonWithBase(src.base_path.string());
  } catch (const io::ScenarioError& e) {
    std::vector<std::string> errors;
    for (const auto& line : e.errors()) errors.push_back(src.file + ": /base: " + line);
    throw io::ScenarioError(errors);
  }
}

// A run's id: its labels (an explicit run: its name) and its seed, sanitised, joined by '_'.
std::string RunId(const Combo& combo, bool explicit_run, int64_t seed) {
  std::vector<std::string> parts;
  if (explicit_run) parts.push_back(Sanitize(combo.labels[0].second));
  else
    for (const auto& [name, label] : combo.labels) parts.push_back(Sanitize(label));
  if (seed >= 0) parts.push_back("s" + std::to_string(seed));
  std::string id;
  for (const auto& part : parts) id += (id.empty() ? "" : "_") + part;
  return id.empty() ? "run" : id;
}

// A run's overrides in the order they apply: the sweep's "set", the combo's, the seed
// (k-th of /seeds), the command line's, and /name unless the sweep names the run.
// Returns the conflicts.
std::vector<std::string> RunSets(const SweepSource& src, const Combo& combo, int64_t seed, size_t k, SweepRun& run) {
  std::vector<std::string> conflicts;
  for (const SweepSet& s : src.defaults) run.sets.push_back(s);
  for (const SweepSet& s : combo.sets)
    if (auto e = AddSet(run.sets, s); !e.empty()) conflicts.push_back(e);
  if (seed >= 0)
    if (auto e = AddSet(run.sets, {"/seed", seed, "/seeds/" + std::to_string(k)}); !e.empty())
      conflicts.push_back(e);
  for (const SweepSet& s : src.forced) AddSet(run.sets, s);
  // a run is named after its id, unless the sweep names it
  if (std::none_of(run.sets.begin(), run.sets.end(), [](const SweepSet& s) { return Related(s.pointer, "/name"); }))
    run.sets.insert(run.sets.begin(), SweepSet{"/name", run.run_id, "(run id)"});
  return conflicts;
}

// A scenario error of a run: where the sweep set the key when it did, else at /base.
std::string LocateScenarioError(const SweepSource& src, const SweepRun& run, const std::string& line) {
  const std::string prefix = src.base_path.string() + ": ";
  std::string message = src.file + ": /base: " + line;
  if (line.compare(0, prefix.size(), prefix) == 0 && line.size() > prefix.size() && line[prefix.size()] == '/') {
    const std::string rest = line.substr(prefix.size());
    const size_t colon = rest.find(": ");
    const std::string key = rest.substr(0, colon), text = colon == std::string::npos ? "" : rest.substr(colon + 2);
    for (auto s = run.sets.rbegin(); s != run.sets.rend(); ++s) {
      if (!Related(s->pointer, key)) continue;
      message = src.file + ": " + s->source + ": " + s->pointer + ": " +
                (key == s->pointer ? "" : "(scenario key " + key + ") ") + text;
      break;
    }
  }
  return message;
}

// The run's scenario: the base with its overrides, validated as `softservo run` will
// (unless `validate` is false: its overrides conflict); sets its seed and config hash.
void CheckRunScenario(const SweepSource& src, bool validate, SweepRun& run, GroupedErrors& errors) {
  json scenario = src.base_doc;
  bool applied = true;
  for (const SweepSet& s : run.sets) {
    try {
      scenario[json::json_pointer(s.pointer)] = s.value;
    } catch (const json::exception& e) {
      errors.Add(src.file + ": " + s.source + ": " + s.pointer + ": cannot set it in the scenario: " + e.what(),
                 run.run_id);
      applied = false;
    }
  }
  if (!applied || !validate) return;
  try {
    json resolved;
    ParseScenario(scenario, src.base_path.string(), &resolved);
    run.config_sha256 = io::Sha256Hex(resolved.dump());
    run.seed = resolved["seed"].get<int64_t>();
  } catch (const io::ScenarioError& e) {
    // an error at a key the sweep set is reported where the sweep set it
    for (const std::string& line : e.errors()) errors.Add(LocateScenarioError(src, run, line), run.run_id);
  }
}

// Every combo x every seed: the runs, each with its id, overrides and validated scenario.
void ExpandRuns(const SweepSource& src, Sweep& sweep, GroupedErrors& errors) {
  std::map<std::string, int> ids;
  const std::vector<int64_t> seed_list = src.seeds.empty() ? std::vector<int64_t>{-1} : src.seeds;
  for (size_t c = 0; c < src.combos.size(); ++c) {
    for (size_t k = 0; k < seed_list.size(); ++k) {
      SweepRun run;
      run.index = static_cast<int>(sweep.runs.size());
      run.labels = src.combos[c].labels;
      run.run_id = RunId(src.combos[c], src.explicit_run[c], seed_list[k]);
      const std::vector<std::string> conflicts = RunSets(src, src.combos[c], seed_list[k], k, run);
      for (const auto& e : conflicts) errors.Add(src.file + ": " + e, run.run_id);
      if (auto [it, fresh] = ids.emplace(run.run_id, run.index); !fresh)
        errors.Add(src.file + ": two runs get the id \"" + run.run_id + "\" (runs " + std::to_string(it->second + 1) +
                       " and " + std::to_string(run.index + 1) + "); give the axes' values distinct labels",
                   run.run_id);
      for (const auto& [name, label] : run.labels)
        if (std::find(sweep.label_names.begin(), sweep.label_names.end(), name) == sweep.label_names.end())
          sweep.label_names.push_back(name);
      CheckRunScenario(src, conflicts.empty(), run, errors);
      sweep.runs.push_back(std::move(run));
    }
  }
}

}  // namespace

Sweep LoadSweep(const std::string& path, const std::vector<std::string>& overrides) {
  SweepSource src;
  src.file = path;
  src.forced = ParseOverrides(overrides);
  const json doc = ReadSweepFile(path);
  SweepParser p(src.file);
  Sweep sweep;
  sweep.file = fs::absolute(path).lexically_normal().string();
  if (!p.Object(doc, "", kTopKeys, "a sweep")) throw io::ScenarioError(p.errors());
  sweep.name = doc.contains("name") ? p.String(doc, "", "name", false) : fs::path(path).stem().string();
  const std::string base = p.String(doc, "", "base", true);
  if (doc.contains("set")) src.defaults = p.Sets(doc["set"], "/set");
  ReadCombos(p, doc, src);
  if (doc.contains("seeds")) src.seeds = p.Seeds(doc["seeds"]);
  if (doc.contains("plan")) {
    if (doc["plan"].is_boolean()) sweep.plan = doc["plan"].get<bool>();
    else p.Error("/plan", "expected true or false (every run with `softservo run --plan`), got " + Describe(doc["plan"]));
  }
  if (!p.errors().empty()) throw io::ScenarioError(p.errors());

  src.base_path = (fs::path(path).parent_path() / base).lexically_normal();
  sweep.base = fs::absolute(src.base_path).lexically_normal().string();
  src.base_doc = LoadBase(src);
  GroupedErrors errors;
  ExpandRuns(src, sweep, errors);
  if (!errors.empty()) throw io::ScenarioError(errors.Lines(sweep.runs.size()));
  return sweep;
}

nlohmann::ordered_json RunJson(const SweepRun& run) {
  nlohmann::ordered_json labels = nlohmann::ordered_json::object(), overrides = nlohmann::ordered_json::object();
  for (const auto& [name, label] : run.labels) labels[name] = label;
  for (const SweepSet& s : run.sets) overrides[s.pointer] = Ordered(s.value);
  nlohmann::ordered_json j;
  j["run_id"] = run.run_id;
  j["labels"] = labels;
  j["overrides"] = overrides;
  j["seed"] = run.seed;
  return j;
}

nlohmann::ordered_json SweepJson(const Sweep& sweep) {
  nlohmann::ordered_json j;
  j["format"] = "softservo-sweep/1";
  j["sweep_file"] = sweep.file;
  j["name"] = sweep.name;
  j["base"] = sweep.base;
  j["label_names"] = sweep.label_names;
  if (sweep.plan) j["plan"] = true;
  j["runs"] = nlohmann::ordered_json::array();
  for (const SweepRun& run : sweep.runs) {
    nlohmann::ordered_json r = RunJson(run);
    r["index"] = run.index;
    r["config_sha256"] = run.config_sha256;
    j["runs"].push_back(r);
  }
  return j;
}

Sweep SweepFromJson(const nlohmann::ordered_json& j) {
  try {
    if (j.value("format", "") != "softservo-sweep/1")
      throw std::runtime_error("not a resolved sweep (\"format\": \"softservo-sweep/1\" missing)");
    Sweep sweep;
    sweep.file = j.at("sweep_file").get<std::string>();
    sweep.name = j.at("name").get<std::string>();
    sweep.base = j.at("base").get<std::string>();
    sweep.label_names = j.at("label_names").get<std::vector<std::string>>();
    sweep.plan = j.value("plan", false);
    for (const auto& r : j.at("runs")) {
      SweepRun run;
      run.index = r.at("index").get<int>();
      run.run_id = r.at("run_id").get<std::string>();
      for (const auto& [name, label] : r.at("labels").items()) run.labels.push_back({name, label.get<std::string>()});
      for (const auto& [pointer, value] : r.at("overrides").items())
        run.sets.push_back({pointer, json::parse(value.dump()), "sweep.json"});
      run.seed = r.at("seed").get<int64_t>();
      run.config_sha256 = r.at("config_sha256").get<std::string>();
      sweep.runs.push_back(std::move(run));
    }
    return sweep;
  } catch (const nlohmann::ordered_json::exception& e) {
    throw std::runtime_error(std::string("sweep.json: ") + e.what());
  }
}

std::string Label(const SweepRun& run, const std::string& name) {
  for (const auto& [n, label] : run.labels)
    if (n == name) return label;
  return "";
}

std::vector<std::string> SetArguments(const SweepRun& run) {
  std::vector<std::string> args;
  for (const SweepSet& s : run.sets) {
    args.push_back("--set");
    args.push_back(s.pointer + "=" + s.value.dump());
  }
  return args;
}

std::vector<std::string> SweepKeys() {
  std::vector<std::string> keys;
  for (const auto& k : kTopKeys) keys.push_back("/" + k);
  for (const auto& k : kAxisKeys) keys.push_back("/axes/*/" + k);
  for (const auto& k : kValueKeys) keys.push_back("/axes/*/values/*/" + k);
  for (const auto& k : kVariantKeys) keys.push_back("/variants/*/" + k);
  for (const auto& k : kRunKeys) keys.push_back("/runs/*/" + k);
  return keys;
}

}  // namespace softservo

// Sweep files: one base scenario and the runs made from it — axes crossed as a
// cartesian product (an axis value may be a whole block of scenario keys, and may carry
// axes of its own), named variants crossed with the axes, explicit runs, and seeds.
// Format: docs/sweep.md (checked against SweepKeys() by a test). Every run's resolved
// scenario is validated by LoadSweep, before anything runs.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

namespace softservo {

// One override of a run: a scenario key and its value, and where the sweep file set it.
struct SweepSet {
  std::string pointer;   // scenario JSON pointer, e.g. "/controller/type"
  nlohmann::json value;  // any JSON; validated by the scenario parser
  std::string source;    // sweep-file JSON pointer of what set it, e.g. "/axes/1/values/0/set"
};

struct SweepRun {
  int index = 0;       // position in the sweep: the run order of runs.csv and of the array job
  std::string run_id;  // folder name under runs/: labels joined by '_', characters [A-Za-z0-9.+-_]; unique
  // (label name, label) in axis order: axis names, "variant", "run" (explicit runs)
  std::vector<std::pair<std::string, std::string>> labels;
  // overrides in the order they are applied (the sweep's "set", the axes outer to inner,
  // the variant, the explicit run, the seed); passed to `softservo run` as --set
  std::vector<SweepSet> sets;
  int64_t seed = 1;            // the run's resolved /seed
  std::string config_sha256;   // SHA-256 of the resolved scenario: the run's summary.json has the same
};

struct Sweep {
  std::string file;   // the sweep file, absolute
  std::string name;   // /name, else the file's stem
  std::string base;   // the base scenario, absolute (as given: relative to the sweep file)
  std::vector<std::string> label_names;  // every label name, in first-appearance order (runs.csv columns)
  std::vector<SweepRun> runs;
  bool plan = false;  // /plan: every run with `softservo run --plan` (the plan in its summary.json)
};

// Reads, expands and validates a sweep file and every run's scenario; throws
// io::ScenarioError listing every problem (file, JSON pointer, expected, got; the runs
// concerned). `overrides` ("/pointer=value", as `softservo run --set`; the value is JSON,
// else a string) are applied to every run, last: they win over the file's settings.
Sweep LoadSweep(const std::string& path, const std::vector<std::string>& overrides = {});

// DIR/sweep.json: the resolved sweep (every run with its id, labels, overrides, seed,
// config hash). SweepFromJson reads it back (the Slurm tasks do); throws std::runtime_error.
nlohmann::ordered_json SweepJson(const Sweep& sweep);
Sweep SweepFromJson(const nlohmann::ordered_json& doc);

// DIR/runs/<run_id>/run.json: {"run_id", "labels", "overrides", "seed"}.
nlohmann::ordered_json RunJson(const SweepRun& run);

// The value of label `name` of a run, or "" when the run has no such label.
std::string Label(const SweepRun& run, const std::string& name);

// "--set", "/pointer=value", ... for `softservo run`.
std::vector<std::string> SetArguments(const SweepRun& run);

// Every key a sweep file may hold, as JSON pointers with "*" for array items (docs check).
std::vector<std::string> SweepKeys();

}  // namespace softservo

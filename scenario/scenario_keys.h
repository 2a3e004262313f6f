// The scenario keys in one table: JSON pointer, type, unit, default, range and meaning of
// every key a scenario file may hold. The parser (scenario/scenario_file.cc reads each key with
// the table's default, range and unit), `--set` (validated by that parser) and the key
// table of docs/scenario.md (ScenarioKeysMarkdown, `softservo scenario-keys`; a test
// checks that the committed file holds it) all come from here.
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

namespace softservo {

enum class KeyType {
  kString,   // one of `choices` (any string when empty)
  kInteger,  // in [lo, hi]
  kNumber,   // finite, in [lo, hi] `unit`
  kBool,
  kVector,   // `size` numbers, each in [lo, hi] `unit`
  kAny,      // free-form JSON, copied to config.json
  kFaults,   // the array of sensing-fault windows (/camera/faults)
  kObjects,  // an array of objects whose fields the doc names (/task/features, /task/manipulated)
};

struct ScenarioKey {
  const char* pointer;
  KeyType type;
  const char* unit = "";         // in the key's name and in error messages ("" = none)
  nlohmann::json default_value = nullptr;  // null: required, computed (default_note) or none
  double lo = 0, hi = 0;         // inclusive range (numbers, integers, vector elements)
  std::vector<std::string> choices = {};  // strings: the allowed values, the default's first
  int size = 0;                  // vectors: number of elements
  bool required = false;         // a scenario must give it
  bool optional = false;         // no default: read (and resolved) only when given
  std::string default_note = "";  // what the docs add to the default (a computed or other default)
  const char* doc = "";          // what it means
  // The key's value shapes the scanned coarse mesh (tools/scan.h), so it is part of the
  // scan's cache key (ScanInputs). True unless the table says otherwise: a new key
  // changes the key (a cache miss) until it is marked as not reaching the scan, never
  // leaves it unchanged (a stale mesh served).
  bool reaches_scan = true;
};

// Every key, in the order of docs/scenario.md (a static array of entries, scenario_keys.cc).
std::span<const ScenarioKey> ScenarioKeyTable();

// The table's entry for pointer; throws std::out_of_range for a pointer not in the table.
const ScenarioKey& FindScenarioKey(const std::string& pointer);

// The resolved values (ParseScenario's `resolved`) of every key that reaches the scan, as
// {pointer: value} (null for a key the resolved scenario does not hold).
nlohmann::json ScanInputs(const nlohmann::json& resolved);

// /object/size_mm of a slab (the table's default is the half-ellipsoid's) [mm]:
// io::DefaultShapeSizeMm("slab").
Eigen::Vector3d SlabSizeMm();

// The key table of docs/scenario.md (Markdown, one row per key), and that file's text
// with the table between its markers replaced (throws std::runtime_error without them).
std::string ScenarioKeysMarkdown();
std::string WithScenarioKeysTable(const std::string& doc_text);

}  // namespace softservo

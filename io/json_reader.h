// Strict JSON reading for scenario files: every value is read through a JSON pointer
// with its type, range and unit; every problem is collected (file, pointer, expected,
// got) and reported at once; keys never read are errors ("unknown key"). The values
// actually used, defaults included, are collected into `resolved()`.
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace softservo::io {

class ScenarioError : public std::runtime_error {
 public:
  explicit ScenarioError(const std::vector<std::string>& errors);
  const std::vector<std::string>& errors() const { return errors_; }

 private:
  std::vector<std::string> errors_;
};

class JsonOrigins;  // io/json_file.h

class JsonReader {
 public:
  JsonReader(nlohmann::json root, std::string file);
  // Messages name the source of each value (its file in a "base" chain, its --set)
  // instead of `file`; origins must outlive the reader.
  void SetOrigins(const JsonOrigins* origins) { origins_ = origins; }

  bool Has(const std::string& pointer) const;
  // Numbers: the fallback when absent; range inclusive [lo, hi]; unit for messages.
  double Number(const std::string& pointer, double fallback, double lo, double hi, const std::string& unit);
  int Integer(const std::string& pointer, int fallback, int lo, int hi);
  bool Bool(const std::string& pointer, bool fallback);
  std::string String(const std::string& pointer, const std::string& fallback,
                     const std::vector<std::string>& allowed = {});
  // Fixed-size arrays of numbers, each in [lo, hi].
  Eigen::VectorXd Vector(const std::string& pointer, const Eigen::VectorXd& fallback, double lo, double hi,
                         const std::string& unit, bool required = false);
  // Marks an object as known without reading its keys (free-form, e.g. "notes").
  void Ignore(const std::string& pointer);

  void Error(const std::string& pointer, const std::string& message);
  size_t ErrorCount() const { return errors_.size(); }
  // Adds an "unknown key" error for every key never read, then throws if any error.
  void Finish();
  const nlohmann::json& resolved() const { return resolved_; }
  // The value `resolved()` holds at pointer (one already read), replaced: a file key's
  // path as it was resolved.
  void SetResolved(const std::string& pointer, const nlohmann::json& value);
  const std::string& file() const { return file_; }
  // The folder a relative path at pointer is relative to: that of the file holding the
  // value (with origins: its file in a "base" chain; "" for a --set: the working
  // directory), without origins that of `file`.
  std::string FolderOf(const std::string& pointer) const;

 private:
  const nlohmann::json* Find(const std::string& pointer);
  void CollectUnknown(const nlohmann::json& node, const std::string& pointer);

  nlohmann::json root_;
  nlohmann::json resolved_ = nlohmann::json::object();
  std::string file_;
  const JsonOrigins* origins_ = nullptr;
  std::vector<std::string> errors_;
  std::vector<std::string> read_;     // pointers read (leaves)
  std::vector<std::string> ignored_;  // subtrees accepted as they are
};

// Loads a JSON file with includes: "base": "other.json" (relative to the file) is
// loaded first and this file is merged over it (RFC 7386 merge patch): LoadJsonChain
// (io/json_file.h) without the origins. Throws ScenarioError.
nlohmann::json LoadJsonWithBase(const std::string& path);

// Applies "--set /json/pointer=value" overrides (io/json_file.h's ApplyOverrides
// without the origins). Throws ScenarioError naming the override.
void ApplyOverrides(nlohmann::json& doc, const std::vector<std::string>& overrides);

}  // namespace softservo::io

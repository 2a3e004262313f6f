#include "io/json_reader.h"

#include "io/json_file.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

namespace softservo::io {
namespace {

std::string Join(const std::vector<std::string>& errors) {
  std::string out;
  for (const auto& e : errors) out += (out.empty() ? "" : "\n") + e;
  return out;
}

std::string Describe(const nlohmann::json& v) {
  if (v.is_null()) return "null";
  std::string text = v.dump();
  if (text.size() > 60) text = text.substr(0, 57) + "...";
  return std::string(v.type_name()) + " " + text;
}

std::string FormatNumber(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

bool IsPrefix(const std::string& prefix, const std::string& path) {
  return path.size() >= prefix.size() && path.compare(0, prefix.size(), prefix) == 0 &&
         (path.size() == prefix.size() || path[prefix.size()] == '/');
}

}  // namespace

ScenarioError::ScenarioError(const std::vector<std::string>& errors)
    : std::runtime_error(Join(errors)), errors_(errors) {}

JsonReader::JsonReader(nlohmann::json root, std::string file) : root_(std::move(root)), file_(std::move(file)) {
  if (!root_.is_object()) errors_.push_back(file_ + ": expected a JSON object at the top level, got " + Describe(root_));
}

const nlohmann::json* JsonReader::Find(const std::string& pointer) {
  read_.push_back(pointer);
  if (!root_.is_object()) return nullptr;
  const nlohmann::json::json_pointer p(pointer);
  if (!root_.contains(p)) return nullptr;
  return &root_.at(p);
}

bool JsonReader::Has(const std::string& pointer) const {
  return root_.is_object() && root_.contains(nlohmann::json::json_pointer(pointer));
}

void JsonReader::Error(const std::string& pointer, const std::string& message) {
  errors_.push_back((origins_ ? origins_->Of(pointer) : file_) + ": " + pointer + ": " + message);
}

double JsonReader::Number(const std::string& pointer, double fallback, double lo, double hi, const std::string& unit) {
  const nlohmann::json* v = Find(pointer);
  double value = fallback;
  if (v) {
    if (!v->is_number()) {
      Error(pointer, "expected a number [" + unit + "], got " + Describe(*v));
    } else {
      value = v->get<double>();
      if (!std::isfinite(value)) Error(pointer, "expected a finite number, got " + FormatNumber(value));
      else if (value < lo || value > hi)
        Error(pointer, "expected a value in [" + FormatNumber(lo) + ", " + FormatNumber(hi) + "]" + (unit.empty() ? "" : " " + unit) + ", got " +
                           FormatNumber(value));
    }
  }
  resolved_[nlohmann::json::json_pointer(pointer)] = value;
  return value;
}

int JsonReader::Integer(const std::string& pointer, int fallback, int lo, int hi) {
  const nlohmann::json* v = Find(pointer);
  int value = fallback;
  if (v) {
    if (!v->is_number_integer()) {
      Error(pointer, "expected an integer, got " + Describe(*v));
    } else {
      const auto wide = v->get<int64_t>();
      if (wide < lo || wide > hi)
        Error(pointer, "expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                           std::to_string(wide));
      else
        value = static_cast<int>(wide);
    }
  }
  resolved_[nlohmann::json::json_pointer(pointer)] = value;
  return value;
}

bool JsonReader::Bool(const std::string& pointer, bool fallback) {
  const nlohmann::json* v = Find(pointer);
  bool value = fallback;
  if (v) {
    if (!v->is_boolean()) Error(pointer, "expected true or false, got " + Describe(*v));
    else value = v->get<bool>();
  }
  resolved_[nlohmann::json::json_pointer(pointer)] = value;
  return value;
}

std::string JsonReader::String(const std::string& pointer, const std::string& fallback,
                               const std::vector<std::string>& allowed) {
  const nlohmann::json* v = Find(pointer);
  std::string value = fallback;
  if (v) {
    if (!v->is_string()) {
      Error(pointer, "expected a string, got " + Describe(*v));
    } else {
      value = v->get<std::string>();
      if (!allowed.empty() && std::find(allowed.begin(), allowed.end(), value) == allowed.end()) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + ("\"" + a + "\"");
        Error(pointer, "expected one of " + list + ", got \"" + value + "\"");
      }
    }
  }
  resolved_[nlohmann::json::json_pointer(pointer)] = value;
  return value;
}

Eigen::VectorXd JsonReader::Vector(const std::string& pointer, const Eigen::VectorXd& fallback, double lo, double hi,
                                   const std::string& unit, bool required) {
  const nlohmann::json* v = Find(pointer);
  Eigen::VectorXd value = fallback;
  const auto n = fallback.size();
  if (!v && required) Error(pointer, "required key missing (expected an array of " + std::to_string(n) + " numbers [" + unit + "])");
  if (v) {
    if (!v->is_array() || static_cast<Eigen::Index>(v->size()) != n) {
      Error(pointer, "expected an array of " + std::to_string(n) + " numbers [" + unit + "], got " + Describe(*v));
    } else {
      for (Eigen::Index i = 0; i < n; ++i) {
        const auto& e = (*v)[i];
        const std::string at = pointer + "/" + std::to_string(i);
        if (!e.is_number()) {
          Error(at, "expected a number [" + unit + "], got " + Describe(e));
          continue;
        }
        const double x = e.get<double>();
        if (!std::isfinite(x) || x < lo || x > hi)
          Error(at, "expected a value in [" + FormatNumber(lo) + ", " + FormatNumber(hi) + "]" + (unit.empty() ? "" : " " + unit) + ", got " +
                        FormatNumber(x));
        value[i] = x;
      }
    }
  }
  nlohmann::json out = nlohmann::json::array();
  for (Eigen::Index i = 0; i < value.size(); ++i) out.push_back(value[i]);
  resolved_[nlohmann::json::json_pointer(pointer)] = out;
  return value;
}

void JsonReader::SetResolved(const std::string& pointer, const nlohmann::json& value) {
  resolved_[nlohmann::json::json_pointer(pointer)] = value;
}

std::string JsonReader::FolderOf(const std::string& pointer) const {
  if (origins_) return origins_->FolderOf(pointer);
  return std::filesystem::path(file_).parent_path().string();
}

void JsonReader::Ignore(const std::string& pointer) {
  ignored_.push_back(pointer);
  if (Has(pointer)) resolved_[nlohmann::json::json_pointer(pointer)] = root_.at(nlohmann::json::json_pointer(pointer));
}

void JsonReader::CollectUnknown(const nlohmann::json& node, const std::string& pointer) {
  for (const auto& prefix : ignored_)
    if (IsPrefix(prefix, pointer)) return;
  if (node.is_object()) {
    bool known_section = pointer.empty();
    for (const auto& r : read_)
      if (IsPrefix(pointer, r)) known_section = true;
    if (!known_section) {  // a whole section nobody reads (e.g. a misspelt "objcet")
      Error(pointer, "unknown key (see docs/scenario.md)");
      return;
    }
    for (const auto& [key, child] : node.items()) {
      std::string escaped;
      for (char c : key) escaped += c == '~' ? "~0" : c == '/' ? "~1" : std::string(1, c);
      CollectUnknown(child, pointer + "/" + escaped);
    }
    return;
  }
  if (std::find(read_.begin(), read_.end(), pointer) != read_.end()) return;
  // an array or value below a leaf that was read as a whole
  for (const auto& r : read_)
    if (IsPrefix(r, pointer)) return;
  bool parent_known = false;  // a key inside an object we read other keys of?
  for (const auto& r : read_)
    if (IsPrefix(pointer.substr(0, pointer.rfind('/')), r)) parent_known = true;
  Error(pointer, std::string("unknown key") + (parent_known ? " (not a setting of this section)" : "") +
                     " (see docs/scenario.md)");
}

void JsonReader::Finish() {
  if (root_.is_object()) CollectUnknown(root_, "");
  if (!errors_.empty()) throw ScenarioError(errors_);
}

nlohmann::json LoadJsonWithBase(const std::string& path) { return LoadJsonChain(path).doc; }

void ApplyOverrides(nlohmann::json& doc, const std::vector<std::string>& overrides) {
  LoadedJson loaded;
  loaded.doc.swap(doc);
  try {
    ApplyOverrides(loaded, overrides);
  } catch (...) {
    doc.swap(loaded.doc);
    throw;
  }
  doc.swap(loaded.doc);
}

}  // namespace softservo::io

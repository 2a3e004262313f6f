#include "io/json_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "io/json_reader.h"

namespace softservo::io {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string Escape(const std::string& key) {
  std::string out;
  for (char c : key) out += c == '~' ? "~0" : c == '/' ? "~1" : std::string(1, c);
  return out;
}

// Builds the document from parser events, refusing what ParseJsonText refuses.
class StrictBuilder {
 public:
  explicit StrictBuilder(std::string source) : source_(std::move(source)) {}

  bool null() { return Put(json(nullptr)); }
  bool boolean(bool v) { return Put(json(v)); }
  bool number_integer(json::number_integer_t v) { return Put(json(v)); }
  bool number_unsigned(json::number_unsigned_t v) { return Put(json(v)); }
  bool number_float(json::number_float_t v, const std::string& text) {
    if (std::fpclassify(v) == FP_SUBNORMAL || (v == 0 && MantissaNonzero(text)))
      return Fail(Here(), "the number " + text + " underflows a double (expected 0 or a magnitude >= 2.2e-308)");
    return Put(json(v));
  }
  bool string(std::string& v) { return Put(json(std::move(v))); }
  bool binary(json::binary_t&) { return Fail(Here(), "binary values are not JSON"); }
  bool start_object(size_t) { return Open(json::object()); }
  bool end_object() { return Close(); }
  bool start_array(size_t) { return Open(json::array()); }
  bool end_array() { return Close(); }
  bool key(std::string& k) {
    if (stack_.back()->contains(k))
      return Fail(pointer_.back() + "/" + Escape(k), "the key \"" + k + "\" appears twice in this object (expected once)");
    key_ = k;
    return true;
  }
  bool parse_error(size_t, const std::string& token, const nlohmann::detail::exception& e) {
    if (e.id == 406)  // out_of_range.406: number overflow
      return Fail(Here(), "the number " + token + " overflows a double (expected a magnitude <= 1.8e308)");
    syntax_ = true;
    return Fail("", std::string("invalid JSON: ") + e.what());
  }

  json& root() { return root_; }
  const std::string& error() const { return error_; }
  bool syntax_error() const { return syntax_; }

 private:
  static bool MantissaNonzero(const std::string& text) {
    for (char c : text) {
      if (c == 'e' || c == 'E') break;
      if (c >= '1' && c <= '9') return true;
    }
    return false;
  }
  // The pointer of the value about to be placed.
  std::string Here() const {
    if (stack_.empty()) return "";
    const json& top = *stack_.back();
    return pointer_.back() + "/" + (top.is_array() ? std::to_string(top.size()) : Escape(key_));
  }
  json* Place(json v) {
    if (stack_.empty()) {
      root_ = std::move(v);
      return &root_;
    }
    json& top = *stack_.back();
    if (top.is_array()) {
      top.push_back(std::move(v));
      return &top.back();
    }
    return &(top[key_] = std::move(v));
  }
  bool Put(json v) {
    Place(std::move(v));
    return true;
  }
  bool Open(json container) {
    if (static_cast<int>(stack_.size()) >= kMaxJsonDepth)
      return Fail(Here(), "nested deeper than " + std::to_string(kMaxJsonDepth) + " levels (expected at most " +
                              std::to_string(kMaxJsonDepth) + ")");
    const std::string at = Here();
    stack_.push_back(Place(std::move(container)));
    pointer_.push_back(at);
    return true;
  }
  bool Close() {
    stack_.pop_back();
    pointer_.pop_back();
    return true;
  }
  bool Fail(const std::string& pointer, const std::string& message) {
    if (error_.empty()) error_ = source_ + ": " + (pointer.empty() ? "" : pointer + ": ") + message;
    return false;
  }

  std::string source_;
  json root_;
  std::vector<json*> stack_;
  std::vector<std::string> pointer_;
  std::string key_;
  std::string error_;
  bool syntax_ = false;
};

// The document, or an error (syntax: the text is not JSON at all).
bool ParseStrict(const std::string& text, const std::string& source, json& out, std::string& error, bool& syntax) {
  StrictBuilder builder(source);
  const bool ok = json::sax_parse(text, &builder, json::input_format_t::json, true);
  syntax = builder.syntax_error();
  if (ok && builder.error().empty()) {
    out = std::move(builder.root());
    return true;
  }
  error = builder.error().empty() ? source + ": invalid JSON" : builder.error();
  return false;
}

// Reads the whole file; "" and a message in `error` when it cannot be used.
std::string ReadSmallFile(const std::string& path, std::string& error) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return error = std::string("cannot open: ") + std::strerror(errno), "";
  if (S_ISDIR(st.st_mode)) return error = "is a directory, expected a JSON file", "";
  if (!S_ISREG(st.st_mode)) return error = "is not a regular file, expected a JSON file", "";
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return error = std::string("cannot open: ") + std::strerror(errno), "";
  std::string text;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      error = std::string("cannot read: ") + std::strerror(errno);
      break;
    }
    if (n == 0) break;
    text.append(buf, static_cast<size_t>(n));
    if (text.size() > kMaxJsonFileBytes) {
      error = "larger than " + std::to_string(kMaxJsonFileBytes >> 20) + " MiB (expected a scenario of a few KB)";
      break;
    }
  }
  ::close(fd);
  return error.empty() ? text : "";
}

// Every null in doc (but in the free-form /description and /notes): merge patches take a
// null as "remove the key", which would silently restore the default.
void RejectNulls(const json& v, const std::string& pointer, const std::string& source, std::vector<std::string>& errors) {
  if (pointer == "/description" || pointer == "/notes") return;
  if (v.is_null()) errors.push_back(source + ": " + pointer + ": expected a value, got null (leave the key out to take its default)");
  if (v.is_object())
    for (const auto& [k, child] : v.items()) RejectNulls(child, pointer + "/" + Escape(k), source, errors);
  if (v.is_array())
    for (size_t i = 0; i < v.size(); ++i) RejectNulls(v[i], pointer + "/" + std::to_string(i), source, errors);
}

// The file and its bases; chain: the files that led here (the first asked for the next).
LoadedJson LoadChainFrom(const std::string& path, const std::string& label, std::vector<std::string> chain) {
  json doc = ReadJsonFile(path, label);
  std::vector<std::string> errors;
  if (doc.is_object()) RejectNulls(doc, "", label, errors);
  if (!errors.empty()) throw ScenarioError(errors);
  if (!doc.is_object() || !doc.contains("base")) {
    LoadedJson out{doc, JsonOrigins(chain.empty() ? path : chain.front())};
    out.origins.Record(doc, "", label, fs::path(path).parent_path().string());
    return out;
  }
  if (!doc["base"].is_string())
    throw ScenarioError({label + ": /base: expected a file name (string), got " + doc["base"].dump()});
  const std::string name = doc["base"].get<std::string>();
  const std::string base_path = (fs::path(path).parent_path() / name).lexically_normal().string();
  chain.push_back(path);
  std::error_code ec;
  for (const std::string& earlier : chain)
    if (fs::equivalent(earlier, base_path, ec)) {
      std::string loop;
      for (const auto& c : chain) loop += c + " -> ";
      throw ScenarioError({label + ": /base: \"" + name + "\" is already in the chain (" + loop + base_path + ")"});
    }
  if (static_cast<int>(chain.size()) > kMaxBaseChain)
    throw ScenarioError({label + ": /base: more than " + std::to_string(kMaxBaseChain) + " \"base\" files in a chain"});
  if (!fs::exists(base_path, ec))
    throw ScenarioError({label + ": /base: expected an existing file, got \"" + name + "\" (" + base_path +
                         ": no such file)"});
  std::string base_label = base_path + " (base of ";
  for (auto c = chain.rbegin(); c != chain.rend(); ++c) base_label += (c == chain.rbegin() ? "" : ", base of ") + *c;
  LoadedJson merged = LoadChainFrom(base_path, base_label + ")", chain);
  doc.erase("base");
  merged.doc.merge_patch(doc);
  merged.origins.Record(doc, "", label, fs::path(path).parent_path().string());
  return merged;
}

}  // namespace

JsonOrigins::JsonOrigins(std::string file)
    : file_(std::move(file)), own_{file_, fs::path(file_).parent_path().string()} {}

void JsonOrigins::Record(const json& value, const std::string& pointer, const std::string& source,
                         const std::string& folder) {
  // what lay below pointer is replaced (objects merge: their keys are recorded one by one)
  if (!value.is_object()) {
    for (auto it = sources_.lower_bound(pointer + "/"); it != sources_.end() && it->first.rfind(pointer + "/", 0) == 0;)
      it = sources_.erase(it);
    sources_[pointer] = {source, folder};
    return;
  }
  if (!pointer.empty()) sources_.emplace(pointer, Origin{source, folder});  // (the root is the file's own)
  for (const auto& [k, child] : value.items()) Record(child, pointer + "/" + Escape(k), source, folder);
}

const JsonOrigins::Origin& JsonOrigins::Find(const std::string& pointer) const {
  std::string p = pointer;
  for (;;) {
    if (auto it = sources_.find(p); it != sources_.end()) return it->second;
    if (p.empty()) return own_;
    p = p.substr(0, p.rfind('/'));
  }
}

const std::string& JsonOrigins::Of(const std::string& pointer) const { return Find(pointer).source; }

const std::string& JsonOrigins::FolderOf(const std::string& pointer) const { return Find(pointer).folder; }

json ParseJsonText(const std::string& text, const std::string& source) {
  json out;
  std::string error;
  bool syntax = false;
  if (!ParseStrict(text, source, out, error, syntax)) throw ScenarioError({error});
  return out;
}

json ReadJsonFile(const std::string& path, const std::string& label_in) {
  const std::string label = label_in.empty() ? path : label_in;
  std::string error;
  const std::string text = ReadSmallFile(path, error);
  if (!error.empty()) throw ScenarioError({label + ": " + error});
  return ParseJsonText(text, label);
}

json ParseSetValue(const std::string& text, const std::string& source) {
  json out;
  std::string error;
  bool syntax = false;
  if (ParseStrict(text, source, out, error, syntax)) return out;
  if (syntax) return text;  // a bare word: a string
  throw ScenarioError({error});
}

LoadedJson LoadJsonChain(const std::string& path) { return LoadChainFrom(path, path, {}); }

void ApplyOverrides(LoadedJson& loaded, const std::vector<std::string>& overrides) {
  std::vector<std::string> errors;
  for (const auto& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || o.empty() || o[0] != '/') {
      errors.push_back("--set " + o + ": expected /json/pointer=value");
      continue;
    }
    const std::string pointer = o.substr(0, eq), source = "--set " + o;
    try {
      const json value = ParseSetValue(o.substr(eq + 1), source + ": " + pointer);
      loaded.doc[json::json_pointer(pointer)] = value;
      loaded.origins.Record(value, pointer, source);
    } catch (const ScenarioError& e) {
      errors.push_back(e.what());
    } catch (const json::exception& e) {
      errors.push_back(source + ": " + e.what());
    }
  }
  if (!errors.empty()) throw ScenarioError(errors);
}

}  // namespace softservo::io

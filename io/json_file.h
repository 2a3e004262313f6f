// JSON input read safely: size, nesting, duplicate keys and out-of-range numbers checked
// while parsing (a SAX builder, so a deep file never recurses or grows without bound);
// "base" chains followed with their length limited and cycles refused; and, for every
// part of the resulting document, where it came from (which file in the chain, or which
// --set), so a message about a key names the file that holds its value.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace softservo::io {

inline constexpr size_t kMaxJsonFileBytes = 4u << 20;  // a scenario is a few KB
inline constexpr int kMaxJsonDepth = 64;               // scenarios nest 4 deep
inline constexpr int kMaxBaseChain = 8;                // "base" files followed at most

// JSON pointer -> where the value there came from ("a.json", "b.json (base of a.json)",
// "--set /x=1") and the folder a relative path in it names a file of (the folder of the
// file that holds it; "" for a --set: the working directory, as for any path typed on a
// command line); a pointer's source is that of its longest listed prefix, else the
// document's own file.
class JsonOrigins {
 public:
  explicit JsonOrigins(std::string file = "");
  // value (placed at pointer) came from source, every part of it; a relative path in it
  // is relative to folder ("": the working directory).
  void Record(const nlohmann::json& value, const std::string& pointer, const std::string& source,
              const std::string& folder = "");
  const std::string& Of(const std::string& pointer) const;
  const std::string& FolderOf(const std::string& pointer) const;
  const std::string& file() const { return file_; }

 private:
  struct Origin {
    std::string source, folder;
  };
  const Origin& Find(const std::string& pointer) const;
  std::map<std::string, Origin> sources_;
  std::string file_;
  Origin own_;  // the document's own file
};

// Parses text strictly: at most kMaxJsonDepth levels, no key twice in an object, no
// number that overflows a double (1e400) or underflows it to 0 or a subnormal (1e-400).
// Throws ScenarioError (io/json_reader.h) "source: /pointer: ..." or "source:
// invalid JSON: ... line L, column C ...".
nlohmann::json ParseJsonText(const std::string& text, const std::string& source);

// Reads a regular file of at most kMaxJsonFileBytes and parses it (ParseJsonText).
// `label` names it in messages (default: path). Throws ScenarioError.
nlohmann::json ReadJsonFile(const std::string& path, const std::string& label = "");

// A "--set" value: JSON, or a bare word taken as a string; a number out of a double's
// range is an error (ScenarioError naming `source`), not a string.
nlohmann::json ParseSetValue(const std::string& text, const std::string& source);

// A scenario file with its "base" chain merged (RFC 7386 merge patch, the file over its
// base), and where each value came from.
struct LoadedJson {
  nlohmann::json doc;
  JsonOrigins origins;
};
LoadedJson LoadJsonChain(const std::string& path);

// Applies "--set /json/pointer=value" overrides (value: ParseSetValue) and records them
// as the values' origin. Throws ScenarioError naming the override.
void ApplyOverrides(LoadedJson& loaded, const std::vector<std::string>& overrides);

}  // namespace softservo::io

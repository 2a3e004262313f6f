// io/json_file.h and io/atomic_file.h: the strict reader's limits, the
// origins of values in a base chain, and writes that leave nothing half-written.
#include "io/json_file.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "io/atomic_file.h"
#include "io/json_reader.h"

namespace softservo::io {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

std::string ErrorOf(const std::string& text) {
  try {
    ParseJsonText(text, "f.json");
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "";
}

TEST(JsonFile, RefusesWhatWouldBeSilentOrUnbounded) {
  EXPECT_EQ(ErrorOf(R"({"a": {"b": 1e400}})"),
            "f.json: /a/b: the number 1e400 overflows a double (expected a magnitude <= 1.8e308)");
  EXPECT_THAT(ErrorOf(R"({"a": [0, 1e-400]})"), HasSubstr("f.json: /a/1: the number 1e-400 underflows"));
  EXPECT_THAT(ErrorOf(R"({"a": 1e-310})"), HasSubstr("f.json: /a: the number 1e-310 underflows"));
  EXPECT_THAT(ErrorOf(R"({"a": 1, "b": {"c": 2, "c": 3}})"), HasSubstr("f.json: /b/c: the key \"c\" appears twice"));
  EXPECT_THAT(ErrorOf(std::string(100000, '[') + std::string(100000, ']')), HasSubstr("nested deeper than 64"));
  EXPECT_THAT(ErrorOf(R"({"a": )"), HasSubstr("f.json: invalid JSON: "));
  EXPECT_EQ(ErrorOf(R"({"a": 0, "b": 0.0, "c": -0e5, "d": 2.3e-308, "e": [{"f": null}]})"), "");
  // --set values: a bare word is a string, an overflowing number an error
  EXPECT_EQ(ParseSetValue("fast", "--set /x=fast"), "fast");
  EXPECT_EQ(ParseSetValue("[1, 2]", "--set /x=[1, 2]"), nlohmann::json::array({1, 2}));
  EXPECT_THROW(ParseSetValue("1e400", "--set /x=1e400"), ScenarioError);
}

TEST(JsonFile, ValuesAreTracedToTheFileOrSetThatHoldsThem) {
  const fs::path dir = fs::temp_directory_path() / "json_file_test_chain";
  fs::create_directories(dir);
  std::ofstream(dir / "c.json") << R"({"a": {"x": 1, "y": 2}, "b": 3})";
  std::ofstream(dir / "b.json") << R"({"base": "c.json", "a": {"y": 5}})";
  std::ofstream(dir / "a.json") << R"({"base": "b.json", "b": 4})";
  LoadedJson loaded = LoadJsonChain((dir / "a.json").string());
  ApplyOverrides(loaded, {"/a/x=7"});
  EXPECT_EQ(loaded.doc, nlohmann::json::parse(R"({"a": {"x": 7, "y": 5}, "b": 4})"));
  const std::string a = (dir / "a.json").string(), b = (dir / "b.json").string(), c = (dir / "c.json").string();
  EXPECT_EQ(loaded.origins.Of("/b"), a);
  EXPECT_EQ(loaded.origins.Of("/a/y"), b + " (base of " + a + ")");
  EXPECT_EQ(loaded.origins.Of("/a/x"), "--set /a/x=7");
  EXPECT_EQ(loaded.origins.Of("/nope"), a);
  std::ofstream(dir / "c.json") << R"({"a": {"x": null}})";
  try {
    LoadJsonChain(a);
    ADD_FAILURE() << "a null in a base was accepted";
  } catch (const ScenarioError& e) {
    EXPECT_THAT(e.what(), HasSubstr(c + " (base of " + b + ", base of " + a + "): /a/x: expected a value, got null"));
  }
  fs::remove_all(dir);
}

TEST(AtomicFile, WritesWholeOrNotAtAll) {
  const fs::path dir = fs::temp_directory_path() / "atomic_file_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  WriteFileAtomic((dir / "a.txt").string(), "hello");
  std::ifstream in(dir / "a.txt");
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(in), {}), "hello");
  // a target that cannot be written: IoError naming it, no temporary file left
  try {
    WriteFileAtomic((dir / "missing" / "b.txt").string(), "x");
    ADD_FAILURE() << "no error";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr((dir / "missing" / "b.txt").string() + ": cannot create a temporary file"));
  }
  int files = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(dir)) ++files;
  EXPECT_EQ(files, 1);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace softservo::io

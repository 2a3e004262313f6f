// The output folder of one result (softservo run, rig, replay): refused when it already
// holds a finished result (its summary.json) unless overwriting; made; checked writable;
// with --overwrite the old result's files removed, summary.json first (a folder without
// one is not a finished result, whatever else it holds), before anything new is written.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace softservo::io {

struct OutputFolder {
  std::string command;                    // "softservo run": the messages' prefix
  std::string what = "run";               // "already holds a <what>"
  std::string refusal_hint = "use --overwrite";  // after the refusal
  std::vector<std::string> result_files;  // removed by --overwrite (summary.json is always first)
};

// 0, or the exit code with its message printed: 2 (a result is there), 3 (I/O).
int PrepareOutputFolder(const OutputFolder& spec, const std::filesystem::path& out, bool overwrite);

}  // namespace softservo::io

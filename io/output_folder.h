// The output folder of one result (softservo run, rig, replay): refused when it already
// holds a finished result (its summary.json) unless overwriting; made; checked writable;
// with --overwrite the old result's files removed, summary.json first (a folder without
// one is not a finished result, whatever else it holds), before anything new is written.
// The folder is locked (flock on the folder itself, no file added) for the rest of the
// process: a second command writing the same folder at once is refused (exit 3).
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

// 0, or the exit code with its message printed: 2 (a result is there), 3 (I/O, or the
// folder locked by another command).
int PrepareOutputFolder(const OutputFolder& spec, const std::filesystem::path& out, bool overwrite);

// Takes the folder's lock (it exists) for the rest of the process: 0, or 3 with the
// message printed (another process holds it, or the folder cannot be opened).
int LockOutputFolder(const std::string& command, const std::filesystem::path& out);

}  // namespace softservo::io

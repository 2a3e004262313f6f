// Files written whole or not at all: the text goes to a temporary file beside the target
// (".<name>.tmp<pid>-<n><ext>"), is written, flushed to the disk (fsync) and closed, each
// step checked, then renamed over the target; on any failure the temporary file is
// removed and IoError names the target and the cause ("No space left on device", "File
// too large", "Permission denied"). Temporary files in progress are registered, so a
// process that must end at once (tools/signals.h) can remove them first.
#pragma once

#include <stdexcept>
#include <string>

namespace softservo::io {

// A failure to read or write a file (exit code 3 in the commands), naming the file.
class IoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Writes `text` to `path` through a temporary file and a rename. Throws IoError.
void WriteFileAtomic(const std::string& path, const std::string& text);

// The temporary name for `target` (same folder, hidden, the extension kept last: some
// writers, e.g. Gmsh's, choose the format from it), unique in this process.
std::string TemporaryPathFor(const std::string& target);

// Registers a temporary file while it is being written (and removes it, if it is still
// there, when the guard ends). Cheap; thread-safe.
class TemporaryFile {
 public:
  explicit TemporaryFile(std::string path);
  ~TemporaryFile();
  TemporaryFile(const TemporaryFile&) = delete;
  TemporaryFile& operator=(const TemporaryFile&) = delete;
  const std::string& path() const { return path_; }
  // The file was renamed into place: nothing to remove.
  void Release();

 private:
  std::string path_;
  bool released_ = false;
};

// Removes every registered temporary file (for a process about to _exit).
void RemoveTemporaryFiles();

// "<path>: <what>: <strerror(errno)>" as an IoError.
IoError IoErrorFromErrno(const std::string& path, const std::string& what, int error);

}  // namespace softservo::io

#include "io/output_folder.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <system_error>

namespace softservo::io {

namespace fs = std::filesystem;

namespace {

int ClearOldResult(const OutputFolder& spec, const fs::path& out) {
  std::vector<std::string> names{"summary.json"};
  for (const std::string& n : spec.result_files)
    if (n != "summary.json") names.push_back(n);
  for (const std::string& name : names) {
    std::error_code ec;
    fs::remove(out / name, ec);
    if (ec) {
      std::cerr << spec.command << ": --overwrite: cannot remove " << (out / name).string() << ": " << ec.message()
                << "\n";
      return 3;
    }
  }
  return 0;
}

}  // namespace

int LockOutputFolder(const std::string& command, const fs::path& out) {
  const int fd = ::open(out.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    std::cerr << command << ": cannot open " << out.string() << ": " << std::strerror(errno) << "\n";
    return 3;
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd);
    if (err == EWOULDBLOCK)
      std::cerr << command << ": " << out.string() << " is being written by another softservo command (its lock "
                << "is held); nothing written\n";
    else
      std::cerr << command << ": cannot lock " << out.string() << ": " << std::strerror(err) << "\n";
    return 3;
  }
  return 0;  // (the descriptor stays open: the lock is the process's until it ends)
}

int PrepareOutputFolder(const OutputFolder& spec, const fs::path& out, bool overwrite) {
  auto finished = [&] {
    if (!fs::exists(out / "summary.json") || overwrite) return false;
    std::cerr << spec.command << ": " << out.string() << " already holds a " << spec.what << " (summary.json); "
              << spec.refusal_hint << "\n";
    return true;
  };
  if (finished()) return 2;
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::cerr << spec.command << ": cannot create " << out.string() << ": " << ec.message() << "\n";
    return 3;
  }
  if (const int code = LockOutputFolder(spec.command, out); code != 0) return code;
  if (finished()) return 2;  // (finished by another command while this one waited for the folder)
  if (::access(out.c_str(), W_OK | X_OK) != 0) {
    std::cerr << spec.command << ": cannot write into " << out.string() << ": " << std::strerror(errno)
              << "; nothing written\n";
    return 3;
  }
  return overwrite ? ClearOldResult(spec, out) : 0;
}

}  // namespace softservo::io

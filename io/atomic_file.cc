#include "io/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <set>

namespace softservo::io {
namespace {

std::mutex& RegistryMutex() {
  static std::mutex m;
  return m;
}
std::set<std::string>& Registry() {
  static std::set<std::string> files;
  return files;
}

// Writes all of text to fd; 0 or the errno of the failure.
int WriteAll(int fd, const std::string& text) {
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return errno;
    if (n == 0) return EIO;
    done += static_cast<size_t>(n);
  }
  return 0;
}

}  // namespace

IoError IoErrorFromErrno(const std::string& path, const std::string& what, int error) {
  return IoError(path + ": " + what + ": " + std::strerror(error));
}

std::string TemporaryPathFor(const std::string& target) {
  static std::atomic<int> counter{0};
  const std::filesystem::path t(target);
  const std::string name = "." + t.stem().string() + ".tmp" + std::to_string(::getpid()) + "-" +
                           std::to_string(counter++) + t.extension().string();
  return (t.parent_path() / name).string();
}

TemporaryFile::TemporaryFile(std::string path) : path_(std::move(path)) {
  std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry().insert(path_);
}

TemporaryFile::~TemporaryFile() {
  if (!released_) ::unlink(path_.c_str());
  std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry().erase(path_);
}

void TemporaryFile::Release() { released_ = true; }

void RemoveTemporaryFiles() {
  // (called where the process ends at once: no lock may be waited for)
  std::unique_lock<std::mutex> lock(RegistryMutex(), std::try_to_lock);
  for (const std::string& p : Registry()) ::unlink(p.c_str());
}

void WriteFileAtomic(const std::string& path, const std::string& text) {
  TemporaryFile temp(TemporaryPathFor(path));
  const int fd = ::open(temp.path().c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw IoErrorFromErrno(path, "cannot create a temporary file beside it", errno);
  int error = WriteAll(fd, text);
  if (error == 0 && ::fsync(fd) != 0 && errno != EINVAL && errno != EROFS) error = errno;
  if (::close(fd) != 0 && error == 0) error = errno;
  if (error != 0) throw IoErrorFromErrno(path, "cannot write", error);
  if (::rename(temp.path().c_str(), path.c_str()) != 0) throw IoErrorFromErrno(path, "cannot rename into place", errno);
  temp.Release();
}

}  // namespace softservo::io

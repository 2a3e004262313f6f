#include "rig/lab_log.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <stdexcept>

namespace softservo::rig {

std::string JsonQuoted(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

JsonLine::JsonLine(const char* event) : text_("{\"event\": ") { text_ += JsonQuoted(event); }

void JsonLine::Key(const char* key) {
  text_ += ", ";
  text_ += JsonQuoted(key);
  text_ += ": ";
}

namespace {
// 17 significant digits (round-trips a double), null when not finite
void AppendNumber(std::string& out, double v) {
  if (!std::isfinite(v)) {
    out += "null";
    return;
  }
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  out += buf;
}
}  // namespace

JsonLine& JsonLine::Number(const char* key, double value) {
  Key(key);
  AppendNumber(text_, value);
  return *this;
}

JsonLine& JsonLine::Integer(const char* key, long long value) {
  Key(key);
  text_ += std::to_string(value);
  return *this;
}

JsonLine& JsonLine::Bool(const char* key, bool value) {
  Key(key);
  text_ += value ? "true" : "false";
  return *this;
}

JsonLine& JsonLine::Text(const char* key, const std::string& value) {
  Key(key);
  text_ += JsonQuoted(value);
  return *this;
}

JsonLine& JsonLine::Numbers(const char* key, const double* values, int count, double scale) {
  Key(key);
  text_ += "[";
  for (int i = 0; i < count; ++i) {
    if (i) text_ += ", ";
    AppendNumber(text_, scale * values[i]);
  }
  text_ += "]";
  return *this;
}

JsonLine& JsonLine::Null(const char* key) {
  Key(key);
  text_ += "null";
  return *this;
}

double WallClockS() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string UtcText(double wall_s) {
  const double whole = std::floor(wall_s);
  const std::time_t seconds = static_cast<std::time_t>(whole);
  std::tm utc{};
  gmtime_r(&seconds, &utc);
  char date[32];
  std::strftime(date, sizeof date, "%Y-%m-%dT%H:%M:%S", &utc);
  char out[48];
  std::snprintf(out, sizeof out, "%s.%06dZ", date, static_cast<int>(std::lround(1e6 * (wall_s - whole)) % 1000000));
  return out;
}

LabLog::LabLog(const std::string& path) : path_(path) {
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error("lab log " + path + ": cannot create it (" + std::strerror(errno) + ")");
}

LabLog::~LabLog() {
  if (fd_ >= 0) {
    ::fdatasync(fd_);
    ::close(fd_);
  }
}

void LabLog::Write(const std::string& line) noexcept {
  try {
    std::lock_guard<std::mutex> lock(mutex_);
    // one write(2) for the whole line; a short write (disk full) is finished or counted
    size_t done = 0;
    while (done < line.size()) {
      const ssize_t n = ::write(fd_, line.data() + done, line.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      done += static_cast<size_t>(n);
    }
    if (done == line.size()) ++lines_;
    else ++failed_;
  } catch (...) {  // (a lock that cannot be taken: the line is lost, the run goes on)
  }
}

void LabLog::WriteSynced(const std::string& line) noexcept {
  Write(line);
  ::fdatasync(fd_);
}

long long LabLog::lines() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return lines_;
}

long long LabLog::failed_writes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return failed_;
}

}  // namespace softservo::rig

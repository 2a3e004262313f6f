// The rig's lab log (`rig --out DIR` writes DIR/lab_log.jsonl): one JSON object per line,
// opened before the loop and written line by line as the run goes, so that a run that
// dies (SIGKILL, the OOM killer, a crash in a driver) leaves every line written before
// it — unlike timeseries.csv and summary.json, written once the loop has ended.
//
// Lines, by their "event" (docs/outputs.md#lab-log):
//   "start"  wall time (seconds since the Unix epoch and UTC), the parts, the frame
//            period, the start tip, the force sensor's bias (the start tare) and units;
//   "frame"  one per loop frame: wall time, the loop's t, the camera frame's stamp, the
//            joints [rad], the tip's pose (position [mm], rotation), the 6-axis
//            force/torque as read (biased), the error and the command;
//   "stop"   every stop of the arm the safety layer latched, at once, from the thread
//            that stopped it (the force monitor, the watchdog, a signal's hook, the
//            loop): wall time, kind and cause;
//   "end"    the run's status and reason (missing when the process died).
//
// Durability: each line is handed to the kernel by one write(2) on an O_APPEND file
// descriptor (no user-space buffer: nothing waits in the process to be flushed), so a
// line is whole in the file unless the process dies inside that one call (a reader
// drops a last line without its newline), and the kernel's page cache outlives the
// process. fdatasync(2) runs at each stop and at the end only: it
// protects against a power cut or a kernel crash, costs milliseconds on a journalled
// disk (a frame is 33 ms), and a power cut takes the arm's power too. Thread-safe.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace softservo::rig {

// One line's fields in order, written as JSON (non-finite numbers as null).
class JsonLine {
 public:
  explicit JsonLine(const char* event);
  JsonLine& Number(const char* key, double value);
  JsonLine& Integer(const char* key, long long value);
  JsonLine& Bool(const char* key, bool value);
  JsonLine& Text(const char* key, const std::string& value);
  JsonLine& Numbers(const char* key, const double* values, int count, double scale = 1.0);
  JsonLine& Vector(const char* key, const Eigen::Vector3d& v, double scale = 1.0) {
    return Numbers(key, v.data(), 3, scale);
  }
  JsonLine& Null(const char* key);
  // the line, "{...}\n"
  std::string Finish() const { return text_ + "}\n"; }

 private:
  void Key(const char* key);
  std::string text_;
};

// A string as a JSON string literal (quotes, backslashes, control characters escaped).
std::string JsonQuoted(const std::string& text);

// [s] wall-clock time since the Unix epoch (system_clock), and the same as UTC text
// "2026-12-25T02:33:00.123456Z".
double WallClockS();
std::string UtcText(double wall_s);

class LabLog {
 public:
  // Creates (or truncates) `path`; throws std::runtime_error naming it and errno's text.
  explicit LabLog(const std::string& path);
  ~LabLog();
  LabLog(const LabLog&) = delete;
  LabLog& operator=(const LabLog&) = delete;

  // One line (JsonLine::Finish()), written by one write(2). Never throws: a failed write
  // (disk full) is counted and the run goes on (the log must never stop the loop, and
  // a stopped arm is stopped whether it was logged or not).
  void Write(const std::string& line) noexcept;
  // Write, then fdatasync (a stop, the end).
  void WriteSynced(const std::string& line) noexcept;

  const std::string& path() const { return path_; }
  long long lines() const;         // lines written whole
  long long failed_writes() const;  // lines lost to a failed write

 private:
  std::string path_;
  int fd_ = -1;
  mutable std::mutex mutex_;
  long long lines_ = 0, failed_ = 0;
};

}  // namespace softservo::rig

#include "tools/sweep/runner.h"

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>

#include "io/csv.h"
#include "io/run_output.h"
#include "tools/signals.h"
#include "tools/version.h"


namespace softservo {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

constexpr const char* kWrittenBy = "softservo sweep";

// Signals a process gets from outside to end it (a user, the sweep, Slurm, the OOM
// killer): "killed"; any other signal: "crashed".
bool IsKillSignal(int sig) {
  return sig == SIGKILL || sig == SIGTERM || sig == SIGINT || sig == SIGHUP || sig == SIGQUIT || sig == SIGXCPU;
}

bool ReadJson(const fs::path& path, json& out) {
  std::ifstream in(path);
  if (!in) return false;
  try {
    out = json::parse(in);
    return out.is_object();
  } catch (const json::exception&) {
    return false;
  }
}

std::string CsvValue(const json& summary, const char* key) {
  if (!summary.is_object() || !summary.contains(key) || summary[key].is_null()) return "";
  const json& v = summary[key];
  return v.is_string() ? v.get<std::string>() : v.dump();
}

std::string Duration(double s) {
  char buf[32];
  if (s < 60) std::snprintf(buf, sizeof buf, "%.0fs", s);
  else if (s < 3600) std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  else std::snprintf(buf, sizeof buf, "%dh%02dm", static_cast<int>(s) / 3600, (static_cast<int>(s) / 60) % 60);
  return buf;
}


}  // namespace

std::string SignalName(int sig) {
  const char* abbrev = sigabbrev_np(sig);
  return (abbrev ? std::string("SIG") + abbrev : "signal") + " (" + std::to_string(sig) + ")";
}

std::string Plural(size_t n, const std::string& word) {
  return std::to_string(n) + " " + word + (n == 1 ? "" : "s");
}

double NowSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string SweepVersion() { return SoftservoVersion(); }

std::string SelfExecutable() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot find this executable (/proc/self/exe): " + ec.message());
  return exe.string();
}

bool RunRecord::Complete() const { return has_exit && exit_code == 0 && has_summary && !by_sweep; }

std::string RunRecord::Status() const {
  if (!has_summary) return "pending";
  if (!by_sweep && has_exit && signal != 0) return IsKillSignal(signal) ? "killed" : "crashed";
  if (!by_sweep && has_exit && exit_code > 128 && exit_code < 128 + 32 && IsKillSignal(exit_code - 128))
    return "killed";  // the run caught a stop signal (tools/signals.h)
  return summary.value("status", "unknown");
}

std::string RunRecord::ExitText() const {
  if (!has_exit) return "";
  if (signal != 0) return SignalName(signal);
  // a run that caught SIGINT / SIGTERM, wrote its summary and exited 128 + the signal
  if (exit_code == 128 + SIGINT || exit_code == 128 + SIGTERM)
    return std::to_string(exit_code) + (exit_code == 128 + SIGINT ? " (SIGINT)" : " (SIGTERM)");
  return std::to_string(exit_code);
}

std::string RunDir(const std::string& out, const SweepRun& run) { return (fs::path(out) / "runs" / run.run_id).string(); }

RunRecord ReadRunFolder(const std::string& run_dir, const SweepRun& run) {
  RunRecord r;
  json summary, exit;
  if (ReadJson(fs::path(run_dir) / "summary.json", summary) && summary.value("config_sha256", "") == run.config_sha256) {
    r.has_summary = true;
    r.summary = summary;
    r.by_sweep = summary.value("written_by", "") == kWrittenBy;
  }
  if (ReadJson(fs::path(run_dir) / "exit.json", exit)) {
    r.has_exit = true;
    r.exit_code = exit.contains("exit_code") && exit["exit_code"].is_number_integer() ? exit["exit_code"].get<int>() : -1;
    r.signal = exit.contains("signal") && exit["signal"].is_number_integer() ? exit["signal"].get<int>() : 0;
  }
  return r;
}

std::vector<std::string> RunArguments(const RunContext& ctx, const SweepRun& run) {
  std::vector<std::string> argv = {ctx.exe, "run", ctx.base, "--out", RunDir(ctx.out, run), "--overwrite"};
  if (!ctx.cache.empty()) {
    argv.push_back("--cache");
    argv.push_back(ctx.cache);
  }
  if (ctx.threads > 0) {
    argv.push_back("--threads");
    argv.push_back(std::to_string(ctx.threads));
  }
  if (ctx.plan) argv.push_back("--plan");
  for (const std::string& a : SetArguments(run)) argv.push_back(a);
  return argv;
}

std::string ShellQuote(const std::string& word) {
  const bool plain = !word.empty() && word.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                                              "0123456789_-./=+:,@%") == std::string::npos;
  if (plain) return word;
  std::string out = "'";
  for (char c : word) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

std::string CommandLine(const std::vector<std::string>& argv) {
  std::string line;
  for (const auto& a : argv) {
    if (!line.empty()) line += ' ';
    line += ShellQuote(a);
  }
  return line;
}

void WriteSweepLayout(const std::string& out, const Sweep& sweep) {
  fs::create_directories(fs::path(out) / "runs");
  io::WriteFileAtomic((fs::path(out) / "sweep.json").string(), SweepJson(sweep).dump(2) + "\n");
  for (const SweepRun& run : sweep.runs) {
    const fs::path dir = RunDir(out, run);
    fs::create_directories(dir);
    io::WriteFileAtomic((dir / "run.json").string(), RunJson(run).dump(2) + "\n");
  }
}

pid_t LaunchRun(const RunContext& ctx, const SweepRun& run) {
  const fs::path dir = RunDir(ctx.out, run);
  std::error_code ec;
  fs::create_directories(dir, ec);
  fs::remove(dir / "summary.json", ec);
  fs::remove(dir / "exit.json", ec);
  // everything the child needs, prepared before fork
  const std::vector<std::string> args = RunArguments(ctx, run);
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const std::string log = (dir / "log.txt").string();
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error(std::string("cannot start a run (fork): ") + std::strerror(errno));
  if (pid == 0) {
    signals::PrepareChildProcess();
    setpgid(0, 0);
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) _exit(127);  // the sweep died in between
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int null = open("/dev/null", O_RDONLY);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
      close(fd);
    }
    if (null >= 0) {
      dup2(null, STDIN_FILENO);
      close(null);
    }
    execv(argv[0], argv.data());
    const char msg[] = "softservo sweep: cannot execute the softservo executable\n";
    ssize_t ignored = write(STDERR_FILENO, msg, sizeof msg - 1);
    (void)ignored;
    _exit(127);
  }
  setpgid(pid, pid);  // (also in the child: whichever runs first)
  return pid;
}

void WriteSweepSummary(const RunContext& ctx, const SweepRun& run, const std::string& status,
                       const std::string& reason, int exit_code, int signal) {
  ojson s;
  s["status"] = status;
  s["reason"] = reason;
  s["written_by"] = kWrittenBy;
  s["run_id"] = run.run_id;
  s["exit_code"] = exit_code >= 0 ? ojson(exit_code) : ojson(nullptr);
  s["signal"] = signal != 0 ? ojson(signal) : ojson(nullptr);
  s["final_error_mm"] = nullptr;
  s["time_to_1mm_s"] = nullptr;
  s["max_force_n"] = nullptr;
  s["frames"] = nullptr;
  s["seed"] = run.seed;
  s["config_sha256"] = run.config_sha256;
  s["version"] = SweepVersion();
  io::WriteFileAtomic((fs::path(RunDir(ctx.out, run)) / "summary.json").string(), s.dump(2) + "\n");
}

void RecordExit(const RunContext& ctx, const SweepRun& run, int wait_status) {
  const fs::path dir = RunDir(ctx.out, run);
  const int code = WIFEXITED(wait_status) ? WEXITSTATUS(wait_status) : -1;
  const int sig = WIFSIGNALED(wait_status) ? WTERMSIG(wait_status) : 0;
  json summary;
  if (!ReadJson(dir / "summary.json", summary)) {
    const std::string how = sig ? "was ended by signal " + SignalName(sig) : "exited with code " + std::to_string(code);
    WriteSweepSummary(ctx, run, sig && IsKillSignal(sig) ? "killed" : "crashed",
                      "softservo run " + how + " without writing summary.json; its output is in log.txt", code, sig);
  }
  ojson e;
  e["run_id"] = run.run_id;
  e["exit_code"] = code >= 0 ? ojson(code) : ojson(nullptr);
  e["signal"] = sig ? ojson(sig) : ojson(nullptr);
  e["signal_name"] = sig ? ojson(SignalName(sig)) : ojson(nullptr);
  e["written_by"] = kWrittenBy;
  io::WriteFileAtomic((dir / "exit.json").string(), e.dump(2) + "\n");
}

void WriteRunsCsv(const std::string& out, const Sweep& sweep) {
  std::string csv = "run_id";
  for (const auto& name : sweep.label_names) csv.append(",").append(io::CsvField(name));
  csv += ",seed,status,final_error_mm,time_to_1mm_s,max_force_n,frames,wall_s,config_sha256,exit\n";
  for (const SweepRun& run : sweep.runs) {
    const RunRecord r = ReadRunFolder(RunDir(out, run), run);
    csv += io::CsvField(run.run_id);
    for (const auto& name : sweep.label_names) csv.append(",").append(io::CsvField(Label(run, name)));
    csv.append(",").append(std::to_string(run.seed)).append(",").append(io::CsvField(r.Status()));
    for (const char* key : {"final_error_mm", "time_to_1mm_s", "max_force_n", "frames", "wall_s"})
      csv.append(",").append(r.has_summary ? CsvValue(r.summary, key) : std::string());
    csv.append(",").append(run.config_sha256).append(",").append(io::CsvField(r.ExitText())).append("\n");
  }
  io::WriteFileAtomic((fs::path(out) / "runs.csv").string(), csv);
}

StopSignals::StopSignals() {
  signals::StartStopWatcher();
  signals::ClearStopAction();  // polled: the sweep stops its children, then ends
}
// A signal that came during the runs is the caller's to report (caught(), then the sweep's
// summary and exit 128 + the signal); without one, a later signal ends the process.
StopSignals::~StopSignals() {
  if (signals::StopSignal() == 0) signals::SetStopAction([](int) {});
}
int StopSignals::caught() const { return signals::StopSignal(); }

Progress::Progress(int total, int already_complete, bool tty)
    : total_(total), complete_(already_complete), tty_(tty), start_(NowSeconds()) {}

void Progress::SetRunning(int running) { running_ = running; }

void Progress::Recount(int complete) {
  complete_ = complete;
  failed_ = 0;
}

void Progress::Finished(const SweepRun& run, const RunRecord& record, double seconds) {
  ++finished_now_;
  if (record.Complete()) ++complete_;
  else ++failed_;
  if (!tty_) {
    char head[32];
    std::snprintf(head, sizeof head, "[%d/%d] ", complete_ + failed_, total_);
    std::string line = std::string(head) + run.run_id + ": " + record.Status();
    if (record.has_summary && record.summary.contains("final_error_mm") && record.summary["final_error_mm"].is_number()) {
      char buf[64];
      std::snprintf(buf, sizeof buf, ", final |e| %.2f mm", record.summary["final_error_mm"].get<double>());
      line += buf;
    }
    if (!record.Complete() && record.has_exit) line += " (exit " + record.ExitText() + ")";
    if (seconds >= 0) line += ", " + Duration(seconds);
    std::cerr << line << "\n";
  } else {
    Draw();
  }
}

void Progress::Tick() {
  if (tty_ && NowSeconds() - last_draw_ > 0.2) Draw();
}

void Progress::Draw() {
  last_draw_ = NowSeconds();
  const int width = 30, done = complete_ + failed_;
  const int filled = total_ > 0 ? width * done / total_ : width;
  std::string bar = "[";
  bar.append(filled, '#').append(width - filled, '-').append("]");
  const double elapsed = NowSeconds() - start_;
  const int remaining = total_ - done;
  std::string eta = "ETA --";
  if (finished_now_ > 0 && remaining > 0) eta = "ETA " + Duration(elapsed / finished_now_ * remaining);
  else if (remaining == 0) eta = "elapsed " + Duration(elapsed);
  char line[200];
  std::snprintf(line, sizeof line, "\r%s %d/%d done, %d failed, %d running, %s\033[K", bar.c_str(), complete_, total_,
                failed_, running_, eta.c_str());
  std::cerr << line << std::flush;
}

void Progress::Close() {
  if (tty_) {
    Draw();
    std::cerr << "\n";
  }
}

int RunLocal(const RunContext& ctx, const Sweep& sweep, const std::vector<int>& todo, int jobs, Progress& progress) {
  StopSignals stop;
  struct Child {
    int run;       // index into sweep.runs
    double start;  // [s] steady clock
  };
  std::map<pid_t, Child> running;
  size_t next = 0;
  auto finish = [&](pid_t pid, int status) {
    const auto it = running.find(pid);
    if (it == running.end()) return;
    const SweepRun& run = sweep.runs[it->second.run];
    RecordExit(ctx, run, status);
    const double seconds = NowSeconds() - it->second.start;
    running.erase(it);
    progress.SetRunning(static_cast<int>(running.size()));
    progress.Finished(run, ReadRunFolder(RunDir(ctx.out, run), run), seconds);
    WriteRunsCsv(ctx.out, sweep);
  };
  while (true) {
    while (!stop.caught() && static_cast<int>(running.size()) < jobs && next < todo.size()) {
      const int index = todo[next++];
      const pid_t pid = LaunchRun(ctx, sweep.runs[index]);
      running[pid] = {index, NowSeconds()};
      progress.SetRunning(static_cast<int>(running.size()));
    }
    if (running.empty()) break;
    int status = 0;
    const pid_t pid = waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      finish(pid, status);
      continue;
    }
    if (stop.caught()) break;
    progress.Tick();
    usleep(50000);
  }
  if (!running.empty()) {
    // stopped: terminate the children, then record them as killed
    for (const auto& [pid, child] : running) {
      kill(-pid, SIGTERM);
      kill(pid, SIGTERM);
    }
    const double deadline = NowSeconds() + 5.0;
    while (!running.empty() && NowSeconds() < deadline) {
      int status = 0;
      const pid_t pid = waitpid(-1, &status, WNOHANG);
      if (pid > 0) finish(pid, status);
      else usleep(20000);
    }
    for (const auto& [pid, child] : running) {
      kill(-pid, SIGKILL);
      kill(pid, SIGKILL);
    }
    while (!running.empty()) {
      int status = 0;
      const pid_t pid = waitpid(-1, &status, 0);
      if (pid > 0) finish(pid, status);
      else if (errno == ECHILD) break;
    }
  }
  WriteRunsCsv(ctx.out, sweep);
  return stop.caught();
}

}  // namespace softservo

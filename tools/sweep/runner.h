// Running a sweep's runs as processes and recording what became of each: the sweep
// folder's layout (docs/sweep.md), the exit records, runs.csv, the progress display and
// the local backend (N `softservo run` processes at a time).
#pragma once

#include <sys/types.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tools/sweep/spec.h"

namespace softservo {

// What a run folder holds, read back for runs.csv and --resume.
struct RunRecord {
  bool has_summary = false;  // summary.json present and for this run's configuration (same config_sha256)
  nlohmann::json summary;    // its content, when has_summary
  bool by_sweep = false;     // that summary was written by the sweep (the run left none: crashed / killed)
  bool has_exit = false;     // exit.json present: the process ended and its end was recorded
  int exit_code = -1;        // its exit code; -1 when it was ended by a signal
  int signal = 0;            // the signal that ended it; 0 when it exited

  // exited 0 and left its own summary for this configuration: --resume skips it
  bool Complete() const;
  // "pending" (nothing recorded), the summary's status, or "crashed" / "killed"
  std::string Status() const;
  // "0", "3", "SIGABRT (6)", or "" when nothing was recorded
  std::string ExitText() const;
};

// Where things are: DIR/runs/<run_id>.
std::string RunDir(const std::string& out, const SweepRun& run);
RunRecord ReadRunFolder(const std::string& run_dir, const SweepRun& run);

// What is needed to start a run.
struct RunContext {
  std::string exe;    // the softservo executable, absolute (this one: /proc/self/exe)
  std::string out;    // the sweep folder DIR, absolute
  std::string base;   // the base scenario, absolute
  std::string cache;  // mesh cache passed to the runs with --cache; "" = their default
  int threads = 0;    // --threads of each run; 0 = not passed (the run's default)
  bool plan = false;  // --plan to each run (the sweep file's /plan)
};

// The argument vector of `softservo run` for a run (argv[0] = ctx.exe).
std::vector<std::string> RunArguments(const RunContext& ctx, const SweepRun& run);
// The same, as one shell-quoted line.
std::string ShellQuote(const std::string& word);
std::string CommandLine(const std::vector<std::string>& argv);

// Writes DIR/sweep.json and every DIR/runs/<run_id>/run.json (creating the folders).
void WriteSweepLayout(const std::string& out, const Sweep& sweep);

// Removes a run's previous outcome (summary.json, exit.json) and starts its
// `softservo run` in a process group of its own (a Ctrl-C on the terminal reaches the
// sweep only), stdout and stderr to DIR/runs/<run_id>/log.txt, killed (SIGKILL) if the
// caller dies. Returns the pid; throws std::runtime_error.
pid_t LaunchRun(const RunContext& ctx, const SweepRun& run);

// Records how the process ended (a waitpid status) in exit.json, after writing a
// summary.json marked "written_by": "softservo sweep" (status "crashed" or "killed")
// when the run left none.
void RecordExit(const RunContext& ctx, const SweepRun& run, int wait_status);

// A summary.json for a run that left none, written by the sweep.
void WriteSweepSummary(const RunContext& ctx, const SweepRun& run, const std::string& status,
                       const std::string& reason, int exit_code, int signal);

// DIR/runs.csv from the run folders, one row per run in run order; written atomically.
void WriteRunsCsv(const std::string& out, const Sweep& sweep);

// A stop signal (tools/signals.h: SIGINT, SIGTERM, SIGHUP, SIGQUIT) recorded while alive,
// for the sweep to poll (it never blocks longer than a poll's period); afterwards a stop
// signal ends the process again.
class StopSignals {
 public:
  StopSignals();
  ~StopSignals();
  int caught() const;  // the signal caught, 0 if none
};

// Runs done / failed / running and an ETA: a bar redrawn in place on a terminal, a
// plain line per finished run otherwise (stderr).
class Progress {
 public:
  Progress(int total, int already_complete, bool tty);
  void SetRunning(int running);
  void Finished(const SweepRun& run, const RunRecord& record, double seconds);  // seconds < 0: unknown
  void Tick();   // redraws the bar (at most every 0.2 s)
  void Close();  // ends the bar's line
  // counts afresh: `complete` runs complete, none failed (runs re-submitted after a wait)
  void Recount(int complete);
  int finished_now() const { return finished_now_; }

 private:
  void Draw();
  int total_, complete_, failed_ = 0, running_ = 0, finished_now_ = 0;
  bool tty_;
  double start_, last_draw_ = 0;
};

// The local backend: runs `todo` (run indices) `jobs` at a time. On SIGINT/SIGTERM it
// stops launching, terminates the running children (SIGTERM, SIGKILL after 5 s) and
// records them as killed. Returns the signal caught, 0 if none. runs.csv is rewritten
// after every finished run.
int RunLocal(const RunContext& ctx, const Sweep& sweep, const std::vector<int>& todo, int jobs, Progress& progress);

// This executable, absolute (readlink /proc/self/exe).
std::string SelfExecutable();

// "SIGABRT (6)"
std::string SignalName(int sig);

// "1 run", "8 runs"
std::string Plural(size_t n, const std::string& word);

// Wall-clock seconds (steady clock).
double NowSeconds();

// The version string written into sweep-written summaries.
std::string SweepVersion();

}  // namespace softservo

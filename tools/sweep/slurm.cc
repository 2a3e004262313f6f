#include "tools/sweep/slurm.h"

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

#include "io/run_output.h"
#include "tools/signals.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct Captured {
  int code = -1;  // exit code; -1: could not run, or ended by a signal
  std::string out, err;
};

// Runs a command (no shell) and collects its stdout and stderr.
Captured Capture(const std::vector<std::string>& args) {
  Captured c;
  int out_pipe[2], err_pipe[2];
  if (pipe(out_pipe) != 0) return c;
  if (pipe(err_pipe) != 0) {
    close(out_pipe[0]);
    close(out_pipe[1]);
    return c;
  }
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    signals::PrepareChildProcess();
    dup2(out_pipe[1], STDOUT_FILENO);
    dup2(err_pipe[1], STDERR_FILENO);
    close(out_pipe[0]);
    close(out_pipe[1]);
    close(err_pipe[0]);
    close(err_pipe[1]);
    execvp(argv[0], argv.data());
    const std::string msg = std::string("cannot execute ") + argv[0] + ": " + std::strerror(errno) + "\n";
    ssize_t ignored = write(STDERR_FILENO, msg.data(), msg.size());
    (void)ignored;
    _exit(127);
  }
  close(out_pipe[1]);
  close(err_pipe[1]);
  if (pid < 0) {
    close(out_pipe[0]);
    close(err_pipe[0]);
    return c;
  }
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  std::string* sinks[2] = {&c.out, &c.err};
  int open_fds = 2;
  while (open_fds > 0) {
    if (poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      break;
    }
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || !(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      char buf[4096];
      const ssize_t n = read(fds[i].fd, buf, sizeof buf);
      if (n > 0) {
        sinks[i]->append(buf, static_cast<size_t>(n));
      } else if (n == 0 || errno != EINTR) {
        close(fds[i].fd);
        fds[i].fd = -1;
        --open_fds;
      }
    }
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  c.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return c;
}

std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ' || s.back() == '\r')) s.pop_back();
  return s;
}

std::string JobName(const std::string& name) {
  std::string out = "softservo-";
  for (char c : name) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '-';
  return out;
}

// squeue's view of a job: still queued/running, and how many of its tasks run.
struct JobState {
  bool ok = false;      // squeue answered
  bool active = false;  // the job (or any of its array tasks) is still in the queue
  int running = 0;      // tasks in state R
  std::string error;
};

JobState QueryJob(const std::string& job_id) {
  JobState s;
  const Captured c = Capture({"squeue", "-h", "-j", job_id, "-o", "%t"});
  if (c.code != 0) {
    // a job that has left the controller's memory is "invalid": it is done
    if (c.err.find("Invalid job id") != std::string::npos) {
      s.ok = true;
      return s;
    }
    s.error = Trim(c.err.empty() ? c.out : c.err);
    return s;
  }
  s.ok = true;
  std::istringstream lines(c.out);
  for (std::string line; std::getline(lines, line);) {
    line = Trim(line);
    if (line.empty()) continue;
    s.active = true;
    if (line == "R" || line == "CG") ++s.running;
  }
  return s;
}

// Waits until the job has left the queue, reporting runs as they are recorded. On a
// stop signal the job is cancelled (its tasks record their runs as killed). Returns
// the signal caught, 0 if none; -1 when squeue kept failing for a minute.
int WaitJob(const RunContext& ctx, const Sweep& sweep, const std::string& job_id, const std::vector<int>& runs,
            Progress& progress) {
  StopSignals stop;
  std::set<int> reported;
  bool cancelled = false;
  double failing_since = -1;
  auto report = [&] {
    bool any = false;
    for (int index : runs) {
      if (reported.count(index)) continue;
      const SweepRun& run = sweep.runs[index];
      const RunRecord r = ReadRunFolder(RunDir(ctx.out, run), run);
      if (!r.has_exit) continue;
      reported.insert(index);
      double seconds = -1;
      if (r.has_summary && r.summary.contains("wall_s") && r.summary["wall_s"].is_number())
        seconds = r.summary["wall_s"].get<double>() + r.summary.value("setup_wall_s", 0.0);
      progress.Finished(run, r, seconds);
      any = true;
    }
    if (any) WriteRunsCsv(ctx.out, sweep);
  };
  while (true) {
    const JobState s = QueryJob(job_id);
    report();
    if (s.ok) {
      failing_since = -1;
      progress.SetRunning(s.running);
      if (!s.active) break;
    } else {
      if (failing_since < 0) failing_since = NowSeconds();
      if (NowSeconds() - failing_since > 60) {
        progress.Close();
        std::cerr << "softservo sweep: squeue keeps failing (" << s.error << "); stopped waiting for job " << job_id
                  << "\n";
        return -1;
      }
    }
    if (stop.caught() && !cancelled) {
      progress.Close();
      std::cerr << "softservo sweep: " << SignalName(stop.caught()) << ": cancelling Slurm job " << job_id << "\n";
      Capture({"scancel", job_id});
      cancelled = true;
    }
    progress.Tick();
    usleep(cancelled ? 200000 : 500000);
  }
  report();
  return stop.caught();
}

// A run of a finished job that its task did not record (cancelled before it started, a
// time limit, a lost node): recorded as killed.
void MarkUnrecorded(const RunContext& ctx, const Sweep& sweep, const std::string& job_id,
                    const std::vector<std::vector<std::string>>& tasks) {
  std::map<std::string, int> by_id;
  for (const SweepRun& run : sweep.runs) by_id[run.run_id] = run.index;
  for (size_t t = 0; t < tasks.size(); ++t) {
    for (const std::string& id : tasks[t]) {
      const auto it = by_id.find(id);
      if (it == by_id.end()) continue;
      const SweepRun& run = sweep.runs[it->second];
      const RunRecord r = ReadRunFolder(RunDir(ctx.out, run), run);
      if (r.has_exit || r.has_summary) continue;
      WriteSweepSummary(ctx, run, "killed",
                        "the Slurm array task " + job_id + "_" + std::to_string(t) +
                            " ended without recording this run (cancelled, time limit, node failure?); see slurm/" +
                            job_id + "_" + std::to_string(t) + ".out",
                        -1, 0);
    }
  }
}

std::vector<std::vector<std::string>> ReadTasks(const std::string& file) {
  std::vector<std::vector<std::string>> tasks;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) {
    std::istringstream words(line);
    std::vector<std::string> ids;
    for (std::string w; words >> w;) ids.push_back(w);
    tasks.push_back(ids);
  }
  return tasks;
}

}  // namespace

std::vector<std::vector<std::string>> SlurmTasks(const Sweep& sweep, const std::vector<int>& todo, int chunk) {
  chunk = std::max(1, chunk);
  while ((todo.size() + chunk - 1) / chunk > 1000) ++chunk;
  std::vector<std::vector<std::string>> tasks;
  for (size_t i = 0; i < todo.size(); ++i) {
    if (i % chunk == 0) tasks.emplace_back();
    tasks.back().push_back(sweep.runs[todo[i]].run_id);
  }
  return tasks;
}

std::string SlurmJobScript(const RunContext& ctx, const Sweep& sweep, const SlurmOptions& opt, int tasks,
                           const std::string& tasks_file, const std::string& log_pattern) {
  std::string s = "#!/bin/bash\n";
  s += "# softservo sweep " + sweep.name + ": one array task per line of " + tasks_file + "\n";
  s += "# (written by softservo sweep; results in " + ctx.out + "/runs, index " + ctx.out + "/runs.csv)\n";
  s += "#SBATCH --job-name=" + JobName(sweep.name) + "\n";
  s += "#SBATCH --array=0-" + std::to_string(tasks - 1);
  if (opt.max_running > 0) s.append("%").append(std::to_string(opt.max_running));
  s += "\n";
  s += "#SBATCH --output=" + log_pattern + "\n";
  s += "#SBATCH --chdir=" + ctx.out + "\n";
  s += "#SBATCH --cpus-per-task=1\n";
  if (!opt.partition.empty()) s += "#SBATCH --partition=" + opt.partition + "\n";
  std::vector<std::string> argv = {ctx.exe, "sweep-task", ctx.out, "--tasks", tasks_file};
  if (!ctx.cache.empty()) {
    argv.push_back("--cache");
    argv.push_back(ctx.cache);
  }
  s += "exec " + CommandLine(argv) + " --index \"$SLURM_ARRAY_TASK_ID\"\n";
  return s;
}

int RunSlurm(const RunContext& ctx, const Sweep& sweep, std::vector<int> todo, const SlurmOptions& opt,
             Progress& progress) {
  const fs::path slurm = fs::path(ctx.out) / "slurm";
  fs::create_directories(slurm);
  const fs::path last = slurm / "last_job.json";
  std::map<std::string, int> by_id;
  for (const SweepRun& run : sweep.runs) by_id[run.run_id] = run.index;
  // a job of an earlier submission still in the queue: wait for it (or leave it)
  json previous;
  if (std::ifstream in(last); in) {
    try {
      previous = json::parse(in);
    } catch (const json::exception&) {
      previous = nullptr;
    }
  }
  if (previous.is_object() && previous.contains("job_id")) {
    const std::string job = previous["job_id"].get<std::string>();
    const JobState s = QueryJob(job);
    if (s.ok && s.active) {
      const auto tasks = ReadTasks(previous.value("tasks_file", ""));
      std::vector<int> runs;
      for (const auto& t : tasks)
        for (const auto& id : t)
          if (by_id.count(id)) runs.push_back(by_id[id]);
      if (!opt.wait) {
        std::cerr << "softservo sweep: Slurm job " << job << " of an earlier submission is still queued or running; "
                  << "run this again when it is done (squeue -j " << job << ")\n";
        WriteRunsCsv(ctx.out, sweep);
        return 0;
      }
      std::cerr << "softservo sweep: waiting for Slurm job " << job << " (an earlier submission, "
                << Plural(runs.size(), "run") << ")\n";
      const int sig = WaitJob(ctx, sweep, job, runs, progress);
      MarkUnrecorded(ctx, sweep, job, tasks);
      if (sig != 0) return sig;
      // what is left to do after it
      std::vector<int> left;
      for (int index : todo)
        if (!ReadRunFolder(RunDir(ctx.out, sweep.runs[index]), sweep.runs[index]).Complete()) left.push_back(index);
      todo = left;
      progress.Recount(static_cast<int>(sweep.runs.size() - todo.size()));
    }
  }
  if (todo.empty()) {
    WriteRunsCsv(ctx.out, sweep);
    return 0;
  }
  // this submission: its tasks file and job script
  int k = 1;
  while (fs::exists(slurm / ("submit-" + std::to_string(k) + ".sh"))) ++k;
  const std::string tasks_file = (slurm / ("submit-" + std::to_string(k) + ".tasks")).string();
  const std::string script_file = (slurm / ("submit-" + std::to_string(k) + ".sh")).string();
  const auto tasks = SlurmTasks(sweep, todo, opt.chunk);
  std::string lines;
  for (const auto& t : tasks) {
    for (size_t i = 0; i < t.size(); ++i) lines += (i ? " " : "") + t[i];
    lines += "\n";
  }
  io::WriteFileAtomic(tasks_file, lines);
  io::WriteFileAtomic(script_file, SlurmJobScript(ctx, sweep, opt, static_cast<int>(tasks.size()), tasks_file,
                                                  (slurm / "%A_%a.out").string()));
  // the runs about to be submitted lose their earlier outcome now (not when their task
  // starts): what appears from here on is this submission's
  for (int index : todo) {
    const fs::path dir = RunDir(ctx.out, sweep.runs[index]);
    std::error_code ec;
    fs::remove(dir / "summary.json", ec);
    fs::remove(dir / "exit.json", ec);
  }
  WriteRunsCsv(ctx.out, sweep);
  std::vector<std::string> argv = {"sbatch", "--parsable"};
  for (const auto& a : opt.sbatch_args) argv.push_back(a);
  argv.push_back(script_file);
  const Captured c = Capture(argv);
  const std::string job = Trim(c.out.substr(0, c.out.find(';')));
  if (c.code != 0 || job.empty() || job.find_first_not_of("0123456789") != std::string::npos) {
    std::cerr << "softservo sweep: sbatch failed (exit " << c.code << "): " << Trim(c.err + c.out) << "\n"
              << "  job script: " << script_file << "\n";
    return 3;
  }
  json record = {{"job_id", job}, {"submission", k}, {"tasks_file", tasks_file}, {"script", script_file},
                 {"tasks", tasks.size()}, {"runs", todo.size()}};
  io::WriteFileAtomic(last.string(), record.dump(2) + "\n");
  std::ofstream(slurm / "jobs.txt", std::ios::app) << job << " " << script_file << "\n";
  std::cerr << "softservo sweep: submitted Slurm job " << job << ": " << Plural(todo.size(), "run") << " in "
            << Plural(tasks.size(), "array task") << " (" << script_file << "; task logs " << (slurm / (job + "_*.out")).string() << ")\n";
  if (!opt.wait) return 0;
  std::vector<int> runs = todo;
  const int sig = WaitJob(ctx, sweep, job, runs, progress);
  if (sig >= 0) MarkUnrecorded(ctx, sweep, job, tasks);
  WriteRunsCsv(ctx.out, sweep);
  return sig > 0 ? sig : 0;
}

int RunSweepTask(const std::string& dir, const std::string& tasks_file, int index, const std::string& cache) {
  Sweep sweep;
  try {
    std::ifstream in(fs::path(dir) / "sweep.json");
    if (!in) throw std::runtime_error((fs::path(dir) / "sweep.json").string() + ": cannot open");
    sweep = SweepFromJson(nlohmann::ordered_json::parse(in));
  } catch (const std::exception& e) {
    std::cerr << "softservo sweep-task: " << e.what() << "\n";
    return 2;
  }
  const auto tasks = ReadTasks(tasks_file);
  if (index < 0 || index >= static_cast<int>(tasks.size())) {
    std::cerr << "softservo sweep-task: " << tasks_file << " has " << tasks.size() << " tasks, no task " << index << "\n";
    return 2;
  }
  std::map<std::string, int> by_id;
  for (const SweepRun& run : sweep.runs) by_id[run.run_id] = run.index;
  RunContext ctx{SelfExecutable(), fs::absolute(dir).lexically_normal().string(), sweep.base, cache};
  ctx.plan = sweep.plan;
  StopSignals stop;
  bool all = true;
  for (const std::string& id : tasks[index]) {
    if (!by_id.count(id)) {
      std::cerr << "softservo sweep-task: run " << id << " is not in " << dir << "/sweep.json\n";
      all = false;
      continue;
    }
    const SweepRun& run = sweep.runs[by_id[id]];
    if (ReadRunFolder(RunDir(ctx.out, run), run).Complete()) continue;  // a requeued task: done already
    if (stop.caught()) {
      all = false;
      break;
    }
    const double start = NowSeconds();
    const pid_t pid = LaunchRun(ctx, run);
    int status = 0;
    bool forwarded = false;
    for (;;) {  // (polled: a stop signal is taken by the watcher, it interrupts no call)
      const pid_t done = waitpid(pid, &status, WNOHANG);
      if (done == pid || (done < 0 && errno != EINTR)) break;
      if (stop.caught() && !forwarded) {
        kill(-pid, SIGTERM);
        kill(pid, SIGTERM);
        forwarded = true;
      }
      usleep(20000);
    }
    RecordExit(ctx, run, status);
    const RunRecord r = ReadRunFolder(RunDir(ctx.out, run), run);
    std::cout << id << ": " << r.Status() << " (exit " << r.ExitText() << ", " << NowSeconds() - start << " s)"
              << std::endl;
    all = all && r.Complete();
  }
  return all ? 0 : 1;
}

}  // namespace softservo

#include "tools/sweep_command.h"

#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <iostream>
#include <map>

#include "io/json_reader.h"
#include "io/output_folder.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/sweep/runner.h"
#include "tools/sweep/slurm.h"
#include "tools/sweep/spec.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;

std::string Seconds(double s) {
  char buf[32];
  if (s < 120) std::snprintf(buf, sizeof buf, "%.1f s", s);
  else std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  return buf;
}

std::string ResumeCommand(const SweepOptions& opt) {
  std::string cmd = "softservo sweep " + ShellQuote(opt.sweep) + " --out " + ShellQuote(opt.out) + " --resume";
  if (opt.backend == "slurm") {
    cmd += " --backend slurm";
    if (!opt.partition.empty()) cmd += " --partition " + ShellQuote(opt.partition);
  }
  for (const auto& o : opt.overrides) cmd += " --set " + ShellQuote(o);
  if (opt.jobs > 0) cmd += " --jobs " + std::to_string(opt.jobs);
  if (!opt.cache.empty()) cmd += " --cache " + ShellQuote(opt.cache);
  return cmd;
}

void PrintDryRun(const RunContext& ctx, const Sweep& sweep, const SweepOptions& opt, const SlurmOptions& slurm) {
  std::cout << sweep.name << ": " << sweep.runs.size() << " runs of " << sweep.base << " into " << ctx.out << "\n";
  for (const SweepRun& run : sweep.runs) {
    std::cout << run.run_id << " ";
    for (const auto& [name, label] : run.labels) std::cout << " " << name << "=" << label;
    std::cout << "  seed=" << run.seed << "\n  " << CommandLine(RunArguments(ctx, run)) << "\n";
  }
  if (opt.backend == "slurm") {
    std::vector<int> all;
    for (const SweepRun& run : sweep.runs) all.push_back(run.index);
    const auto tasks = SlurmTasks(sweep, all, slurm.chunk);
    const std::string tasks_file = ctx.out + "/slurm/submit-1.tasks";
    std::cout << "\n# " << tasks_file << " (" << tasks.size() << " array tasks)\n";
    for (const auto& t : tasks) {
      for (size_t i = 0; i < t.size(); ++i) std::cout << (i ? " " : "") << t[i];
      std::cout << "\n";
    }
    std::cout << "\n# " << ctx.out << "/slurm/submit-1.sh\n"
              << SlurmJobScript(ctx, sweep, slurm, static_cast<int>(tasks.size()), tasks_file,
                                ctx.out + "/slurm/%A_%a.out");
  }
}

}  // namespace

int RunSweep(const SweepOptions& opt) {
  const bool slurm_backend = opt.backend == "slurm";
  if (!slurm_backend && (!opt.partition.empty() || opt.no_wait || opt.chunk != 1 || !opt.sbatch_args.empty())) {
    std::cerr << "softservo sweep: --partition, --no-wait, --chunk and --sbatch go with --backend slurm\n";
    return 2;
  }
  Sweep sweep;
  try {
    sweep = LoadSweep(opt.sweep, opt.overrides);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo sweep: invalid sweep (nothing written):\n" << e.what() << "\n";
    return 2;
  }
  const fs::path out = fs::absolute(opt.out).lexically_normal();
  if (fs::exists(out / "sweep.json") && !opt.resume && !opt.dry_run) {
    std::cerr << "softservo sweep: " << out.string() << " already holds a sweep (sweep.json); add --resume to finish it,"
              << " or choose another --out\n";
    return 2;
  }
  RunContext ctx{SelfExecutable(), out.string(), sweep.base,
                 opt.cache.empty() ? "" : fs::absolute(opt.cache).lexically_normal().string()};
  ctx.plan = sweep.plan;
  const int jobs = opt.jobs > 0 ? opt.jobs : AvailableCpus();
  // local runs share the CPUs: each gets its part of them (Slurm runs use their allocation)
  if (!slurm_backend) ctx.threads = std::max(1, AvailableCpus() / jobs);
  SlurmOptions slurm{opt.partition, opt.jobs, opt.chunk, !opt.no_wait, opt.sbatch_args};
  if (opt.dry_run) {
    PrintDryRun(ctx, sweep, opt, slurm);
    return 0;
  }
  std::error_code ec;
  fs::create_directories(out, ec);  // (WriteSweepLayout reports a failure to make it)
  if (!ec)
    if (const int code = io::LockOutputFolder("softservo sweep", out); code != 0) return code;
  try {
    WriteSweepLayout(ctx.out, sweep);
  } catch (const std::exception& e) {
    std::cerr << "softservo sweep: cannot write the sweep folder: " << e.what() << "\n";
    return 3;
  }
  std::vector<int> todo;
  for (const SweepRun& run : sweep.runs)
    if (!opt.resume || !ReadRunFolder(RunDir(ctx.out, run), run).Complete()) todo.push_back(run.index);
  const int already = static_cast<int>(sweep.runs.size() - todo.size());
  std::cerr << "softservo sweep: " << sweep.name << ": " << sweep.runs.size() << " runs";
  if (already > 0) std::cerr << " (" << already << " complete already)";
  if (slurm_backend) std::cerr << " on Slurm";
  else std::cerr << ", " << jobs << " at a time";
  std::cerr << ", into " << ctx.out << "\n";
  Progress progress(static_cast<int>(sweep.runs.size()), already, isatty(STDERR_FILENO));
  const double start = NowSeconds();
  int sig = 0;
  try {
    if (slurm_backend) {
      const int rc = RunSlurm(ctx, sweep, todo, slurm, progress);
      if (rc == 3) return 3;
      sig = rc;
      if (opt.no_wait && sig == 0) {
        progress.Close();
        std::cerr << "softservo sweep: not waiting. Follow it with squeue; collect the results (and resubmit what did"
                  << " not finish) with:\n  " << ResumeCommand(opt) << "\n";
        return 0;
      }
    } else {
      sig = RunLocal(ctx, sweep, todo, jobs, progress);
    }
  } catch (const std::exception& e) {
    progress.Close();
    try {
      WriteRunsCsv(ctx.out, sweep);
    } catch (const std::exception&) {
      // (the disk that failed may fail again: the first failure is the one to report)
    }
    std::cerr << "softservo sweep: " << e.what() << "\n";
    return 3;
  }
  progress.Close();
  try {
    WriteRunsCsv(ctx.out, sweep);
  } catch (const std::exception& e) {
    std::cerr << "softservo sweep: " << e.what() << "\n";
    return 3;
  }
  // the sweep as it stands
  std::map<std::string, int> by_status;
  std::vector<std::string> order;
  int complete = 0;
  for (const SweepRun& run : sweep.runs) {
    const RunRecord r = ReadRunFolder(RunDir(ctx.out, run), run);
    complete += r.Complete();
    const std::string status = r.Status();
    if (by_status[status]++ == 0) order.push_back(status);
  }
  const int total = static_cast<int>(sweep.runs.size());
  std::string counts;
  for (const auto& s : order) counts += (counts.empty() ? "" : ", ") + std::to_string(by_status[s]) + " " + s;
  std::cout << "softservo sweep: " << sweep.name << ": " << complete << " of " << total << " runs complete (" << counts
            << "); " << progress.finished_now() << " ran now, in " << Seconds(NowSeconds() - start) << "\n"
            << "  index: " << ctx.out << "/runs.csv\n";
  if (sig != 0) {
    std::cerr << "softservo sweep: interrupted by " << SignalName(sig) << ": " << complete << " of " << total
              << " runs complete and kept; finish the sweep with:\n  " << ResumeCommand(opt) << "\n";
    return 128 + sig;
  }
  if (complete < total) {
    std::cerr << "softservo sweep: " << Plural(total - complete, "run") << " did not complete (see runs.csv, runs/<id>/log.txt);"
              << " re-run them with:\n  " << ResumeCommand(opt) << "\n";
    return 1;
  }
  return 0;
}

void AddSweepCommand(CLI::App& app) {
  auto opt = std::make_shared<SweepOptions>();
  CLI::App* sweep = app.add_subcommand(
      "sweep", "Run every run of a sweep file (one softservo run process each), here or as a Slurm job array");
  sweep->add_option("sweep", opt->sweep, "Sweep file (JSON, docs/sweep.md)")->required()->check(CLI::ExistingFile);
  sweep->add_option("--out,-o", opt->out, "Sweep folder: sweep.json, runs.csv, runs/<run_id>/")->required();
  sweep->add_option("--set", opt->overrides,
                    "Override a scenario key in every run: /json/pointer=value (repeatable; wins over the sweep file)")
      ->allow_extra_args(false);
  sweep->add_option("--jobs,-j", opt->jobs,
                    "Runs at a time (local: default the number of cores; slurm: the array's %limit, default none)")
      ->check(CLI::Range(1, 4096));
  sweep->add_flag("--resume", opt->resume,
                  "Keep the runs already complete with the same config hash; run the others (crashed, killed, missing)");
  sweep->add_option("--backend", opt->backend, "local (default) or slurm")->check(CLI::IsMember({"local", "slurm"}));
  sweep->add_option("--partition", opt->partition, "Slurm partition (default: the cluster's default)");
  sweep->add_flag("--no-wait", opt->no_wait, "Slurm: return once submitted (collect later with --resume)");
  sweep->add_flag("--dry-run", opt->dry_run, "Validate and list the runs (and the Slurm job script); write nothing");
  sweep->add_option("--cache", opt->cache, "Mesh cache folder for the runs (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  sweep->add_option("--chunk", opt->chunk, "Slurm: runs per array task (default 1)")->check(CLI::Range(1, 1000000));
  sweep->add_option("--sbatch", opt->sbatch_args, "Slurm: an extra sbatch argument, e.g. --sbatch=--time=2:00:00 (repeatable)")
      ->allow_extra_args(false);
  sweep->callback([opt] {
    const int code = RunSweep(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });

  // the body of a Slurm array task (internal)
  struct TaskOptions {
    std::string dir, tasks, cache;
    int index = -1;
  };
  auto topt = std::make_shared<TaskOptions>();
  CLI::App* task = app.add_subcommand("sweep-task", "Internal: the runs of one Slurm array task of a sweep");
  task->group("");
  task->add_option("dir", topt->dir, "Sweep folder")->required()->check(CLI::ExistingDirectory);
  task->add_option("--tasks", topt->tasks, "Tasks file: the run ids of each array task, a line each")->required();
  task->add_option("--index", topt->index, "Array task id (0-based line of the tasks file)")->required();
  task->add_option("--cache", topt->cache, "Mesh cache folder for the runs");
  task->callback([topt] {
    const int code = RunSweepTask(topt->dir, topt->tasks, topt->index, topt->cache);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

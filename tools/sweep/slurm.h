// The Slurm backend of `softservo sweep`: one job array per submission, each array task
// running `softservo sweep-task` for its run(s) into the same folder layout as the local
// backend (DIR must be on a folder every node sees at the same path).
#pragma once

#include <string>
#include <vector>

#include "tools/sweep/runner.h"
#include "tools/sweep/spec.h"

namespace softservo {

struct SlurmOptions {
  std::string partition;                // --partition; "" = the cluster's default
  int max_running = 0;                  // the array's %limit; 0 = none
  int chunk = 1;                        // runs per array task (raised so that tasks <= 1000)
  bool wait = true;                     // poll squeue until the job has left the queue
  std::vector<std::string> sbatch_args; // extra sbatch arguments, e.g. --time=1:00:00
};

// The job script of one submission (DIR/slurm/submit-<k>.sh), for `tasks_file` listing
// the run ids of each array task, one task per line.
std::string SlurmJobScript(const RunContext& ctx, const Sweep& sweep, const SlurmOptions& opt, int tasks,
                           const std::string& tasks_file, const std::string& log_pattern);

// Submits `todo` (run indices; a job of an earlier submission still queued is waited for
// first) and, unless !opt.wait, waits for it, showing progress. Runs whose task left no
// record get a summary "killed" written by the sweep. Returns 0, the stop signal caught
// while waiting (the job is then cancelled), or 3 when sbatch failed.
int RunSlurm(const RunContext& ctx, const Sweep& sweep, std::vector<int> todo, const SlurmOptions& opt,
             Progress& progress);

// Array tasks: the run ids of each task, `chunk` runs per task (raised so that there are
// at most 1000 tasks, Slurm's default MaxArraySize being 1001).
std::vector<std::vector<std::string>> SlurmTasks(const Sweep& sweep, const std::vector<int>& todo, int chunk);

// `softservo sweep-task DIR --tasks FILE --index N`: runs the runs on line N of FILE
// (0-based; the Slurm array task id) one after the other, recording each like the local
// backend. SIGTERM (scancel, time limit) terminates the run and records it as killed.
// Returns 0 when every run of the task is complete, 1 otherwise, 2 on bad arguments.
int RunSweepTask(const std::string& dir, const std::string& tasks_file, int index, const std::string& cache);

}  // namespace softservo

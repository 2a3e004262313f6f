// `softservo sweep SWEEP.json --out DIR [--jobs N] [--resume] [--backend local|slurm] ...`
// and the internal `softservo sweep-task` of the Slurm array tasks. Format and layout:
// docs/sweep.md.
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

namespace softservo {

struct SweepOptions {
  std::string sweep;            // sweep file
  std::string out;              // sweep folder DIR
  int jobs = 0;                 // runs at a time; 0 = local: the cores available, slurm: no %limit
  bool resume = false;          // skip runs already complete with the same config hash
  std::string backend = "local";
  std::string partition;        // slurm
  bool no_wait = false;         // slurm: return after sbatch
  bool dry_run = false;         // validate and print the runs (and job script); write nothing
  std::string cache;            // mesh cache for the runs ("" = their default)
  int chunk = 1;                // slurm: runs per array task
  std::vector<std::string> sbatch_args;  // slurm: extra sbatch arguments
  std::vector<std::string> overrides;    // --set /pointer=value, applied to every run, last
};

// Exit codes: 0 every run complete (whatever its status: converged, timeout, ...) or,
// with --no-wait, submitted; 1 some runs failed (crashed, killed, error): --resume re-runs
// them; 2 bad input (nothing written); 3 the sweep could not be written or submitted;
// 130 / 143 interrupted by SIGINT / SIGTERM (complete runs are kept; --resume finishes).
int RunSweep(const SweepOptions& options);

void AddSweepCommand(CLI::App& app);

}  // namespace softservo

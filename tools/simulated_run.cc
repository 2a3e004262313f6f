#include "tools/simulated_run.h"

#include <sched.h>
#include <unistd.h>

#include <cstdlib>
#include <functional>
#include <utility>

#include "core/task/coarse_task.h"
#include "io/gmsh_io.h"
#include "scenario/scenario_file.h"
#include "tools/scan.h"

namespace softservo {

std::string DefaultCacheDir() {
  if (const char* c = std::getenv("SOFTSERVO_CACHE"); c && *c) return c;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/softservo";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/softservo";
  return ".softservo-cache";
}

int AvailableCpus() {
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
  const long n = sysconf(_SC_NPROCESSORS_ONLN);
  return n > 0 ? static_cast<int>(n) : 1;
}

namespace {

// The scenario's object meshed by Gmsh at `nodes` nodes (from the cache when it holds it).
TetMesh MeshedObject(const Scenario& s, int nodes, const char* which, const std::string& cache_dir,
                     const std::function<void(const std::string&)>& log) {
  io::ShapeSpec spec;
  spec.shape = ObjectShapeName(s.shape);
  spec.size = s.size;
  spec.target_nodes = nodes;
  log(std::string("meshing ") + which + " model (" + std::to_string(nodes) + " nodes)");
  return io::GenerateMeshCached(spec, cache_dir, log);
}

}  // namespace

TetMesh TruthMesh(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  return MeshedObject(s, s.truth_nodes, "truth", cache_dir, log);
}

TetMesh CoarseMesh(const Scenario& s, const std::string& cache_dir, const std::function<const SettledTruth&()>& truth,
                   const ExperimentLog& log_fn) {
  auto log = [&](const std::string& line) {
    if (log_fn) log_fn(line);
  };
  if (!s.coarse_mesh_file.empty()) {
    log("coarse model from " + s.coarse_mesh_file);
    return io::LoadGmshMesh(s.coarse_mesh_file);
  }
  if (s.coarse_source == CoarseSource::kScan) {
    log("coarse model from the scan of the settled truth (" + std::to_string(s.coarse_nodes) + " nodes, " +
        std::to_string(s.coarse_scan_views) + " views)");
    return ScanCoarseMeshCached(s, cache_dir, truth, log);
  }
  return MeshedObject(s, s.coarse_nodes, "coarse", cache_dir, log);
}

SettledTruth BuildSettledTruth(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log) {
  return SettleTruth(s, TruthMesh(s, cache_dir, log), log);
}

SimulatedRun BuildSimulatedRun(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log) {
  SettledTruth truth = BuildSettledTruth(s, cache_dir, log);
  TetMesh coarse_mesh = CoarseMesh(s, cache_dir, [&truth]() -> const SettledTruth& { return truth; }, log);
  CoarseTask coarse = BuildCoarseTask(ScenarioTask(s), std::move(coarse_mesh));
  return AttachSimulatedWorld(s, std::move(coarse), std::move(truth));
}

}  // namespace softservo

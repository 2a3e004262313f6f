// The experiment's meshes through the mesh and scan caches (Gmsh: io/gmsh_io.h; the scan:
// tools/scan.h) and `run`'s composition of sim/experiment.h's stages on them; the cache
// folder and CPU count a command defaults to. The scenario itself is read by
// scenario/scenario_file.h.
#pragma once

#include <functional>
#include <string>

#include "core/mesh/tet_mesh.h"
#include "sim/experiment.h"
#include "sim/scenario.h"

namespace softservo {

// The default mesh cache: $SOFTSERVO_CACHE, else $XDG_CACHE_HOME/softservo, else
// ~/.cache/softservo.
std::string DefaultCacheDir();

// The CPUs this process may run on (its affinity mask: taskset, a Slurm allocation).
int AvailableCpus();


// The truth's mesh: the shape meshed by Gmsh at /truth/nodes through the cache in
// cache_dir.
TetMesh TruthMesh(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log = {});

// The coarse model's mesh: the shape meshed by Gmsh at /coarse/nodes, or (/coarse/source
// = scan) the scan of the settled truth (tools/scan.h) through the scan cache; `truth`
// is asked for the settled truth only when the scan is not cached.
TetMesh CoarseMesh(const Scenario& s, const std::string& cache_dir, const std::function<const SettledTruth&()>& truth,
                   const ExperimentLog& log = {});

// `run`'s composition of sim/experiment.h's stages on meshes through the cache: the truth
// settled once, the coarse model (from the shape or the scan of that truth), the world
// with the scenario's sensing.
SimulatedRun BuildSimulatedRun(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log = {});

// The settled truth alone (scan, calibrate --simulate).
SettledTruth BuildSettledTruth(const Scenario& s, const std::string& cache_dir, const ExperimentLog& log = {});

}  // namespace softservo

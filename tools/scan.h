// The coarse model from the camera (paper IV-B, first paragraph; docs/commands.md#scan):
// sim/scan.h's views of the settled truth and their closed surface, filled with Gmsh
// tetrahedra at /coarse/nodes (GenerateMeshFromSurface, io/gmsh_io.h), and the scan
// cache.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "sim/scan.h"
#include "sim/experiment.h"

namespace softservo {

// ScanTruthSurface (sim/scan.h), then the surface's tetrahedra at options.target_nodes
// (0: /coarse/nodes) by Gmsh: the whole ScanResult. Throws std::runtime_error when no view
// sees the object or the reconstruction/meshing fails (the message says which). `log`
// receives progress lines; `surface_out`, if given, the closed surface as soon as it
// is built (also when the meshing then fails).
ScanResult ScanSettledTruth(const Scenario& s, const SettledTruth& truth, const ScanOptions& options = {},
                            const std::function<void(const std::string&)>& log = {},
                            ClosedSurface* surface_out = nullptr);
// The same on the scenario's truth, meshed through the cache in cache_dir and settled here.
ScanResult ScanSettledTruth(const Scenario& s, const std::string& cache_dir, const ScanOptions& options = {},
                            const std::function<void(const std::string&)>& log = {},
                            ClosedSurface* surface_out = nullptr);

// The cache file name of a scan: "scan-<shape>-<N>-<16 hex digits>.msh", the digits a
// SHA-256 over everything that determines the scanned mesh: the resolved values of the
// scenario keys that reach it (Scenario::scan_inputs, the key table's reaches_scan: object,
// truth, seed, frame rate, task points, camera, views, node count), the options (views,
// target nodes, reconstruction and perception parameters) and a version of this code.
// Throws std::logic_error for a scenario not made by ParseScenario (no scan inputs).
std::string ScanCacheFileName(const Scenario& s, const ScanOptions& options = {});

// ScanSettledTruth(s, truth(), {views = /coarse/scan_views}).mesh through a file cache
// like GenerateMeshCached: reads <cache_dir>/ScanCacheFileName if it loads, else asks
// `truth` for the settled truth, scans it and writes the mesh (binary MSH 4.1,
// atomically). Empty cache_dir = no cache.
TetMesh ScanCoarseMeshCached(const Scenario& s, const std::string& cache_dir,
                             const std::function<const SettledTruth&()>& truth,
                             const std::function<void(const std::string&)>& log = {});

}  // namespace softservo

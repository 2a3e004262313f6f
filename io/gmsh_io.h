// Gmsh-backed mesh generation and .msh reading/writing. Gmsh keeps global state: all
// calls here are serialised by one mutex (other code must not call Gmsh directly).
// Gmsh is initialised on first use (no config files, terminal output off, 1 thread,
// Mesh.RandomSeed 1, General.AbortOnError 0 so it never exits; errors are read back
// from its logger and rethrown as std::runtime_error). Coordinates in .msh files are
// in metres. The functions are thread-safe but run one at a time.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/mesh/closed_surface.h"
#include "core/mesh/tet_mesh.h"

namespace softservo::io {

struct ShapeSpec {
  std::string shape = "half-ellipsoid";  // "half-ellipsoid" or "slab"
  // [m] half-ellipsoid: semi-axes (a, b, c), flat face on z = 0, dome up to z = c.
  //     slab: full extents (x, y, z), occupying [-x/2, x/2] x [-y/2, y/2] x [0, z].
  // All zero = the shape's default (DefaultShapeSize).
  Eigen::Vector3d size = Eigen::Vector3d::Zero();
  int target_nodes = 7103;
};

// The shapes' default sizes, the one home of these numbers (the scenario key
// /object/size_mm takes its defaults from here): (100, 70, 60) mm for "half-ellipsoid",
// (200, 150, 10) mm for "slab". Throws std::invalid_argument for an unknown shape.
Eigen::Vector3d DefaultShapeSizeMm(const std::string& shape);
// The same in metres (1e-3 times the above: 0.1, 0.07, 0.06 and 0.2, 0.15, 0.01 exactly).
Eigen::Vector3d DefaultShapeSize(const std::string& shape);

// The spec with the default size filled in; throws std::invalid_argument for an unknown
// shape, a non-positive/non-finite size or a target_nodes outside [50, 5000000].
ShapeSpec ResolveShapeSpec(const ShapeSpec& spec);

// Exact volume of the shape [m^3].
double ShapeVolume(const ShapeSpec& spec);

// Loads all 4-node tets (Gmsh type 4) of a .msh file (v2.2 or v4.1, ASCII or binary),
// drops nodes used by no tet, numbers the rest in increasing Gmsh tag order, keeps tets
// in increasing element tag order and validates with BuildTetMesh. Throws
// std::runtime_error (MeshError for an invalid mesh) naming the path for a missing or
// unreadable file, a file that is not .msh, a parse failure or a file without tets.
// Node numbers in MeshError messages are the 0-based compacted indices, not Gmsh tags.
// Only files starting with "$MeshFormat" are passed to Gmsh (it would run anything
// else as a .geo script).
TetMesh LoadGmshMesh(const std::string& path);

// Meshes the shape with Gmsh (OpenCASCADE geometry, uniform size, 3D Delaunay) and
// searches the mesh size (secant on log size vs log node count, bracketed) until the
// node count is within 1.5% of target_nodes (accepting up to 3% after the iteration
// budget). The mesh size is limited to half the thinnest extent (at least 3 nodes
// through the thickness); a target that needs a coarser mesh, or that cannot be
// reached, throws std::runtime_error saying so. Deterministic: the same spec gives the
// same mesh bit for bit. The result is renumbered with ReorderNodesForLocality.
// If `log` is given, one line per meshing attempt plus Gmsh warnings are appended.
TetMesh GenerateMesh(const ShapeSpec& spec, std::string* log = nullptr);

// Tetrahedralises the volume inside a closed surface at a target node count: the
// surface is handed to Gmsh as one discrete surface, split into patches at creases
// sharper than feature_angle_deg (classifySurfaces with reparametrisable patches, then
// createGeometry), remeshed at uniform size h (Frontal-Delaunay 2D) and filled (3D
// Delaunay, as GenerateMesh), the size found by GenerateMesh's search (within 1.5% of
// target_nodes, 3% accepted; h at most half the thinnest bounding-box extent).
// Validated (ValidateClosedSurface first, BuildTetMesh on the result), renumbered with
// ReorderNodesForLocality, deterministic. `log` as in GenerateMesh.
TetMesh GenerateMeshFromSurface(const ClosedSurface& surface, int target_nodes, std::string* log = nullptr,
                                double feature_angle_deg = 40.0);

// Writes nodes (tags 1..N) and tets (tags 1..T) as one discrete volume. version must be
// 4.1 or 2.2. binary = false writes ASCII (Gmsh prints 16 significant digits, which may
// change the last bit of a coordinate); binary = true round-trips exactly. The file is
// written to a temporary name in the same directory, read back (Gmsh does not check its
// writes: a full disk would give a truncated file), then renamed over `path`; a failure
// throws IoError (io/atomic_file.h) naming `path`.
void SaveGmshMesh(const TetMesh& mesh, const std::string& path, double version,
                  bool binary = false);

// The cache file name for a spec: "<shape>-<a>x<b>x<c>mm-<N>.msh" (size in mm).
std::string MeshCacheFileName(const ShapeSpec& spec);

// A mesh cache entry: the mesh in `path` (binary MSH 4.1) if its checksum file
// `path`.sha256 (SHA-256 of the bytes, sha256sum's format) matches, it loads and
// accept(mesh) holds; otherwise (reported through `log`, else on stderr) make() written
// there (SaveGmshMesh, then the checksum, each atomically). Throws IoError for a failed write.
TetMesh CachedMesh(const std::string& path, const std::function<TetMesh()>& make,
                   const std::function<bool(const TetMesh&)>& accept,
                   const std::function<void(const std::string&)>& log = {});

// GenerateMesh through CachedMesh at <cache_dir>/MeshCacheFileName(spec), an entry within
// 3 % of the target node count accepted. Empty cache_dir = no cache.
TetMesh GenerateMeshCached(const ShapeSpec& spec, const std::string& cache_dir,
                           const std::function<void(const std::string&)>& log = {});

}  // namespace softservo::io

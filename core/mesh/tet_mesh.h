// Tetrahedral mesh: nodes, tets, unique edges (the springs of the MSM), boundary
// triangles and boundary nodes. Pure data + validation; no file I/O (see io/).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace softservo {

// Thrown for a mesh that must not be simulated; the message names the element.
class MeshError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TetMesh {
  Eigen::Matrix3Xd nodes;                          // [m] rest positions (3 x num_nodes)
  std::vector<std::array<int32_t, 4>> tets;        // node indices, positive orientation
  std::vector<std::array<int32_t, 2>> edges;       // unique tet edges, a < b, sorted
  std::vector<std::array<int32_t, 3>> boundary_triangles;  // outward-oriented faces
  std::vector<int32_t> boundary_nodes;             // sorted, unique
  Eigen::VectorXd node_volume;                     // [m^3] lumped (1/4 of adjacent tets)

  int num_nodes() const { return static_cast<int>(nodes.cols()); }
  int num_tets() const { return static_cast<int>(tets.size()); }
  int num_edges() const { return static_cast<int>(edges.size()); }
  double volume() const { return node_volume.sum(); }
};

// Builds a validated mesh from raw nodes and tets: fixes nothing silently.
// Negatively oriented tets are flipped (orientation is a convention of the file format)
// but inverted-in-place (zero or near-zero volume) tets are rejected, as are
// out-of-range indices, repeated indices inside a tet, duplicate nodes (closer than
// `duplicate_tolerance` [m]), nodes used by no tet, and meshes with more than one
// connected component. Each error names the element ("tet 17", "node 4").
TetMesh BuildTetMesh(Eigen::Matrix3Xd nodes, std::vector<std::array<int32_t, 4>> tets,
                     double duplicate_tolerance = 1e-9);

// Signed volume of a tet [m^3] (positive for a right-handed ordering).
double TetSignedVolume(const Eigen::Matrix3Xd& nodes, const std::array<int32_t, 4>& tet);

// The four faces of a positively oriented tet as corner indices (0..3), each ordered
// so that its right-hand normal points out of the tet. Face k is opposite corner 3 - k.
inline constexpr std::array<std::array<int, 3>, 4> kTetFaces = {
    {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}}};

// Renumbers the nodes of a valid mesh for memory locality (reverse Cuthill-McKee over
// the edge graph, started from a pseudo-peripheral node; ties broken by degree then by
// old index, so the result is deterministic) and sorts the tets by their smallest new
// node index. The geometry, tet orientation, edge/tet/boundary counts and volume are
// unchanged; the returned mesh is rebuilt (and so re-validated) with BuildTetMesh.
// The old->new node mapping is not returned: any per-node data indexed by the input
// mesh (fixed-node lists, markers, ...) must be recomputed on the returned mesh.
TetMesh ReorderNodesForLocality(const TetMesh& mesh);

}  // namespace softservo

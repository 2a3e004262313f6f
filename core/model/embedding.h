// Points of a mesh's boundary surface: a point embedded on its nearest boundary triangle
// (the feature on the coarse model and on the truth, the oracle's correspondences, the
// virtual camera's marker), and the boundary node nearest a point (the manipulated node).
#pragma once

#include <Eigen/Core>

#include "core/mesh/tet_mesh.h"
#include "core/model/propagation.h"

namespace softservo {

// Closest point of the mesh's boundary surface (at positions x) to p, as barycentric
// weights on one boundary triangle. `min_z` excludes triangles whose three nodes lie
// below it (e.g. the face on the table). Brute force over triangles. Throws
// std::runtime_error when no triangle is left.
EmbeddedPoint EmbedOnSurface(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Vector3d& p,
                             double min_z = -1e300);

// Boundary node of `mesh` nearest to p (at positions x). Throws std::runtime_error when
// the mesh has no boundary node.
int NearestBoundaryNode(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Vector3d& p);

}  // namespace softservo

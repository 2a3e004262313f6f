// Closed triangulated surfaces: pure data, volume, area and validation; no file I/O (an
// STL of one: io/stl_file.h; its tetrahedra by Gmsh: GenerateMeshFromSurface,
// io/gmsh_io.h).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

namespace softservo {

// A closed triangulated surface [m]: every edge shared by exactly two triangles that
// traverse it in opposite directions (2-manifold, consistently oriented), right-hand
// normals pointing out of the enclosed volume. E.g. a scan closed by the table plane
// (core/perception/height_field.h).
struct ClosedSurface {
  Eigen::Matrix3Xd vertices;                      // [m] (3 x num_vertices)
  std::vector<std::array<int32_t, 3>> triangles;  // vertex indices (num_triangles), outward
};

// Enclosed volume [m^3] (divergence theorem: sum of det(a, b, c) / 6 over triangles)
// and area [m^2] of a closed surface.
double ClosedSurfaceVolume(const ClosedSurface& surface);
double ClosedSurfaceArea(const ClosedSurface& surface);

// Throws std::invalid_argument naming the first problem: an index out of range, a
// repeated index in a triangle, a non-finite vertex, an edge used by other than two
// triangles or twice in the same direction (open, non-manifold or inconsistently
// oriented), a non-positive enclosed volume (inward normals).
void ValidateClosedSurface(const ClosedSurface& surface);

}  // namespace softservo

// VTK XML UnstructuredGrid (.vtu) writer for tet meshes, for ParaView.
#pragma once

#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

#include "core/mesh/tet_mesh.h"

namespace softservo::io {

// Writes `mesh` as ASCII VTU with 17 significant digits, tets as VTK_TETRA (10).
// `positions` (3 x num_nodes) replaces the rest positions if given (deformed state).
// Each point_data entry is (name, ncomp x num_nodes), written as a Float64 array with
// ncomp components. The file is written to path + ".tmp", then renamed over `path`.
// Throws std::invalid_argument naming the mismatching array (expected vs got) and
// std::runtime_error naming the path on I/O failure.
void WriteVtu(const std::string& path, const TetMesh& mesh,
              const Eigen::Matrix3Xd* positions = nullptr,
              const std::vector<std::pair<std::string, Eigen::MatrixXd>>& point_data = {});

}  // namespace softservo::io

#include "io/vtu_writer.h"

#include "io/atomic_file.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>

namespace softservo::io {
namespace {

constexpr int kVtkTetra = 10;

void WriteNumber(std::ostream& out, double v) {
  char buf[32];
  const int n = std::snprintf(buf, sizeof(buf), "%.17g", v);
  out.write(buf, n);
}

bool ValidXmlName(const std::string& name) {
  if (name.empty()) return false;
  for (char c : name) {
    if (c == '"' || c == '<' || c == '>' || c == '&' || static_cast<unsigned char>(c) < 32) return false;
  }
  return true;
}

}  // namespace

void WriteVtu(const std::string& path, const TetMesh& mesh, const Eigen::Matrix3Xd* positions,
              const std::vector<std::pair<std::string, Eigen::MatrixXd>>& point_data) {
  const Eigen::Index n = mesh.nodes.cols();
  const Eigen::Matrix3Xd& points = positions ? *positions : mesh.nodes;
  if (points.cols() != n)
    throw std::invalid_argument("WriteVtu '" + path + "': positions have " + std::to_string(points.cols()) +
                                " columns, expected " + std::to_string(n) + " (one per mesh node)");
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!points.col(i).allFinite())
      throw std::invalid_argument("WriteVtu '" + path + "': position of node " + std::to_string(i) +
                                  " is not finite");
  }
  for (size_t t = 0; t < mesh.tets.size(); ++t) {
    for (int32_t v : mesh.tets[t]) {
      if (v < 0 || v >= n)
        throw std::invalid_argument("WriteVtu '" + path + "': tet " + std::to_string(t) + " references node " +
                                    std::to_string(v) + ", mesh has " + std::to_string(n) + " nodes");
    }
  }
  for (const auto& [name, data] : point_data) {
    if (!ValidXmlName(name))
      throw std::invalid_argument("WriteVtu '" + path + "': point data name '" + name +
                                  "' is empty or contains \", <, >, & or control characters");
    if (data.cols() != n)
      throw std::invalid_argument("WriteVtu '" + path + "': point data '" + name + "' has " +
                                  std::to_string(data.cols()) + " columns, expected " + std::to_string(n) +
                                  " (one per mesh node)");
    if (data.rows() < 1)
      throw std::invalid_argument("WriteVtu '" + path + "': point data '" + name +
                                  "' has 0 components, expected at least 1");
  }

  {
    std::ostringstream out;
    out << "<?xml version=\"1.0\"?>\n"
        << "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" "
           "header_type=\"UInt64\">\n"
        << "  <UnstructuredGrid>\n"
        << "    <Piece NumberOfPoints=\"" << n << "\" NumberOfCells=\"" << mesh.tets.size() << "\">\n";
    if (!point_data.empty()) {
      out << "      <PointData>\n";
      for (const auto& [name, data] : point_data) {
        out << "        <DataArray type=\"Float64\" Name=\"" << name << "\" NumberOfComponents=\""
            << data.rows() << "\" format=\"ascii\">\n";
        for (Eigen::Index i = 0; i < n; ++i) {
          out << "         ";
          for (Eigen::Index c = 0; c < data.rows(); ++c) {
            out << ' ';
            WriteNumber(out, data(c, i));
          }
          out << '\n';
        }
        out << "        </DataArray>\n";
      }
      out << "      </PointData>\n";
    }
    out << "      <Points>\n"
        << "        <DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n";
    for (Eigen::Index i = 0; i < n; ++i) {
      out << "         ";
      for (int d = 0; d < 3; ++d) {
        out << ' ';
        WriteNumber(out, points(d, i));
      }
      out << '\n';
    }
    out << "        </DataArray>\n"
        << "      </Points>\n"
        << "      <Cells>\n"
        << "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n";
    for (const auto& tet : mesh.tets)
      out << "          " << tet[0] << ' ' << tet[1] << ' ' << tet[2] << ' ' << tet[3] << '\n';
    out << "        </DataArray>\n"
        << "        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n";
    for (size_t t = 0; t < mesh.tets.size(); ++t) out << "          " << 4 * (t + 1) << '\n';
    out << "        </DataArray>\n"
        << "        <DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n";
    for (size_t t = 0; t < mesh.tets.size(); ++t) out << "          " << kVtkTetra << '\n';
    out << "        </DataArray>\n"
        << "      </Cells>\n"
        << "    </Piece>\n"
        << "  </UnstructuredGrid>\n"
        << "</VTKFile>\n";
    WriteFileAtomic(path, out.str());  // (IoError naming path)
  }
}

}  // namespace softservo::io

#include "io/stl_file.h"

#include <Eigen/Geometry>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace softservo::io {

void WriteStl(const std::string& path, const ClosedSurface& surface) {
  const std::string temp = path + ".tmp";
  {
    std::ofstream out(temp, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write STL file '" + path + "'");
    char header[80] = {};
    std::snprintf(header, sizeof header, "softservo closed surface, metres");
    out.write(header, 80);
    const uint32_t count = static_cast<uint32_t>(surface.triangles.size());
    out.write(reinterpret_cast<const char*>(&count), 4);
    for (const auto& t : surface.triangles) {
      const Eigen::Vector3d a = surface.vertices.col(t[0]), b = surface.vertices.col(t[1]), c = surface.vertices.col(t[2]);
      const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
      float record[12];
      for (int d = 0; d < 3; ++d) {
        record[d] = static_cast<float>(n[d]);
        record[3 + d] = static_cast<float>(a[d]);
        record[6 + d] = static_cast<float>(b[d]);
        record[9 + d] = static_cast<float>(c[d]);
      }
      out.write(reinterpret_cast<const char*>(record), sizeof record);
      const uint16_t attribute = 0;
      out.write(reinterpret_cast<const char*>(&attribute), 2);
    }
    if (!out) throw std::runtime_error("cannot write STL file '" + path + "'");
  }
  std::error_code ec;
  std::filesystem::rename(temp, path, ec);
  if (ec) throw std::runtime_error("cannot write STL file '" + path + "': " + ec.message());
}

}  // namespace softservo::io

#include "tools/mesh_command.h"

#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "sim/scenario.h"
#include "io/gmsh_io.h"
#include "io/atomic_file.h"
#include "io/vtu_writer.h"
#include "scenario/scenario_keys.h"
#include "tools/signals.h"

namespace softservo {
namespace {

struct MeshOptions {
  std::string shape = "half-ellipsoid";
  int nodes = 0;
  std::vector<double> size_mm;
  std::string in;
  std::string out;
  std::string cache_dir;
};

enum class OutputFormat { kMsh, kVtu };

OutputFormat FormatOf(const std::string& path) {
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext == ".msh") return OutputFormat::kMsh;
  if (ext == ".vtu") return OutputFormat::kVtu;
  throw std::invalid_argument("--out '" + path + "': unsupported extension '" + ext +
                              "', expected .msh (Gmsh MSH 4.1) or .vtu (VTK XML)");
}

void PrintSummary(const TetMesh& mesh) {
  std::printf("nodes           %d\n", mesh.num_nodes());
  std::printf("tets            %d\n", mesh.num_tets());
  std::printf("springs (edges) %d\n", mesh.num_edges());
  std::printf("boundary nodes  %zu\n", mesh.boundary_nodes.size());
  std::printf("boundary faces  %zu\n", mesh.boundary_triangles.size());
  std::printf("volume          %.6g cm^3\n", mesh.volume() * 1e6);
}

void RunMesh(const MeshOptions& options) {
  const OutputFormat format = FormatOf(options.out);
  TetMesh mesh;
  if (!options.in.empty()) {
    mesh = io::LoadGmshMesh(options.in);
    std::printf("read %s\n", options.in.c_str());
  } else {
    if (options.nodes <= 0)
      throw std::invalid_argument("--nodes is required (a positive node count) unless --in is given");
    io::ShapeSpec spec;
    spec.shape = options.shape;
    spec.target_nodes = options.nodes;
    if (!options.size_mm.empty()) {
      if (options.size_mm.size() != 3)
        throw std::invalid_argument("--size expects 3 values a,b,c in mm, got " +
                                    std::to_string(options.size_mm.size()));
      // the scenarios' range (/object/size_mm): a size far outside it meshes for ever
      const ScenarioKey& key = FindScenarioKey("/object/size_mm");
      for (int d = 0; d < 3; ++d) {
        if (!(options.size_mm[d] >= key.lo && options.size_mm[d] <= key.hi))
          throw std::invalid_argument("--size: expected 3 values in [" + std::to_string(static_cast<int>(key.lo)) + ", " +
                                      std::to_string(static_cast<int>(key.hi)) + "] mm (as /object/size_mm), got " +
                                      std::to_string(options.size_mm[d]) + " for value " + std::to_string(d + 1));
        spec.size[d] = options.size_mm[d] * 1e-3;
      }
    }
    spec = io::ResolveShapeSpec(spec);
    std::string log;
    mesh = options.cache_dir.empty() ? io::GenerateMesh(spec, &log)
                                     : io::GenerateMeshCached(spec, options.cache_dir);
    std::fputs(log.c_str(), stdout);
    std::printf("shape           %s %gx%gx%g mm\n", spec.shape.c_str(), spec.size[0] * 1e3,
                spec.size[1] * 1e3, spec.size[2] * 1e3);
    std::printf("target nodes    %d (got %+.2f%%)\n", spec.target_nodes,
                100.0 * (mesh.num_nodes() / static_cast<double>(spec.target_nodes) - 1.0));
    std::printf("exact volume    %.6g cm^3\n", io::ShapeVolume(spec) * 1e6);
  }
  PrintSummary(mesh);
  if (format == OutputFormat::kMsh) {
    io::SaveGmshMesh(mesh, options.out, 4.1);
  } else {
    io::WriteVtu(options.out, mesh);
  }
  std::printf("wrote %s\n", options.out.c_str());
}

// "100,70,60": a shape's default size in mm (io::DefaultShapeSizeMm), for the help text.
std::string DefaultSizeText(const std::string& shape) {
  const Eigen::Vector3d mm = io::DefaultShapeSizeMm(shape);
  char buf[96];
  std::snprintf(buf, sizeof buf, "%g,%g,%g", mm.x(), mm.y(), mm.z());
  return buf;
}

}  // namespace

void AddMeshCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("mesh", "Generate a tet mesh with Gmsh, or convert/validate a .msh file");
  auto options = std::make_shared<MeshOptions>();
  CLI::Option* shape = cmd->add_option("--shape", options->shape, "half-ellipsoid or slab")
                           ->check(CLI::IsMember(NamesOf(kObjectShapeNames)))
                           ->capture_default_str();
  CLI::Option* nodes = cmd->add_option("--nodes", options->nodes, "Target node count (within 1.5%)");
  CLI::Option* size = cmd->add_option("--size", options->size_mm,
                                      "Size in mm: half-ellipsoid semi-axes a,b,c (default " +
                                          DefaultSizeText("half-ellipsoid") + "); slab extents x,y,z (default " +
                                          DefaultSizeText("slab") + ")")
                          ->delimiter(',')
                          ->expected(3);
  CLI::Option* cache = cmd->add_option("--cache", options->cache_dir, "Mesh cache directory");
  CLI::Option* in = cmd->add_option("--in", options->in, "Read this .msh file instead of generating");
  in->excludes(shape)->excludes(nodes)->excludes(size)->excludes(cache);
  cmd->add_option("--out", options->out, "Output file: .msh (MSH 4.1) or .vtu")->required();
  cmd->callback([options] {
    // SIGXFSZ ignored (a write over a file size limit fails: exit 3); SIGINT, SIGTERM
    // end the command at once, its temporary files removed
    signals::StartStopWatcher();
    signals::SetStopAction([](int sig) { std::cerr << "\nsoftservo mesh: stopped by " << signals::StopSignalName(sig) << "\n"; });
    try {
      RunMesh(*options);
    } catch (const io::IoError& e) {
      std::fflush(stdout);
      std::cerr << "softservo mesh: error: " << e.what() << std::endl;
      throw CLI::RuntimeError(3);
    } catch (const std::exception& e) {
      std::fflush(stdout);
      std::cerr << "softservo mesh: error: " << e.what() << std::endl;
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace softservo

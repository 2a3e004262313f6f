#include "io/gmsh_io.h"

#include <gmock/gmock.h>
#include <unistd.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <sstream>
#include <string>

#include "io/vtu_writer.h"

namespace softservo::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

double RelativeError(int got, int want) { return std::abs(got / static_cast<double>(want) - 1.0); }

// Generation takes seconds: generate each default spec once per test process.
const TetMesh& DefaultMesh(int nodes) {
  static std::map<int, TetMesh> cache;
  auto it = cache.find(nodes);
  if (it == cache.end()) {
    ShapeSpec spec;
    spec.target_nodes = nodes;
    std::string log;
    const auto t0 = std::chrono::steady_clock::now();
    TetMesh mesh = GenerateMesh(spec, &log);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("GenerateMesh(half-ellipsoid, %d): %d nodes in %.2f s\n%s", nodes, mesh.num_nodes(), seconds,
                log.c_str());
    it = cache.emplace(nodes, std::move(mesh)).first;
  }
  return it->second;
}

class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::temp_directory_path() /
            ("softservo-gmsh-io-test-" + std::string(info->name()) + "-" + std::to_string(::getpid()));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string File(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string LoadError(const std::string& path) {
  try {
    LoadGmshMesh(path);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(GenerateMesh, HitsTarget7103) {
  const TetMesh& mesh = DefaultMesh(7103);
  EXPECT_LE(RelativeError(mesh.num_nodes(), 7103), 0.03) << mesh.num_nodes();
}

TEST(GenerateMesh, HitsTarget2059) {
  const TetMesh& mesh = DefaultMesh(2059);
  EXPECT_LE(RelativeError(mesh.num_nodes(), 2059), 0.03) << mesh.num_nodes();
}

TEST(GenerateMesh, HalfEllipsoidVolumeAndShape) {
  const TetMesh& mesh = DefaultMesh(7103);
  const double a = 0.10, b = 0.07, c = 0.06;
  const double exact = 2.0 / 3.0 * std::numbers::pi * a * b * c;
  EXPECT_NEAR(mesh.volume(), exact, 0.02 * exact);
  EXPECT_NEAR(ShapeVolume(ShapeSpec{}), exact, 1e-15);
  const Eigen::Vector3d lo = mesh.nodes.rowwise().minCoeff(), hi = mesh.nodes.rowwise().maxCoeff();
  EXPECT_NEAR(lo.z(), 0.0, 1e-9);  // flat face on z = 0
  EXPECT_NEAR(hi.z(), c, 1e-3);
  EXPECT_NEAR(hi.x(), a, 1e-3);
  EXPECT_NEAR(-lo.y(), b, 1e-3);
  EXPECT_GT(mesh.num_edges(), mesh.num_nodes());
  EXPECT_LT(mesh.boundary_nodes.size(), static_cast<size_t>(mesh.num_nodes()));
}

TEST(GenerateMesh, IsReorderedForLocality) {
  const TetMesh& mesh = DefaultMesh(2059);
  int bandwidth = 0;
  for (const auto& e : mesh.edges) bandwidth = std::max(bandwidth, e[1] - e[0]);
  EXPECT_LT(bandwidth, mesh.num_nodes() / 4);
}

TEST(GenerateMesh, Deterministic) {
  ShapeSpec spec;
  spec.target_nodes = 2059;
  const TetMesh again = GenerateMesh(spec);
  const TetMesh& first = DefaultMesh(2059);
  ASSERT_EQ(again.num_nodes(), first.num_nodes());
  EXPECT_TRUE(again.nodes == first.nodes);  // bit for bit
  EXPECT_EQ(again.tets, first.tets);
  EXPECT_EQ(again.edges, first.edges);
}

TEST(GenerateMesh, Slab) {
  ShapeSpec spec;
  spec.shape = "slab";
  spec.target_nodes = 5000;
  const TetMesh mesh = GenerateMesh(spec);
  EXPECT_LE(RelativeError(mesh.num_nodes(), 5000), 0.03) << mesh.num_nodes();
  EXPECT_NEAR(mesh.volume(), 0.20 * 0.15 * 0.01, 1e-9);
  const Eigen::Vector3d lo = mesh.nodes.rowwise().minCoeff(), hi = mesh.nodes.rowwise().maxCoeff();
  EXPECT_NEAR(lo.x(), -0.10, 1e-12);
  EXPECT_NEAR(hi.y(), 0.075, 1e-12);
  EXPECT_NEAR(lo.z(), 0.0, 1e-12);
  EXPECT_NEAR(hi.z(), 0.01, 1e-12);
  // Nodes strictly inside the thickness (third layer).
  int middle = 0;
  for (int i = 0; i < mesh.num_nodes(); ++i)
    if (mesh.nodes(2, i) > 1e-4 && mesh.nodes(2, i) < 0.01 - 1e-4) ++middle;
  EXPECT_GT(middle, mesh.num_nodes() / 10);
}

TEST(GenerateMesh, ImpossibleTargetThrowsClearly) {
  ShapeSpec spec;
  spec.shape = "slab";
  spec.target_nodes = 2059;  // a 10 mm slab needs ~3800 nodes for 3 through the thickness
  try {
    GenerateMesh(spec);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("cannot mesh slab 200x150x10 mm with 2059 nodes"));
    EXPECT_THAT(e.what(), HasSubstr("3 nodes through"));
  }
}

TEST(GenerateMesh, RejectsBadSpecs) {
  ShapeSpec spec;
  spec.shape = "torus";
  EXPECT_THROW(GenerateMesh(spec), std::invalid_argument);
  spec.shape = "half-ellipsoid";
  spec.size = Eigen::Vector3d(0.1, -0.07, 0.06);
  EXPECT_THROW(GenerateMesh(spec), std::invalid_argument);
  spec.size.setZero();
  spec.target_nodes = 3;
  EXPECT_THROW(GenerateMesh(spec), std::invalid_argument);
}

TEST(GmshIo, SaveAndLoadRoundTrip) {
  const TetMesh& mesh = DefaultMesh(2059);
  TempDir dir;
  for (double version : {4.1, 2.2}) {
    for (bool binary : {false, true}) {
      SCOPED_TRACE("version " + std::to_string(version) + (binary ? " binary" : " ascii"));
      const std::string path = dir.File("mesh.msh");
      SaveGmshMesh(mesh, path, version, binary);
      const std::string head = ReadFile(path).substr(0, 24);
      EXPECT_THAT(head, HasSubstr(version == 4.1 ? "4.1" : "2.2"));
      const TetMesh loaded = LoadGmshMesh(path);
      EXPECT_EQ(loaded.num_nodes(), mesh.num_nodes());
      EXPECT_EQ(loaded.num_tets(), mesh.num_tets());
      EXPECT_EQ(loaded.tets, mesh.tets);
      EXPECT_NEAR(loaded.volume(), mesh.volume(), 1e-12 * mesh.volume());
      EXPECT_LT((loaded.nodes - mesh.nodes).cwiseAbs().maxCoeff(), 1e-15);
      if (binary) {
        EXPECT_TRUE(loaded.nodes == mesh.nodes);
      }
      for (const auto& entry : fs::directory_iterator(dir.path()))
        EXPECT_EQ(entry.path().filename(), "mesh.msh") << "temporary file left behind";
    }
  }
}

TEST(GmshIo, RejectsBadVersionAndExtension) {
  const TetMesh& mesh = DefaultMesh(2059);
  TempDir dir;
  EXPECT_THROW(SaveGmshMesh(mesh, dir.File("m.msh"), 3.0), std::invalid_argument);
  EXPECT_THROW(SaveGmshMesh(mesh, dir.File("m.vtk"), 4.1), std::invalid_argument);
}

TEST(GmshIo, MissingFileNamesPath) {
  TempDir dir;
  const std::string path = dir.File("does-not-exist.msh");
  EXPECT_THAT(LoadError(path), HasSubstr(path));
  EXPECT_THAT(LoadError(path), HasSubstr("does not exist"));
}

TEST(GmshIo, GarbageFileNamesPath) {
  TempDir dir;
  const std::string path = dir.File("garbage.msh");
  std::ofstream(path) << "hello world\nthis is not a mesh\n";
  EXPECT_THAT(LoadError(path), HasSubstr(path));
  EXPECT_THAT(LoadError(path), HasSubstr("not a Gmsh .msh file"));
}

TEST(GmshIo, TruncatedFileNamesPath) {
  const TetMesh& mesh = DefaultMesh(2059);
  TempDir dir;
  const std::string good = dir.File("good.msh");
  SaveGmshMesh(mesh, good, 4.1);
  const std::string text = ReadFile(good);
  for (const double fraction : {0.1, 0.5, 0.9}) {
    const std::string path = dir.File("truncated.msh");
    std::ofstream(path, std::ios::binary) << text.substr(0, static_cast<size_t>(text.size() * fraction));
    const std::string error = LoadError(path);
    EXPECT_THAT(error, HasSubstr(path)) << "fraction " << fraction;
  }
  // A mesh file with only a surface: no tets.
  const std::string surface = dir.File("surface.msh");
  std::ofstream(surface) << "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n3\n1 0 0 0\n2 1 0 0\n3 0 1 0\n"
                            "$EndNodes\n$Elements\n1\n1 2 2 0 1 1 2 3\n$EndElements\n";
  EXPECT_THAT(LoadError(surface), HasSubstr(surface));
  EXPECT_THAT(LoadError(surface), HasSubstr("no 4-node tetrahedra"));
}

TEST(GmshIo, CachedGenerationWritesThenReads) {
  TempDir dir;
  ShapeSpec spec;
  spec.target_nodes = 2059;
  EXPECT_EQ(MeshCacheFileName(spec), "half-ellipsoid-100x70x60mm-2059.msh");
  const std::string cache = dir.File("cache");
  const TetMesh first = GenerateMeshCached(spec, cache);
  ASSERT_TRUE(fs::exists(fs::path(cache) / "half-ellipsoid-100x70x60mm-2059.msh"));
  const auto t0 = std::chrono::steady_clock::now();
  const TetMesh second = GenerateMeshCached(spec, cache);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_TRUE(second.nodes == first.nodes);
  EXPECT_EQ(second.tets, first.tets);
  EXPECT_TRUE(first.nodes == DefaultMesh(2059).nodes);
  EXPECT_LT(seconds, 1.0);
  // A corrupt cache entry is regenerated.
  std::ofstream(fs::path(cache) / "half-ellipsoid-100x70x60mm-2059.msh") << "garbage";
  const TetMesh third = GenerateMeshCached(spec, cache);
  EXPECT_TRUE(third.nodes == first.nodes);
}

TEST(VtuWriter, WritesUnstructuredGrid) {
  const TetMesh& mesh = DefaultMesh(2059);
  TempDir dir;
  const std::string path = dir.File("mesh.vtu");
  Eigen::MatrixXd displacement = Eigen::MatrixXd::Zero(3, mesh.num_nodes());
  displacement(2, 0) = 1.0 / 3.0;
  Eigen::MatrixXd mass = mesh.node_volume.transpose();
  WriteVtu(path, mesh, nullptr, {{"displacement", displacement}, {"volume", mass}});
  const std::string text = ReadFile(path);
  EXPECT_THAT(text, HasSubstr("NumberOfPoints=\"" + std::to_string(mesh.num_nodes()) + "\""));
  EXPECT_THAT(text, HasSubstr("NumberOfCells=\"" + std::to_string(mesh.num_tets()) + "\""));
  EXPECT_THAT(text, HasSubstr("Name=\"displacement\" NumberOfComponents=\"3\""));
  EXPECT_THAT(text, HasSubstr("0.33333333333333331"));  // 17 significant digits
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  Eigen::Matrix3Xd deformed = mesh.nodes;
  WriteVtu(path, mesh, &deformed);
  try {
    WriteVtu(path, mesh, nullptr, {{"pressure", Eigen::MatrixXd::Zero(1, 5)}});
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("point data 'pressure' has 5 columns, expected " +
                                    std::to_string(mesh.num_nodes())));
  }
  Eigen::Matrix3Xd wrong(3, 7);
  EXPECT_THROW(WriteVtu(path, mesh, &wrong), std::invalid_argument);
}

}  // namespace
}  // namespace softservo::io

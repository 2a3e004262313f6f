// The whole scan (tools/scan.h): the paper's half ball settled on the table, seen by the
// virtual RGB-D camera (with its noise) from 4 views, reconstructed and meshed; and a
// closed loop on a coarse model taken from the scan (/coarse/source = scan).
#include "tools/scan.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>

#include "io/gmsh_io.h"
#include "io/json_reader.h"
#include "scenario/scenario_keys.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;

// scenarios/paper/base.json with a smaller truth (4000 nodes) for test time.
Scenario PaperBall(int coarse_nodes) {
  nlohmann::json doc = io::LoadJsonWithBase(std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/base.json");
  io::ApplyOverrides(doc, {"/truth/nodes=4000", "/coarse/nodes=" + std::to_string(coarse_nodes),
                           "/task/initial_error_mm=[10,-5,0]", "/loop/duration_s=0.2"});
  return ParseScenario(doc, "base.json", nullptr);
}

std::string Cache() { return ::testing::TempDir() + "/softservo-scan-test-cache"; }

// One scan per node count per test process (each takes seconds).
const ScanResult& Scan(int coarse_nodes) {
  static std::map<int, ScanResult> scans;
  auto it = scans.find(coarse_nodes);
  if (it == scans.end()) {
    const auto t0 = std::chrono::steady_clock::now();
    ScanResult r = ScanSettledTruth(PaperBall(coarse_nodes), Cache());
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("scan at %d nodes: %.2f s (settle %.2f, capture %.2f, surface %.2f, tets %.2f); volume %.2f cm^3 "
                "vs settled truth %.2f cm^3 (%+.2f%%), mesh %.2f cm^3; %d nodes (%+.2f%%), %d tets\n%s",
                coarse_nodes, s, r.settle_s, r.capture_s, r.reconstruct_s, r.mesh_s, 1e6 * r.height_field.volume_m3,
                1e6 * r.truth_volume_m3, 100 * (r.height_field.volume_m3 / r.truth_volume_m3 - 1), 1e6 * r.mesh.volume(),
                r.mesh.num_nodes(), 100 * (r.mesh.num_nodes() / double(coarse_nodes) - 1), r.mesh.num_tets(),
                r.mesh_log.c_str());
    it = scans.emplace(coarse_nodes, std::move(r)).first;
  }
  return it->second;
}

void ExpectGoodScan(const ScanResult& r, int target) {
  ASSERT_EQ(r.views.size(), 4u);
  for (const ScanView& v : r.views) {
    EXPECT_TRUE(v.object_found) << v.reason;
    EXPECT_GT(v.object_points, 10000);
    EXPECT_LT(v.plane_tilt_deg, 1.0);
    EXPECT_LT(std::abs(v.plane_offset_m), 1e-3);
  }
  // docs/commands.md#scan: volume within 10 % of the settled truth's, nodes within 3 %
  EXPECT_NEAR(r.mesh.volume() / r.truth_volume_m3, 1.0, 0.10);
  EXPECT_NEAR(r.height_field.volume_m3 / r.truth_volume_m3, 1.0, 0.10);
  EXPECT_NEAR(r.mesh.num_nodes() / static_cast<double>(target), 1.0, 0.03);
  EXPECT_NO_THROW(BuildTetMesh(r.mesh.nodes, r.mesh.tets));
  // the object's extent: the half ball's 200 x 140 mm footprint, a little less than 60 mm high (sag)
  const Eigen::Vector3d lo = r.mesh.nodes.rowwise().minCoeff(), hi = r.mesh.nodes.rowwise().maxCoeff();
  EXPECT_NEAR(hi.x() - lo.x(), 0.200, 0.006);
  EXPECT_NEAR(hi.y() - lo.y(), 0.140, 0.006);
  EXPECT_NEAR(hi.z(), 0.060, 0.004);
  EXPECT_EQ(lo.z(), 0.0);
}

TEST(Scan, PaperHalfBallAt2059Nodes) { ExpectGoodScan(Scan(2059), 2059); }

TEST(Scan, PaperHalfBallAt7103Nodes) { ExpectGoodScan(Scan(7103), 7103); }

std::string Bytes(const TetMesh& mesh, const std::string& name) {
  const std::string path = ::testing::TempDir() + "/" + name;
  io::SaveGmshMesh(mesh, path, 4.1, /*binary=*/true);
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(Scan, SameInputsGiveTheSameMeshBytes) {
  const ScanResult again = ScanSettledTruth(PaperBall(2059), Cache());
  const std::string a = Bytes(Scan(2059).mesh, "scan-a.msh"), b = Bytes(again.mesh, "scan-b.msh");
  EXPECT_FALSE(a.empty());
  EXPECT_TRUE(a == b) << "two scans of the same scenario differ";
}

TEST(Scan, ViewPosesCircleTheTargetAtTheSameDistanceAndElevation) {
  const CameraScenario cam = PaperBall(2059).camera;
  const auto poses = ScanViewPoses(cam, 4);
  ASSERT_EQ(poses.size(), 4u);
  EXPECT_TRUE(poses[0].translation().isApprox(cam.eye, 1e-12));
  for (const auto& T : poses) {
    const Eigen::Vector3d d = T.translation() - cam.target;
    EXPECT_NEAR(d.norm(), (cam.eye - cam.target).norm(), 1e-12);
    EXPECT_NEAR(d.z(), (cam.eye - cam.target).z(), 1e-12);
    // looking at the target: the optical axis (camera z) points at it
    EXPECT_NEAR((T.linear().col(2) + d.normalized()).norm(), 0.0, 1e-12);
  }
  EXPECT_NEAR(poses[2].translation().y(), cam.target.y() - (cam.eye - cam.target).y(), 1e-12);
  EXPECT_THROW(ScanViewPoses(cam, 0), std::invalid_argument);
}

TEST(Scan, CacheKeyFollowsEverythingThatShapesTheScan) {
  const Scenario s = PaperBall(2059);
  const std::string key = ScanCacheFileName(s);
  EXPECT_THAT(key, HasSubstr("scan-half-ellipsoid-2059-"));
  EXPECT_EQ(ScanCacheFileName(PaperBall(2059)), key);
  EXPECT_NE(ScanCacheFileName(PaperBall(2060)), key);
  ScanOptions views;
  views.views = 3;
  EXPECT_NE(ScanCacheFileName(s, views), key);
  ScanOptions nodes;
  nodes.target_nodes = 3000;
  EXPECT_NE(ScanCacheFileName(s, nodes), key);
  ScanOptions cells;
  cells.height_field.cell_m *= 2;
  EXPECT_NE(ScanCacheFileName(s, cells), key);
  ScanOptions hull;
  hull.perception.hull_simplify_m *= 2;
  EXPECT_NE(ScanCacheFileName(s, hull), key);
  // a scenario not made by ParseScenario has no scan inputs: refused, not keyed on nothing
  EXPECT_THROW(ScanCacheFileName(Scenario{}), std::logic_error);
}

// A value of key k other than `v` that the parser accepts in the scenario of the test
// below (files for the two file keys in `dir`).
nlohmann::json ChangedValue(const ScenarioKey& k, const nlohmann::json& v, const std::filesystem::path& dir) {
  const std::string p = k.pointer;
  if (p == "/frame_rate_hz") return 20;  // (/coarse/rate_hz stays a multiple)
  if (p == "/task/desired_mm") return {-20, 0, 50};
  if (p == "/coarse/mesh_file") return (dir / "coarse.msh").string();
  if (p == "/camera/calibration_file") return (dir / "calib.json").string();
  auto nudge = [&k](double x) {
    const double y = x != 0 ? 1.1 * x : 1e-3;
    return y <= k.hi ? y : 0.9 * x;
  };
  switch (k.type) {
    case KeyType::kString:
      for (const std::string& c : k.choices)
        if (c != v) return c;
      return v.get<std::string>() + "-changed";
    case KeyType::kBool: return !v.get<bool>();
    case KeyType::kInteger: return v.get<int>() + 1 <= k.hi ? v.get<int>() + 1 : v.get<int>() - 1;
    case KeyType::kNumber: return nudge(v.get<double>());
    case KeyType::kVector: {
      nlohmann::json changed = v;
      changed[0] = nudge(v[0].get<double>());
      return changed;
    }
    case KeyType::kAny: return "changed";
    case KeyType::kFaults: return {{{"kind", "nan_depth"}, {"from_s", 1}, {"to_s", 2}}};
    case KeyType::kObjects: return nlohmann::json::array({nlohmann::json::object()});  // (one entry: point 1 / tool 1)
  }
  return nullptr;
}

// The scan's cache key is made of the keys the key table says reach the scan: changing
// any of them changes it, changing any other key leaves it.
TEST(Scan, CacheKeyChangesWithEveryKeyThatReachesTheScanAndNoOther) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::absolute(fs::path(::testing::TempDir()) / "scan_key_files");
  fs::create_directories(dir);
  std::ofstream(dir / "coarse.msh") << "";
  std::ofstream(dir / "calib.json")
      << R"({"format": "softservo-calibration", "version": 1, "X_bc": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]})";
  const nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}}, {"controller", {{"gamma", "static"}}}};
  nlohmann::json resolved;
  const std::string key = ScanCacheFileName(ParseScenario(doc, "keys.json", &resolved));
  int reaching = 0, others = 0;
  for (const ScenarioKey& k : ScenarioKeyTable()) {
    if (std::string(k.pointer) == "/base") continue;  // the chain, merged before parsing
    const nlohmann::json::json_pointer at(k.pointer);
    nlohmann::json changed = doc;
    changed[at] = ChangedValue(k, resolved.contains(at) ? resolved.at(at) : nlohmann::json(nullptr), dir);
    std::string changed_key;
    try {
      changed_key = ScanCacheFileName(ParseScenario(changed, "keys.json", nullptr));
    } catch (const io::ScenarioError& e) {
      ADD_FAILURE() << k.pointer << " = " << changed[at].dump() << ": " << e.what();
      continue;
    }
    if (k.reaches_scan) {
      ++reaching;
      EXPECT_NE(changed_key, key) << k.pointer << " reaches the scan, its change must change the key";
    } else {
      ++others;
      EXPECT_EQ(changed_key, key) << k.pointer << " does not reach the scan, its change must leave the key";
    }
  }
  EXPECT_GE(reaching, 25);
  EXPECT_GE(others, 50);
}

TEST(Scan, ScenarioOptionIsValidated) {
  nlohmann::json doc = {{"task", {{"initial_error_mm", {1, 2, 3}}}},
                        {"coarse", {{"source", "lidar"}, {"scan_views", 0}}}};
  try {
    ParseScenario(doc, "bad.json", nullptr);
    FAIL() << "expected a ScenarioError";
  } catch (const io::ScenarioError& e) {
    EXPECT_THAT(e.what(), HasSubstr("bad.json: /coarse/source: expected one of \"geometry\", \"scan\", got \"lidar\""));
    EXPECT_THAT(e.what(), HasSubstr("bad.json: /coarse/scan_views: expected"));
  }
}

// A closed loop on the scanned coarse model: it is built through the cache and runs.
TEST(Scan, ClosedLoopOnTheScannedCoarseModelRuns) {
  Scenario s = PaperBall(2059);
  s.coarse_source = CoarseSource::kScan;
  std::vector<std::string> lines;
  SimulatedRun e = BuildSimulatedRun(s, Cache(), [&](const std::string& l) { lines.push_back(l); });
  SimulatedRun again = BuildSimulatedRun(s, Cache(), [&](const std::string& l) { lines.push_back(l); });
  bool from_cache = false;
  for (const auto& l : lines) from_cache = from_cache || l.find("from the cache") != std::string::npos;
  EXPECT_TRUE(from_cache) << "the second build must read the scanned mesh from the cache";
  EXPECT_TRUE(again.coarse.mesh.nodes.isApprox(e.coarse.mesh.nodes, 0.0));
  EXPECT_NEAR(e.coarse.mesh.num_nodes() / 2059.0, 1.0, 0.03);
  EXPECT_TRUE(e.coarse.model->stability.ok);
  const LoopResult r = RunClosedLoop(s.loop, e.coarse.setup, *e.world);
  EXPECT_EQ(r.frames.size(), 6u) << r.reason;
  EXPECT_NE(r.status, RunStatus::kError) << r.reason;
  EXPECT_NE(r.status, RunStatus::kUnstable) << r.reason;
  for (const FrameRecord& f : r.frames) EXPECT_TRUE(f.error.allFinite());
  // the error moves toward zero from the start (PA on the scanned model)
  EXPECT_LT(r.frames.back().error.norm(), r.frames.front().error.norm());
}

}  // namespace
}  // namespace softservo

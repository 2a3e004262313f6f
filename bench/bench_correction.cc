// Benchmarks of the correction stages (core/correction) per camera frame: visibility
// (z-buffer at 160 x 120), rigid ICP (10 iterations, forced: tolerances 0) and the whole
// ComputeCorrectionTargets (visibility + ICP + two-way correspondences), on the paper's
// half ellipsoid (100 x 70 x 60 mm) seen from 0.5 m above by the default D435 camera.
//
// Model: the mesh at rest moved by 3 mm and 2 deg (so ICP has work to do). Cloud: the
// ellipsoid's dome z = c sqrt(1 - (x/a)^2 - (y/b)^2) on a 2.1 mm x-y grid, ~5000 points
// (what a camera above sees, evenly spread in the image). Arg = target node count;
// 20000 gives ~3000 visible nodes (a "3k onto 5k" correction).
//
// Counters: visible (model nodes seen), cloud (points), pairs (nodes with a target).
// Run single-core: taskset -c 1 build/bench/bench_correction
#include <benchmark/benchmark.h>

#include <map>
#include <memory>
#include <numbers>
#include <vector>

#include "core/correction/correction.h"
#include "io/gmsh_io.h"

namespace softservo {
namespace {

struct Setup {
  TetMesh mesh;
  Eigen::Matrix3Xd x;      // model positions (moved rest shape)
  Eigen::Matrix3Xd cloud;  // object cloud, world
  Eigen::Isometry3d camera = Eigen::Isometry3d::Identity();
  CameraIntrinsics K;
};

const Setup& GetSetup(int target_nodes) {
  static std::map<int, std::unique_ptr<Setup>> cache;
  auto& slot = cache[target_nodes];
  if (slot) return *slot;
  auto s = std::make_unique<Setup>();
  io::ShapeSpec spec;
  spec.target_nodes = target_nodes;
  s->mesh = io::GenerateMeshCached(spec, "/tmp/softservo-bench-cache");
  Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
  offset.translate(Eigen::Vector3d(0.002, 0.002, 0.001));
  offset.rotate(Eigen::AngleAxisd(2 * std::numbers::pi / 180, Eigen::Vector3d::UnitZ()));
  s->x = offset * s->mesh.nodes;
  const double a = 0.1, b = 0.07, c = 0.06, h = 0.0021;
  std::vector<Eigen::Vector3d> pts;
  for (double y = -b; y <= b; y += h)
    for (double x = -a; x <= a; x += h) {
      const double r2 = (x / a) * (x / a) + (y / b) * (y / b);
      if (r2 < 1) pts.emplace_back(x, y, c * std::sqrt(1 - r2));
    }
  s->cloud.resize(3, static_cast<Eigen::Index>(pts.size()));
  for (size_t k = 0; k < pts.size(); ++k) s->cloud.col(static_cast<Eigen::Index>(k)) = pts[k];
  // 0.5 m above the table, looking down (x right, y down in the image = -y world)
  s->camera.linear().col(0) = Eigen::Vector3d(1, 0, 0);
  s->camera.linear().col(1) = Eigen::Vector3d(0, -1, 0);
  s->camera.linear().col(2) = Eigen::Vector3d(0, 0, -1);
  s->camera.translation() = Eigen::Vector3d(0, 0, 0.5);
  slot = std::move(s);
  return *slot;
}

CorrectionParams TenIterations() {
  CorrectionParams p;
  p.icp.max_iterations = 10;
  p.icp.translation_tolerance = 0;  // never "converged": always 10 iterations
  p.icp.rotation_tolerance = 0;
  return p;
}

void BM_VisibleSurfaceNodes(benchmark::State& state) {
  const Setup& s = GetSetup(static_cast<int>(state.range(0)));
  const CorrectionParams p;
  size_t visible = 0;
  for (auto _ : state) {
    auto v = VisibleSurfaceNodes(s.mesh, s.x, s.camera, s.K, p.depth_tolerance, p.downsample, p.min_facing_cos);
    visible = v.size();
    benchmark::DoNotOptimize(v.data());
  }
  state.counters["visible"] = static_cast<double>(visible);
  state.counters["boundary_tris"] = static_cast<double>(s.mesh.boundary_triangles.size());
}
BENCHMARK(BM_VisibleSurfaceNodes)->Arg(7103)->Arg(20000)->Unit(benchmark::kMillisecond);

void BM_RigidIcp10(benchmark::State& state) {
  const Setup& s = GetSetup(static_cast<int>(state.range(0)));
  const CorrectionParams p = TenIterations();
  const auto visible = VisibleSurfaceNodes(s.mesh, s.x, s.camera, s.K, p.depth_tolerance, p.downsample);
  Eigen::Matrix3Xd source(3, static_cast<Eigen::Index>(visible.size()));
  for (size_t k = 0; k < visible.size(); ++k) source.col(static_cast<Eigen::Index>(k)) = s.x.col(visible[k]);
  int iterations = 0;
  for (auto _ : state) {
    const IcpResult r = RigidIcp(source, s.cloud, p.icp);  // includes the kd-tree build
    iterations = r.iterations;
    benchmark::DoNotOptimize(r.T.data());
  }
  state.counters["visible"] = static_cast<double>(source.cols());
  state.counters["cloud"] = static_cast<double>(s.cloud.cols());
  state.counters["iterations"] = iterations;
}
BENCHMARK(BM_RigidIcp10)->Arg(7103)->Arg(20000)->Unit(benchmark::kMillisecond);

void BM_ComputeCorrectionTargets(benchmark::State& state) {
  const Setup& s = GetSetup(static_cast<int>(state.range(0)));
  CorrectionParams p = TenIterations();
  p.threads = static_cast<int>(state.range(1));
  CorrectionWorkspace ws;
  CorrectionTargets c;
  for (auto _ : state) {
    c = ComputeCorrectionTargets(s.mesh, s.x, s.cloud, s.camera, s.K, p, ws);
    benchmark::DoNotOptimize(c.targets.data());
  }
  if (!c.ok) state.SkipWithError(c.reason.c_str());
  state.counters["visible"] = static_cast<double>(c.num_visible);
  state.counters["cloud"] = static_cast<double>(c.num_cloud_points);
  state.counters["pairs"] = static_cast<double>(c.nodes.size());
  state.counters["icp_rms_mm"] = c.icp_rms * 1e3;
}
// Args: model nodes, threads (CorrectionParams::threads; the same result on 1 and 2)
BENCHMARK(BM_ComputeCorrectionTargets)
    ->Args({7103, 1})
    ->Args({7103, 2})
    ->Args({20000, 1})
    ->Args({20000, 2})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// What the loop runs (default CorrectionParams: ICP warm-started from the last frame's T,
// <= 5 iterations, early stop at 1e-5), frames alternating between the model as above and
// the model moved 0.3 mm further (~10 mm/s at 30 Hz), so that each warm start has work to
// do. Compare with the 30-iteration budget from the identity (warm_start = false, the
// reference; arg 0 below).
void BM_CorrectionTracked(benchmark::State& state) {
  const Setup& s = GetSetup(7103);
  CorrectionParams p;
  p.warm_start = state.range(0) != 0;
  const Eigen::Matrix3Xd moved = s.x.colwise() + Eigen::Vector3d(0.0003, 0, 0);
  CorrectionWorkspace ws;
  CorrectionTargets c;
  int64_t frames = 0, iterations = 0;
  for (auto _ : state) {
    c = ComputeCorrectionTargets(s.mesh, frames % 2 ? moved : s.x, s.cloud, s.camera, s.K, p, ws);
    iterations += c.icp_iterations;
    ++frames;
    benchmark::DoNotOptimize(c.targets.data());
  }
  if (!c.ok) state.SkipWithError(c.reason.c_str());
  state.counters["icp_iterations"] = static_cast<double>(iterations) / static_cast<double>(frames);
  state.counters["pairs"] = static_cast<double>(c.nodes.size());
}
BENCHMARK(BM_CorrectionTracked)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace softservo

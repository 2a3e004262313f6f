// Benchmarks of the virtual camera at 640 x 480 (D435-like intrinsics, default pose):
//   BM_Render:        OffscreenRenderer::Render of a ~15k-triangle half-ellipsoid
//                     surface (semi-axes 100 x 70 x 60 mm, a lat-long grid generated
//                     here) + the table; vertices moved every frame (positions-only
//                     upload), read back colour + depth.
//   BM_SensorModel:   SensorModel::Apply (default noise) on that frame.
//   BM_CaptureTruth:  VirtualCamera::Capture on the default 20k-node truth mesh (Gmsh,
//                     cached in /tmp/softservo-bench-cache): scene update + render +
//                     sensor model (arg 1) or render only (arg 0: SensorNoise::None).
// Run like the program runs (main below sets the same mallopt as softservo_main.cc):
//   taskset -c 1 ./bench/bench_render --benchmark_min_time=2
// llvmpipe rasterises with LP_NUM_THREADS threads (default: all CPUs); the one-core
// figure is LP_NUM_THREADS=0 (rasterisation in the calling thread).
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>

#include "bench/bench_main.h"
#include "render/offscreen_renderer.h"
#include "sim/virtual_camera.h"
#include "io/gmsh_io.h"

namespace softservo {
namespace {

// Half-ellipsoid dome as a lat-long grid: `rings` latitude rings from the pole to the
// equator, `sectors` around: 2 rings sectors - sectors triangles.
render::SceneMesh HalfEllipsoidSurface(int rings, int sectors) {
  render::SceneMesh m;
  m.vertices.resize(3, 1 + rings * sectors);
  m.vertices.col(0) = Eigen::Vector3f(0, 0, 0.06f);
  for (int r = 1; r <= rings; ++r)
    for (int s = 0; s < sectors; ++s) {
      const double th = 0.5 * M_PI * r / rings, ph = 2 * M_PI * s / sectors;
      m.vertices.col(1 + (r - 1) * sectors + s) =
          Eigen::Vector3f(static_cast<float>(0.1 * std::sin(th) * std::cos(ph)),
                          static_cast<float>(0.07 * std::sin(th) * std::sin(ph)), static_cast<float>(0.06 * std::cos(th)));
    }
  auto id = [&](int r, int s) { return 1 + (r - 1) * sectors + (s % sectors); };
  for (int s = 0; s < sectors; ++s) m.triangles.push_back({0, id(1, s), id(1, s + 1)});
  for (int r = 1; r < rings; ++r)
    for (int s = 0; s < sectors; ++s) {
      m.triangles.push_back({id(r, s), id(r + 1, s), id(r + 1, s + 1)});
      m.triangles.push_back({id(r, s), id(r + 1, s + 1), id(r, s + 1)});
    }
  m.color = {0.87f, 0.80f, 0.66f};
  return m;
}

render::Scene BenchScene() {
  render::Scene scene;
  render::SceneMesh table;
  table.vertices.resize(3, 4);
  table.vertices << -1, 1, 1, -1, -1, -1, 1, 1, 0, 0, 0, 0;
  table.triangles = {{0, 1, 2}, {0, 2, 3}};
  table.color = {0.42f, 0.42f, 0.44f};
  scene.meshes.push_back(HalfEllipsoidSurface(62, 122));  // 15006 triangles
  scene.meshes.push_back(table);  // last: early depth tests skip its hidden fragments
  return scene;
}

void BM_Render(benchmark::State& st) {
  render::Scene scene = BenchScene();
  const CameraIntrinsics k;
  render::OffscreenRenderer renderer(k);
  RgbdFrame frame;
  const Eigen::Isometry3d pose = sim::DefaultCameraPose();
  renderer.Render(scene, pose, frame);  // first frame: buffers, shader JIT
  const Eigen::Matrix3Xf rest = scene.meshes[0].vertices;
  int64_t i = 0;
  for (auto _ : st) {
    // a small deformation every frame, so positions really change
    const float s = 1.0f + 0.01f * static_cast<float>(i++ % 7);
    scene.meshes[0].vertices = rest;
    scene.meshes[0].vertices.row(2) *= s;
    renderer.Render(scene, pose, frame);
    benchmark::DoNotOptimize(frame.depth_m.data());
  }
  st.counters["triangles"] = static_cast<double>(scene.meshes[0].triangles.size());
}
BENCHMARK(BM_Render)->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

// arg: 0 everything (default noise), 1 depth noise + quantisation only, 2 masks only,
// 3 colour noise only, 4 nothing (SensorNoise::None), 4 nothing (SensorNoise::None)
void BM_SensorModel(benchmark::State& st) {
  render::Scene scene = BenchScene();
  render::OffscreenRenderer renderer(CameraIntrinsics{});
  RgbdFrame ideal, noisy;
  renderer.Render(scene, sim::DefaultCameraPose(), ideal);
  sim::SensorNoise noise;
  if (st.range(0) != 0) {
    const sim::SensorNoise d = noise;
    noise = sim::SensorNoise::None();
    if (st.range(0) == 1) noise.depth_noise_per_m = d.depth_noise_per_m, noise.depth_quantum_m = d.depth_quantum_m;
    if (st.range(0) == 2) noise.max_view_angle_deg = d.max_view_angle_deg, noise.edge_jump_m = d.edge_jump_m;
    if (st.range(0) == 3) noise.color_noise = d.color_noise;
  }
  const sim::SensorModel model{noise};
  uint64_t seed = 1;
  for (auto _ : st) {
    model.Apply(ideal, renderer.ViewCosine(), seed++, noisy);
    benchmark::DoNotOptimize(noisy.depth_m.data());
  }
}
BENCHMARK(BM_SensorModel)->DenseRange(0, 4)->Unit(benchmark::kMillisecond)->UseRealTime();

struct Truth {
  TetMesh mesh;
  Eigen::Vector3d feature, tip;
};
const Truth& GetTruth() {
  static std::unique_ptr<Truth> t;
  if (t) return *t;
  t = std::make_unique<Truth>();
  io::ShapeSpec spec;
  spec.target_nodes = 20000;
  t->mesh = io::GenerateMeshCached(spec, "/tmp/softservo-bench-cache");
  t->feature = Eigen::Vector3d(-0.05, 0.0, 0.06 * std::sqrt(1 - 0.25));
  t->tip = Eigen::Vector3d(0.055, 0.0, 0.06 * std::sqrt(1 - 0.55 * 0.55));
  return *t;
}

void BM_CaptureTruth(benchmark::State& st) {
  const Truth& truth = GetTruth();
  const sim::SensorNoise noise = st.range(0) ? sim::SensorNoise{} : sim::SensorNoise::None();
  sim::VirtualCamera camera(CameraIntrinsics{}, sim::DefaultCameraPose(), noise, 1, truth.mesh, truth.mesh.nodes,
                            truth.feature);
  Eigen::Matrix3Xd x = truth.mesh.nodes;
  camera.Capture(x, truth.tip, Eigen::Vector3d::UnitZ(), 0);
  int64_t i = 0;
  for (auto _ : st) {
    x.row(0).array() += (i++ % 2 ? 1e-4 : -1e-4);
    const RgbdFrame& f = camera.Capture(x, truth.tip, Eigen::Vector3d::UnitZ(), i / 30.0);
    benchmark::DoNotOptimize(f.depth_m.data());
  }
  st.counters["triangles"] = static_cast<double>(camera.scene().meshes[sim::VirtualCamera::kObjectMesh].triangles.size());
  st.counters["nodes"] = truth.mesh.num_nodes();
}
BENCHMARK(BM_CaptureTruth)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

}  // namespace
}  // namespace softservo

int main(int argc, char** argv) { return SoftservoBenchMain(argc, argv); }

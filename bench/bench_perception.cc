// Perception of one 640 x 480 analytic RGB-D frame (tests/support/rgbd_scene.h: table,
// half ellipsoid 100 x 70 x 60 mm, marker, stick; D435-like noise). Per-stage times are
// reported as counters (ms per frame, from the clock injected into Process).
//   taskset -c 1 ./bench/bench_perception --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include <ctime>
#include <map>
#include <random>

#include "core/perception/perception.h"
#include "tests/support/rgbd_scene.h"

namespace {

using softservo::testing::RenderScene;
using softservo::testing::SyntheticScene;

struct Fixture {
  SyntheticScene scene;
  softservo::RgbdFrame frame;
  softservo::StickHint hint;
  Fixture() {
    scene.Place();
    scene.depth_noise_k = 0.006;
    scene.quantize_mm = true;
    scene.colour_noise = 4.0;
    std::mt19937_64 rng(1);
    frame = RenderScene(scene, &rng);
    const Eigen::Isometry3d T_cam_world = scene.T_world_cam.inverse();
    hint.valid = true;
    hint.tip_cam = T_cam_world * scene.stick_tip_world;
    hint.direction_cam = T_cam_world.linear() * scene.stick_direction_world;
    hint.radius = scene.stick_radius;
  }
};

// this thread's CPU time [s]: the machine is shared, wall time would count other jobs
double Now() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

void RunProcess(benchmark::State& state, softservo::PerceptionConfig config) {
  static const Fixture fixture;
  softservo::Perception perception(fixture.scene.intrinsics, config);
  std::map<std::string, double> sum_ms;
  int64_t frames = 0;
  bool valid = true;
  for (auto _ : state) {
    softservo::PerceptionResult r = perception.Process(fixture.frame, fixture.hint, Now);
    valid = valid && r.valid;
    for (const auto& [stage, ms] : r.stage_ms) sum_ms[stage] += ms;
    state.counters["hull_vertices"] = r.table_hull_vertices;
    state.counters["object_points"] = static_cast<double>(r.object_cam.cols());
    ++frames;
    benchmark::DoNotOptimize(r);
  }
  if (!valid) state.SkipWithError("a frame was invalid");
  for (const auto& [stage, ms] : sum_ms) {
    state.counters[stage + "_ms"] = benchmark::Counter(ms / static_cast<double>(frames));
  }
}

void BM_Process(benchmark::State& state) { RunProcess(state, {}); }
BENCHMARK(BM_Process)->Unit(benchmark::kMillisecond);

// RANSAC on every 4th pixel instead of every 8th
void BM_ProcessSubsample4(benchmark::State& state) {
  softservo::PerceptionConfig config;
  config.plane_subsample = 4;
  RunProcess(state, config);
}
BENCHMARK(BM_ProcessSubsample4)->Unit(benchmark::kMillisecond);

// marker searched in the whole image every frame (no tracking window)
void BM_ProcessFullImageMarker(benchmark::State& state) {
  softservo::PerceptionConfig config;
  config.marker_search_radius_px = 0;
  RunProcess(state, config);
}
BENCHMARK(BM_ProcessFullImageMarker)->Unit(benchmark::kMillisecond);

// every frame from scratch (RANSAC each frame: the reference of the tracked plane)
void BM_ProcessFromScratch(benchmark::State& state) {
  softservo::PerceptionConfig config;
  config.plane_tracking = false;
  RunProcess(state, config);
}
BENCHMARK(BM_ProcessFromScratch)->Unit(benchmark::kMillisecond);

// what the simulated camera loop runs (sim/experiment.cc AttachCamera): 3 mm voxels
void BM_ProcessLoopConfig(benchmark::State& state) {
  softservo::PerceptionConfig config;
  config.voxel_leaf_m = 0.003;
  config.object_min_points = 1000;
  RunProcess(state, config);
}
BENCHMARK(BM_ProcessLoopConfig)->Unit(benchmark::kMillisecond);

void BM_ProcessVoxel4mm(benchmark::State& state) {
  softservo::PerceptionConfig config;
  config.voxel_leaf_m = 0.004;
  RunProcess(state, config);
}
BENCHMARK(BM_ProcessVoxel4mm)->Unit(benchmark::kMillisecond);

}  // namespace

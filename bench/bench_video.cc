// video.mp4 (softservo run --video): composing one 1280 x 480 frame (colour + overlays +
// depth colour map) and composing + encoding it (cv::VideoWriter, avc1 through FFmpeg's
// libx264), on analytic 640 x 480 frames of the half ellipsoid (tests/support/rgbd_scene.h)
// with the default sensor noise (colour std 2 levels, depth 1.5 mm at 0.5 m, 1 mm steps):
// fresh noise every frame, as the encoder meets it in a run. Counters: bytes per frame.
//   taskset -c 1 ./bench/bench_video --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>
#include <vector>

#include "tests/support/rgbd_scene.h"
#include "tools/video_writer.h"

namespace {

using softservo::testing::RenderScene;
using softservo::testing::SyntheticScene;

struct Frames {
  std::vector<softservo::RgbdFrame> frames;  // 16 noise draws of the same scene
  softservo::VideoOverlay overlay;
  Frames() {
    SyntheticScene scene;
    scene.Place();
    scene.depth_noise_k = 0.006;
    scene.quantize_mm = true;
    scene.colour_noise = 2.0;
    std::mt19937_64 rng(1);
    for (int k = 0; k < 16; ++k) frames.push_back(RenderScene(scene, &rng));
    const Eigen::Vector2d marker = scene.intrinsics.Project(scene.T_world_cam.inverse() * scene.marker_world);
    overlay.title = "bench";
    overlay.marker_found = true;
    overlay.marker_px = marker;
    overlay.desired_px = marker + Eigen::Vector2d(25, -12);
    overlay.error_mm = 12.3;
    overlay.force_n = 1.2;
  }
};

const Frames& GetFrames() {
  static const Frames f;
  return f;
}

void BM_ComposeVideoFrame(benchmark::State& state) {
  const Frames& f = GetFrames();
  softservo::VideoImage image;
  size_t k = 0;
  for (auto _ : state) {
    softservo::VideoOverlay o = f.overlay;
    o.t_s = k / 30.0;
    softservo::ComposeVideoFrame(f.frames[k++ % f.frames.size()], o, image);
    benchmark::DoNotOptimize(image.bgr.data());
  }
}
BENCHMARK(BM_ComposeVideoFrame)->Unit(benchmark::kMillisecond);

// Compose + encode; the file is finished (Close) inside the timing, so the encoder's
// buffered frames are paid for too.
void BM_VideoWriterAddFrame(benchmark::State& state) {
  const Frames& f = GetFrames();
  const std::string path = (std::filesystem::temp_directory_path() / "bench_video.mp4").string();
  const softservo::RgbdFrame& first = f.frames[0];
  int64_t frames = 0;
  double bytes = 0;
  for (auto _ : state) {
    // one 30-frame (1 s) video per iteration block: open outside the frame timing
    state.PauseTiming();
    softservo::VideoWriter writer(path, first.width, first.height, 30.0);
    state.ResumeTiming();
    for (int k = 0; k < 30; ++k) {
      softservo::VideoOverlay o = f.overlay;
      o.t_s = k / 30.0;
      writer.AddFrame(f.frames[k % f.frames.size()], o);
    }
    writer.Close();
    state.PauseTiming();
    bytes += static_cast<double>(std::filesystem::file_size(path));
    frames += 30;
    state.ResumeTiming();
  }
  std::filesystem::remove(path);
  state.SetItemsProcessed(frames);
  // CPU seconds per frame, all threads (the iteration covers 30 frames)
  state.counters["s_per_frame"] = benchmark::Counter(static_cast<double>(frames),
                                                     benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["bytes_per_frame"] = frames > 0 ? bytes / frames : 0.0;
}
// CPU column: the whole process (the encoder runs its own threads).
BENCHMARK(BM_VideoWriterAddFrame)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime();

}  // namespace

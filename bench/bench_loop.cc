// The whole simulated closed-loop frame (docs/performance.md#frame): the paper's L-F case with
// PA, default coarse model (7103 nodes), oracle or camera sensing, a 4000- or
// 20000-node truth. Each iteration builds the experiment (not timed: meshing from the
// cache, the truth's settling), then runs 90 frames (3 s of simulated time; the first static gamma solves are cold) of the loop:
// truth, render, perception, correction, static gamma, propagation, control; delay 1
// (/loop/command_delay_frames) runs the truth's advance and the next render beside the
// controller on two threads.
//   ms_per_frame      wall time per frame (the loop's own stages only)
//   realtime_factor   simulated time / wall time (>= 1: as fast as real time)
//   <stage>_ms        the loop's per-stage profile (summary.json's profile_ms)
//   controller_mean_ms, controller_max_ms
//                     the controller's share of a frame, mean and worst (summary.json's
//                     controller_frame_ms: perception, correction, propagation, static_gamma,
//                     control, model - what a rig runs), over the last iteration's frames
// Run on one core with `taskset -c 1 build/bench/bench_loop`, on both without taskset;
// the mesh cache of `softservo run` (DefaultCacheDir) keeps the meshes between runs.
#include <benchmark/benchmark.h>

#include <chrono>
#include <string>

#include "bench/bench_main.h"
#include "io/json_reader.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void RunLoopFrames(benchmark::State& state, bool camera, int truth_nodes, int delay, int seconds) {
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/L-F-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  io::ApplyOverrides(doc, {"/sensing=" + std::string(camera ? "camera" : "oracle"),
                           "/truth/nodes=" + std::to_string(truth_nodes), "/loop/duration_s=" + std::to_string(seconds),
                           "/loop/command_delay_frames=" + std::to_string(delay),
                           "/loop/stop_when_converged=false"});
  Scenario scenario = ParseScenario(doc, file, nullptr);
  scenario.loop.threads = AvailableCpus();  // as `softservo run` (taskset -c 1: one)
  int frames = 0;
  double wall = 0;
  LoopResult last;
  for (auto _ : state) {
    state.PauseTiming();
    SimulatedRun exp = BuildSimulatedRun(scenario, DefaultCacheDir());
    state.ResumeTiming();
    const double t0 = Now();
    last = RunClosedLoop(scenario.loop, exp.coarse.setup, *exp.world, Now, {});
    wall += Now() - t0;
    frames += static_cast<int>(last.frames.size());
    state.PauseTiming();  // the experiment's destruction is not a frame either
    exp = SimulatedRun{};
    state.ResumeTiming();
  }
  if (frames == 0) {
    state.SkipWithError(("no frame ran: " + last.reason).c_str());
    return;
  }
  state.counters["threads"] = scenario.loop.threads;
  state.counters["ms_per_frame"] = 1e3 * wall / frames;
  state.counters["realtime_factor"] = frames * scenario.loop.frame_dt / wall;
  for (const auto& [stage, ms] : last.profile_ms) state.counters[stage + "_ms"] = ms;
  state.counters["controller_mean_ms"] = last.controller_frame_ms.mean;
  state.counters["controller_max_ms"] = last.controller_frame_ms.max;
  state.SetItemsProcessed(frames);
}

void BM_ClosedLoopFrame(benchmark::State& state) {
  RunLoopFrames(state, state.range(0) != 0, static_cast<int>(state.range(1)), static_cast<int>(state.range(2)), 3);
}
BENCHMARK(BM_ClosedLoopFrame)
    ->ArgNames({"camera", "truth_nodes", "delay"})
    ->Args({0, 4000, 0})
    ->Args({0, 4000, 1})
    ->Args({0, 20000, 0})
    ->Args({0, 20000, 1})
    ->Args({1, 4000, 0})
    ->Args({1, 4000, 1})
    ->Args({1, 20000, 0})
    ->Args({1, 20000, 1})
    ->Iterations(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The same loop for instruction counts (valgrind --tool=callgrind, ~50x slower): L-F
// through the camera, truth 4000 nodes, delay 0, one iteration of 30 frames (1 s). The
// controller's stages per frame are the inclusive counts of CameraSensing::Observe,
// ComputeCorrectionTargets, ContinueStaticGammaCg + BeginStaticGammaCg and AdvanceFrame
// (its calls from RunFrame), divided by the frames (docs/performance.md#frame-ir).
void BM_ClosedLoopFrameShort(benchmark::State& state) { RunLoopFrames(state, true, 4000, 0, 1); }
BENCHMARK(BM_ClosedLoopFrameShort)->Iterations(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// The truth alone (SimWorld::Act): 60 frames of a tool moving at 30 mm/s, turning every
// 20 frames, from the settled L-F truth; integrator 0 = explicit (the reference), 1 =
// implicit (backward Euler, CG tolerance 10^-tol_exp). truth_ms = wall per frame.
void BM_TruthFrame(benchmark::State& state) {
  const bool implicit = state.range(0) != 0;
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/L-F-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  io::ApplyOverrides(doc, {"/truth/nodes=" + std::to_string(state.range(1)),
                           "/truth/integrator=" + std::string(implicit ? "implicit" : "explicit"),
                           "/truth/implicit_tolerance=1e-" + std::to_string(state.range(2))});
  Scenario scenario = ParseScenario(doc, file, nullptr);
  scenario.loop.threads = AvailableCpus();
  SimulatedRun exp = BuildSimulatedRun(scenario, DefaultCacheDir());
  exp.world->SetThreads(scenario.loop.threads);
  const Eigen::Vector3d dirs[3] = {{0.03, 0, 0}, {0, 0.03, 0}, {-0.02, 0, -0.02}};
  int frames = 0;
  double wall = 0;
  for (auto _ : state) {
    const double t0 = Now();
    for (int b = 0; b < 60; ++b) exp.world->Act(dirs[(frames + b) / 20 % 3], scenario.loop.frame_dt);
    wall += Now() - t0;
    frames += 60;
  }
  state.counters["threads"] = scenario.loop.threads;
  state.counters["truth_ms"] = 1e3 * wall / frames;
  if (const sim::ImplicitTruth* be = exp.world->implicit_truth())
    state.counters["cg_per_step"] = static_cast<double>(be->stats().cg_iterations) / be->stats().steps;
}
BENCHMARK(BM_TruthFrame)
    ->ArgNames({"implicit", "truth_nodes", "tol_exp"})
    ->Args({0, 20000, 4})
    ->Args({1, 20000, 4})
    ->Args({1, 20000, 2})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace softservo

int main(int argc, char** argv) { return SoftservoBenchMain(argc, argv); }

// Benchmarks of the MSM substep, the frame propagation (gamma, ^ind r) and the frame
// advance on the paper's coarse model (half-ellipsoid, 7103 / 2059 nodes, MsmParams
// defaults: K = diag(30, 10, 30), D = 0.35, dt = 1/600, table on, no weight).
//
// Setup: nodes with x < -0.085 fixed, one manipulated boundary node nearest to
// (0.055, 0, z on the dome). The start state is mid-motion: three ramp frames with a
// few mm of displacement, so velocities are nonzero and, in PropagateFrame, the gamma
// front covers many nodes.
//
// Counters:
//   ns_per_spring  time / (iterations * springs * substeps), ns
//   us_per_substep time / (iterations * substeps), us
//   flops          useful flops / s using the per-spring + per-node counts below
//
// Flop counts (adds, subs, muls, divs, sqrts each 1; compares not counted):
//   StepMsm per spring:  d 3, |d|^2 5, sqrt 1, alpha 2 (sub, div), f 6, scatter 6 = 23
//   StepMsm per node:    damping+weight 6, integrate v 9, x 6, divergence 9 = 30
//   gamma tangent per spring (J (g_b - g_a) on 3 columns, scatter to a and b):
//     per column: g 3, dot 5 + scale 1, r = k (c1 g + d dg) 3 x 4, scatter 6 = 27;
//     x 3 = 81, + c1/c2 coefficients 5 (fast path; reference: 6 with 1/len) = 86
//   gamma per node: integrate 9 x 5 = 45 (plus table where pressing, ignored)
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/propagation_detail.h"
#include "core/model/static_gamma.h"
#include "tests/support/model_oracles.h"
#include "io/gmsh_io.h"

namespace softservo {
namespace {

constexpr double kFlopsPerSpringStep = 23;
constexpr double kFlopsPerNodeStep = 30;
constexpr double kFlopsPerSpringTangent = 86;
constexpr double kFlopsPerNodeTangent = 45;

struct Setup {
  TetMesh mesh;
  MsmModel model;
  MsmState mid;           // mid-motion state
  EmbeddedPoint feature;  // a point a few hops from the manipulated node
  int manipulated = -1;
};

int NearestBoundaryNode(const TetMesh& mesh, const Eigen::Vector3d& p) {
  int best = -1;
  double best_d = std::numeric_limits<double>::infinity();
  for (int i : mesh.boundary_nodes) {
    const double d = (mesh.nodes.col(i) - p).squaredNorm();
    if (d < best_d) best_d = d, best = i;
  }
  return best;
}

const Setup& GetSetup(int target_nodes) {
  static std::map<int, std::unique_ptr<Setup>> cache;
  auto& slot = cache[target_nodes];
  if (slot) return *slot;
  auto s = std::make_unique<Setup>();
  io::ShapeSpec spec;
  spec.shape = "half-ellipsoid";
  spec.target_nodes = target_nodes;
  s->mesh = io::GenerateMeshCached(spec, "/tmp/softservo-bench-cache");
  const Eigen::Vector3d size = io::DefaultShapeSize(spec.shape);  // semi-axes a, b, c
  const double x_top = 0.055;
  const double z_top = size.z() * std::sqrt(std::max(0.0, 1.0 - (x_top / size.x()) * (x_top / size.x())));
  s->manipulated = NearestBoundaryNode(s->mesh, Eigen::Vector3d(x_top, 0.0, z_top));
  MsmParams p;  // the paper's coarse model, defaults
  s->model = BuildMsmModel(s->mesh, p, NodesBelow(s->mesh.nodes, 0, -0.085), {s->manipulated});
  // mid-motion: three ramp frames of a few mm
  s->mid = MakeRestState(s->model);
  PropagationState scratch(s->model);
  Eigen::Matrix3Xd d(3, 1);
  d.col(0) = Eigen::Vector3d(-0.003, 0.001, -0.002);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  for (int f = 0; f < 3; ++f)
    if (!AdvanceFrame(s->model, s->mid, d, frame, scratch)) throw std::runtime_error("setup faulted");
  // feature: nearest boundary node to a point 1.5 cm from the manipulated node
  const Eigen::Vector3d fp = s->mesh.nodes.col(s->manipulated) + Eigen::Vector3d(-0.015, 0.0, 0.0);
  const int f0 = NearestBoundaryNode(s->mesh, fp);
  s->feature.nodes = {f0, f0, f0};
  s->feature.weights = Eigen::Vector3d(1.0, 0.0, 0.0);
  slot = std::move(s);
  return *slot;
}

double Min(const std::vector<double>& v) { return *std::min_element(v.begin(), v.end()); }

void SetCounters(benchmark::State& st, const MsmModel& m, int substeps, double flops_per_iter) {
  const double springs = static_cast<double>(m.num_springs) * substeps;
  st.counters["ns_per_spring"] =
      benchmark::Counter(springs * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  st.counters["us_per_substep"] =
      benchmark::Counter(substeps * 1e-6, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  st.counters["flops"] = benchmark::Counter(flops_per_iter, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["springs"] = m.num_springs;
  st.counters["nodes"] = m.num_nodes;
}

void BM_MsmSubstep(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  MsmState state = s.mid;
  MsmScratch scratch(s.model);
  int64_t since_reset = 0;
  for (auto _ : st) {
    if (++since_reset == 6000) {  // 10 s of model time: restart mid-motion (rare, cheap)
      state = s.mid;
      since_reset = 0;
    }
    if (!StepMsm(s.model, state, nullptr, nullptr, scratch)) st.SkipWithError("fault");
    benchmark::DoNotOptimize(state.x.data());
    benchmark::ClobberMemory();
  }
  SetCounters(st, s.model, 1, kFlopsPerSpringStep * s.model.num_springs + kFlopsPerNodeStep * s.model.num_nodes);
}
BENCHMARK(BM_MsmSubstep)->Arg(7103)->Arg(2059)->Unit(benchmark::kMicrosecond)->ComputeStatistics("min", Min);

// gamma work is front-limited: count only the springs / nodes the front reached
double PropagateFlops(const Setup& s, const FrameSpec& frame, bool front_limited) {
  const PropagationState state(s.model);
  const detail::PropagationPlan& scratch = state.plan();
  double flops = 0;
  for (int k = 0; k < frame.substeps; ++k) {
    int springs = 0, nodes = 0;
    for (int sp = 0; sp < s.model.num_springs; ++sp) springs += !front_limited || scratch.spring_hop[sp] <= k;
    for (int i = 0; i < s.model.num_nodes; ++i)
      nodes += (!front_limited || scratch.hop[i] <= k + 1) && s.model.kind[i] == NodeKind::kFree;
    flops += kFlopsPerSpringStep * s.model.num_springs + kFlopsPerNodeStep * s.model.num_nodes +
             kFlopsPerSpringTangent * springs + kFlopsPerNodeTangent * nodes;
  }
  return flops;
}

template <bool kReference>
void BM_Propagate(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  FrameSpec frame;
  frame.substeps = 20;
  frame.profile = ManipulationProfile::kStep;
  PropagationState scratch(s.model);
  for (auto _ : st) {
    const Propagation p = kReference ? testing::PropagateFrameReference(s.model, s.mid, s.feature, frame, scratch)
                                     : PropagateFrame(s.model, s.mid, s.feature, frame, PropagationMode::kFrame, scratch);
    if (p.fault) st.SkipWithError("fault");
    benchmark::DoNotOptimize(p);
  }
  SetCounters(st, s.model, frame.substeps, PropagateFlops(s, frame, !kReference));
  // share of the 20 x num_springs spring tangents the front-limited pass computes
  double front = 0;
  for (int k = 0; k < frame.substeps; ++k)
    for (int sp = 0; sp < s.model.num_springs; ++sp) front += scratch.plan().spring_hop[sp] <= k;
  st.counters["front_share"] = front / (static_cast<double>(frame.substeps) * s.model.num_springs);
  st.counters["ms_per_frame"] =
      benchmark::Counter(1e-3, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
void BM_PropagateFrame(benchmark::State& st) { BM_Propagate<false>(st); }
void BM_PropagateFrameReference(benchmark::State& st) { BM_Propagate<true>(st); }
BENCHMARK(BM_PropagateFrame)->Arg(7103)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", Min);
BENCHMARK(BM_PropagateFrameReference)->Arg(7103)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", Min);

// AdvanceFrame's StepMsm loop (the plain kernel; what production runs without AVX2).
void BM_AdvanceFrame(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  FrameSpec frame;  // 20 substeps
  frame.profile = ManipulationProfile::kRamp;
  MsmState state = s.mid;
  MsmScratch scratch(s.model);
  Eigen::Matrix3Xd d(3, 1);
  int64_t frames = 0;
  for (auto _ : st) {
    // back and forth by 2 mm so the state stays bounded
    d.col(0) = ((frames++ & 1) ? -1.0 : 1.0) * Eigen::Vector3d(0.002, 0.0, -0.001);
    if (!testing::AdvanceFrameByStepMsm(s.model, state, d, frame, scratch)) st.SkipWithError("fault");
    benchmark::DoNotOptimize(state.x.data());
  }
  SetCounters(st, s.model, frame.substeps,
              frame.substeps * (kFlopsPerSpringStep * s.model.num_springs + kFlopsPerNodeStep * s.model.num_nodes));
  st.counters["ms_per_frame"] =
      benchmark::Counter(1e-3, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_AdvanceFrame)->Arg(7103)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", Min);

// The same frames through AdvanceFrame (the packed AVX2 path, same bits).
void BM_AdvanceFramePacked(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  FrameSpec frame;  // 20 substeps
  frame.profile = ManipulationProfile::kRamp;
  MsmState state = s.mid;
  PropagationState scratch(s.model);
  Eigen::Matrix3Xd d(3, 1);
  int64_t frames = 0;
  for (auto _ : st) {
    d.col(0) = ((frames++ & 1) ? -1.0 : 1.0) * Eigen::Vector3d(0.002, 0.0, -0.001);
    if (!AdvanceFrame(s.model, state, d, frame, scratch)) st.SkipWithError("fault");
    benchmark::DoNotOptimize(state.x.data());
  }
  SetCounters(st, s.model, frame.substeps,
              frame.substeps * (kFlopsPerSpringStep * s.model.num_springs + kFlopsPerNodeStep * s.model.num_nodes));
  st.counters["ms_per_frame"] =
      benchmark::Counter(1e-3, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_AdvanceFramePacked)->Arg(7103)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", Min);

// The drift alone (the loop with gamma = static): PropagateFrame's ^ind x without the tangent.
void BM_PropagateDrift(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  FrameSpec frame;
  frame.substeps = 20;
  frame.profile = ManipulationProfile::kStep;
  PropagationState scratch(s.model);
  for (auto _ : st) {
    const Propagation p = PropagateFrame(s.model, s.mid, s.feature, frame, PropagationMode::kDrift, scratch);
    if (p.fault) st.SkipWithError("fault");
    benchmark::DoNotOptimize(p);
  }
  st.counters["ms_per_frame"] =
      benchmark::Counter(1e-3, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_PropagateDrift)->Arg(7103)->Unit(benchmark::kMillisecond)->ComputeStatistics("min", Min);

// gamma^inf by CG as the loop re-solves it (tol 1e-4): warm-started from
// the solution 5 frames (3 mm of tool motion) earlier. Args: nodes, threads, setup only
// (1: a tolerance met at the start, so the time is the solve's setup: S per spring, the
// preconditioner, the pass's layout).
//   iterations     CG iterations of the solve (the worst column)
//   us_per_iter    time / iterations (one pass over the springs for the three columns)
void BM_StaticGammaCgWarm(benchmark::State& st) {
  const Setup& s = GetSetup(static_cast<int>(st.range(0)));
  const int threads = static_cast<int>(st.range(1));
  const double tol = st.range(2) ? 1e9 : 1e-4;  // 1e9: no iteration (the solve's setup alone)
  StaticGammaSolver before;
  if (!SolveStaticGammaCg(s.model, s.mid.x, before, 1e-4, 1500, 1)) st.SkipWithError("cold solve failed");
  MsmState later = s.mid;
  PropagationState advance(s.model);
  Eigen::Matrix3Xd d(3, 1);
  d.col(0) = Eigen::Vector3d(-0.0006, 0.0002, -0.0004);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  for (int f = 0; f < 5; ++f)
    if (!AdvanceFrame(s.model, later, d, frame, advance)) st.SkipWithError("setup faulted");
  int iterations = 0;
  StaticGammaSolver solver;  // its workspace (and second thread) kept, as in the loop
  for (auto _ : st) {
    st.PauseTiming();
    solver = before;  // the warm start (the assignment keeps the workspace)
    st.ResumeTiming();
    if (!SolveStaticGammaCg(s.model, later.x, solver, tol, 1500, threads)) st.SkipWithError("solve failed");
    iterations = solver.last_iterations;
    benchmark::DoNotOptimize(solver.gamma.data());
  }
  st.counters["iterations"] = iterations;
  st.counters["us_per_iter"] = benchmark::Counter(
      std::max(iterations, 1) * 1e-6, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_StaticGammaCgWarm)->Args({7103, 1, 0})->Args({7103, 2, 0})->Args({7103, 1, 1})->Args({7103, 2, 1})->Unit(benchmark::kMillisecond)->UseRealTime()->ComputeStatistics("min", Min);

}  // namespace
}  // namespace softservo

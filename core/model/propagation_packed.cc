// The packed AVX2 paths of PropagateFrame and AdvanceFrame: the arithmetic of the plain
// two-pass path (ComputeForces + IntegrateStep for ^ind x, AddSpringTangents + the
// tangent integration for gamma; propagation.h, propagation.cc), reorganised, and
// bit-identical to it on x, v and gamma (tests/core/msm_fast_test.cc
// PackedPropagation.*, PackedAdvance.*).
//
// Why it is faster:
//  - one pass over the springs per substep computes the spring force (2) and, for the
//    springs in the gamma front, the tangent J (gamma_b - gamma_a) of (12) together:
//    d = x_b - x_a, |d| and alpha = (|d| - l0)/|d| are formed once and the tangent
//    takes c1 = alpha and 1/|d| = (1 - alpha)/l0 from registers instead of memory;
//  - one pass over the nodes per substep does what four passes did: the table tangent
//    (at x^k), the tangent integration, the position integration with the fault
//    checks, and the external forces (weight, damping, f_c, table) of the next
//    substep at x^{k+1}, v^{k+1};
//  - node vectors are padded to (x, y, z, 0) and gamma to three padded columns, so a
//    gather or scatter is one aligned 32-byte load/store, and four springs are
//    transposed into lanes with 7-8 shuffles instead of scalar gathers;
//  - a uniform K (every spring the same, the paper's coarse model) is broadcast,
//    which removes 24 bytes per spring from the stream.
//
// Why it is bit-identical: no FMA can be formed (target "avx2" only, -ffp-contract=off;
// vsqrtpd / vdivpd are correctly rounded), every lane computes exactly the expression
// of the scalar code in the same order (spring_kernel.h lists them), and every
// accumulated element (f_i, gamma_s,i) receives its spring terms in spring index
// order, as in the plain loop "f_a += f_s; f_b -= f_s for s = 0 .. num_springs-1":
// node a's running sum is held in a register over a run of springs with the same a
// and written back before any other spring could touch it (b != a within a spring).
// Padding lanes are 0 and stay 0 (0 - d*0 = 0, 0 + 0 = 0), so a full-width update of
// a node never changes another node's value. The per-node updates are independent of
// one another, so doing them in one pass instead of four changes no bits. The signed
// zeros are preserved too because the front limit is the same: the tangent is
// computed and scattered only for springs with hop <= k at substep k (four springs at
// a time, the lanes outside the front masked out of the scatter), and nodes with hop
// <= k + 1 are integrated, as in the two-pass path.
//
// The spring pass (force (2) and tangent (12)) is the fast path of
// core/model/spring_kernel.h; this file holds the node pass and the frame loops.
//
// Faults are not handled here: on a zero-length spring or a non-finite / diverging
// node the frame is abandoned (state.ind / gamma untouched) and PropagateFrame
// reruns it with the two-pass path, which records the fault exactly as before.
//
// The state is copied into the packed layout at the start of a frame and out of it at
// the end: MsmState (x, v) and gamma stay 3 (9) doubles per node for their readers
// (the loop, the correction, the sensing); the copies move no bits.
#include "core/model/propagation_detail.h"
#include "core/model/spring_kernel.h"
#include "core/util/cpu.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define SOFTSERVO_PACKED_AVX2 1
#define SOFTSERVO_TARGET_AVX2 __attribute__((target("avx2")))
#endif

namespace softservo::detail {

#if defined(SOFTSERVO_PACKED_AVX2)
namespace {

// Constants of the node pass, hoisted out of the model.
struct NodeConstants {
  bool table;
  double table_z, table_stiffness;  // [m], [N/m]
  double dt, r2;                     // [s], divergence radius^2 [m^2]
  explicit NodeConstants(const MsmModel& m)
      : table(m.table),
        table_z(m.table_z),
        table_stiffness(m.table_stiffness),
        dt(m.dt),
        r2(m.divergence_radius * m.divergence_radius) {}
};

// External forces at (x, v) into f, per element as ExternalForces in msm.cc:
//   f = w - D v;  f = f + f_c;  pen = table_z - x_z;  if (pen > 0) f_z += k_table pen
// (uniform weight: W points to node 0's, read for every node.)
template <bool kFc>
SOFTSERVO_TARGET_AVX2 inline void NodeExternalForce(const NodeConstants& nc, int i, const double* __restrict x,
                                                    const __m256d v, const __m256d vd, const double* __restrict W,
                                                    int w_stride, const double* __restrict FC, double* __restrict f) {
  const __m256d w = _mm256_load_pd(W + w_stride * i);
  __m256d fi = _mm256_sub_pd(w, _mm256_mul_pd(vd, v));
  if (kFc) fi = _mm256_add_pd(fi, _mm256_load_pd(FC + 4 * i));
  _mm256_store_pd(f, fi);
  if (nc.table) {
    const double pen = nc.table_z - x[2];
    if (pen > 0) f[2] += nc.table_stiffness * pen;
  }
}

// One pass over the nodes closing substep k (two-pass path: the table tangent and the
// tangent integration in PropagateFrame, IntegrateStep in msm.cc), per node i:
//   if hop_i <= node_lim:  gamma_s,z -= k_table gamma_z  if pressing at x^k,
//                          Gv += ((dt (gamma_s - D Gv)) / m);  gamma += dt Gv  (free i),
//                          gamma_s = 0 (ready for the next substep)
//   if free:               v += (dt f) / m;  x += dt v;  fault checks
//   f = external forces at x^{k+1}, v^{k+1} (the next substep's start)
// ("/ m" is "* inv_mass" everywhere.) Fault checks: IntegrateStep faults when v is not
// finite, dist2 = |x - rest|^2 is not finite or dist2 > r^2. With x^k finite (it was
// checked, or dist2 at the start would not be), a non-finite v makes x^{k+1} and dist2
// non-finite, so "dist2 < inf and dist2 <= r^2" (false for NaN) is the same test.
// Returns false on a fault.
template <bool kFc, bool kTangent>
SOFTSERVO_TARGET_AVX2 bool NodePassT(const MsmModel& m, const int32_t* __restrict hop, int32_t node_lim,
                                     const PropagationPlan& plan, PropagationBuffers& p, const double* __restrict FC,
                                     int begin, int end) {
  const NodeConstants nc(m);
  double* __restrict X = p.xf.data();
  double* __restrict V = p.v.data();
  double* __restrict F = p.xf.data() + 4;
  double* __restrict G = p.g.data();
  double* __restrict GV = p.gv.data();
  double* __restrict GS = p.gs.data();
  const double* __restrict W = plan.weight.data();
  const int w_stride = plan.uniform_weight ? 0 : 4;
  const double* __restrict R = plan.rest.data();
  const double* __restrict inv_mass = m.inv_mass.data();
  const double* __restrict damping = m.damping.data();
  const __m256d vdt = _mm256_set1_pd(nc.dt), zero = _mm256_setzero_pd();
  const double inf = std::numeric_limits<double>::infinity();
  bool ok = true;
  for (int i = begin; i < end; ++i) {
    double* x = X + 8 * i;
    const double im = inv_mass[i];
    const __m256d vd = _mm256_set1_pd(damping[i]), vim = _mm256_set1_pd(im);
    if (kTangent && hop[i] <= node_lim) {
      double* gs = GS + 12 * i;
      double* g = G + 12 * i;
      double* gv = GV + 12 * i;
      if (nc.table && !(nc.table_z - x[2] <= 0))
        for (int c = 0; c < 3; ++c) gs[4 * c + 2] -= nc.table_stiffness * g[4 * c + 2];
      if (im != 0.0)
        for (int c = 0; c < 12; c += 4) {
          const __m256d v0 = _mm256_load_pd(gv + c);
          const __m256d v1 = _mm256_add_pd(
              v0, _mm256_mul_pd(_mm256_mul_pd(vdt, _mm256_sub_pd(_mm256_load_pd(gs + c), _mm256_mul_pd(vd, v0))), vim));
          _mm256_store_pd(gv + c, v1);
          _mm256_store_pd(g + c, _mm256_add_pd(_mm256_load_pd(g + c), _mm256_mul_pd(vdt, v1)));
        }
      _mm256_store_pd(gs, zero);
      _mm256_store_pd(gs + 4, zero);
      _mm256_store_pd(gs + 8, zero);
    }
    __m256d v = _mm256_load_pd(V + 4 * i);
    if (im != 0.0) {
      v = _mm256_add_pd(v, _mm256_mul_pd(_mm256_mul_pd(vdt, _mm256_load_pd(F + 8 * i)), vim));
      const __m256d xn = _mm256_add_pd(_mm256_load_pd(x), _mm256_mul_pd(vdt, v));
      _mm256_store_pd(V + 4 * i, v);
      _mm256_store_pd(x, xn);
      // dist2 = ((0 + d0 d0) + d1 d1) + d2 d2, and 0 + d0 d0 = d0 d0 exactly
      const __m256d dd = _mm256_sub_pd(xn, _mm256_load_pd(R + 4 * i));
      const __m256d sq = _mm256_mul_pd(dd, dd);
      const __m128d lo = _mm256_castpd256_pd128(sq);
      const __m128d s01 = _mm_add_sd(lo, _mm_unpackhi_pd(lo, lo));
      const double dist2 = _mm_cvtsd_f64(_mm_add_sd(s01, _mm256_extractf128_pd(sq, 1)));
      ok = ok && dist2 < inf && dist2 <= nc.r2;
    }
    NodeExternalForce<kFc>(nc, i, x, v, vd, W, w_stride, FC, F + 8 * i);
  }
  return ok;
}

SOFTSERVO_TARGET_AVX2 bool NodePass(const MsmModel& m, int32_t node_lim, const PropagationPlan& plan,
                                    PropagationBuffers& p, const double* FC, bool tangent, int begin = 0,
                                    int end = -1) {
  if (end < 0) end = m.num_nodes;
  const int32_t* hop = plan.hop.data();
  if (tangent)
    return FC ? NodePassT<true, true>(m, hop, node_lim, plan, p, FC, begin, end)
              : NodePassT<false, true>(m, hop, node_lim, plan, p, FC, begin, end);
  return FC ? NodePassT<true, false>(m, hop, node_lim, plan, p, FC, begin, end)
            : NodePassT<false, false>(m, hop, node_lim, plan, p, FC, begin, end);
}

SOFTSERVO_TARGET_AVX2 void SetManipulatedGamma(double* G, int m, double scale) {
  double* g = G + 12 * m;
  for (int e = 0; e < 12; ++e) g[e] = 0.0;
  g[0] = g[5] = g[10] = scale;
}

// The start of a frame on the packed layout: x, v (and f_c) of the state into it, the
// manipulated nodes placed at `placed` (3 x M, may be null: where they are), and the
// external forces of substep 0 there. Sets FC to f_c in the layout, or null. False when
// the buffers do not fit the model.
SOFTSERVO_TARGET_AVX2 bool LoadFrame(const MsmModel& model, const PropagationPlan& plan, PropagationBuffers& p,
                                     const MsmState& state, const FrameSpec& frame, const Eigen::Matrix3Xd* placed,
                                     const double*& FC) {
  const int n = model.num_nodes;
  if (static_cast<int>(p.xf.size()) != 8 * (n + 2) || state.x.cols() != n) return false;
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      p.xf[8 * i + c] = state.x(c, i);
      p.v[4 * i + c] = state.v(c, i);
    }
  FC = nullptr;
  if (frame.constraint_force) {
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) p.fc[4 * i + c] = (*frame.constraint_force)(c, i);
    FC = p.fc.data();
  }
  if (placed)  // SetManipulatedPositions
    for (size_t k = 0; k < model.manipulated.size(); ++k)
      for (int c = 0; c < 3; ++c) p.xf[8 * model.manipulated[k] + c] = (*placed)(c, k);
  const NodeConstants nc(model);
  const double* W = plan.weight.data();
  const int w_stride = plan.uniform_weight ? 0 : 4;
  for (int i = 0; i < n; ++i) {
    const __m256d v = _mm256_load_pd(p.v.data() + 4 * i), vd = _mm256_set1_pd(model.damping[i]);
    if (FC)
      NodeExternalForce<true>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
    else
      NodeExternalForce<false>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
  }
  return true;
}

// The end of a frame: x, v out of the packed layout, t and step advanced substep by
// substep (as StepMsm advances them).
void StoreFrame(const MsmModel& model, const PropagationBuffers& p, int substeps, MsmState& state) {
  for (int i = 0; i < model.num_nodes; ++i)
    for (int c = 0; c < 3; ++c) {
      state.x(c, i) = p.xf[8 * i + c];
      state.v(c, i) = p.v[4 * i + c];
    }
  for (int k = 0; k < substeps; ++k) {
    state.t += model.dt;
    ++state.step;
  }
}

// gamma and its rate between the public (9 per node) and the packed (12) layout
void CopyGamma(int n, const GammaField& from, AlignedVector& to) {
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) to[12 * i + 4 * c + r] = from(3 * c + r, i);
}
void CopyGamma(int n, const AlignedVector& from, GammaField& to) {
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) to(3 * c + r, i) = from[12 * i + 4 * c + r];
}

SOFTSERVO_TARGET_AVX2 bool Run(const MsmModel& model, const MsmState& start, const FrameSpec& frame,
                               PropagationMode mode, PropagationState& s) {
  const PropagationPlan& plan = s.plan();
  PropagationBuffers& p = s.buffers();
  const int n = model.num_nodes, m = plan.manipulated;
  const bool reset_gamma = mode != PropagationMode::kAccumulated;
  const double* FC = nullptr;
  if (m < 0 || !LoadFrame(model, plan, p, start, frame, nullptr, FC)) return false;
  if (reset_gamma || !s.gamma_accumulated) {
    std::fill(p.g.begin(), p.g.end(), 0.0);
    std::fill(p.gv.begin(), p.gv.end(), 0.0);
  } else {
    CopyGamma(n, s.gamma, p.g);
    CopyGamma(n, s.gamma_v, p.gv);
  }
  if (!p.gs_zero) std::fill(p.gs.begin(), p.gs.end(), 0.0);
  p.gs_zero = false;  // until this frame completes (the node pass zeroes what the springs scattered to)
  auto scale = [&](int k) {
    if (!reset_gamma) return 1.0;
    return frame.profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / frame.substeps;
  };
  SetManipulatedGamma(p.g.data(), m, scale(0));
  // accumulated: gamma is nonzero everywhere, the front does not limit anything
  const int32_t front = reset_gamma ? 0 : std::numeric_limits<int32_t>::max() / 4;
  for (int k = 0; k < frame.substeps; ++k) {
    if (!SpringPassAvx2(plan.springs, front + k, p.xf.data(), p.xf.data() + 4, p.g.data(), p.gs.data())) return false;
    for (int c = 0; c < 3; ++c) p.v[4 * m + c] = 0.0;  // the manipulated node is held still (its v after the step)
    if (!NodePass(model, front + k + 1, plan, p, FC, true)) return false;
    SetManipulatedGamma(p.g.data(), m, scale(k + 1));
  }
  // back to the public layout
  s.ind.t = start.t;
  s.ind.step = start.step;
  StoreFrame(model, p, frame.substeps, s.ind);
  s.ind.fault = Fault{};
  CopyGamma(n, p.g, s.gamma);
  CopyGamma(n, p.gv, s.gamma_v);
  s.gamma_accumulated = !reset_gamma;
  p.gs_zero = true;
  return true;
}

// The manipulated nodes of [begin, end) moved to `to` after a substep's node pass, as
// IntegrateStep moves them: v_m = (next - x_m) / dt, x_m = next.
void MoveManipulated(const MsmModel& model, PropagationBuffers& p, const Eigen::Matrix3Xd& to, int begin, int end) {
  for (size_t km = 0; km < model.manipulated.size(); ++km) {
    const int i = model.manipulated[km];
    if (i < begin || i >= end) continue;
    for (int c = 0; c < 3; ++c) {
      p.v[4 * i + c] = (to(c, km) - p.xf[8 * i + c]) / model.dt;
      p.xf[8 * i + c] = to(c, km);
    }
  }
}

// What the two threads of a two-part advance share. Part P's spring pass writes the
// forces of P's nodes only (reading the positions of both), then P's node pass moves P's
// nodes; the barriers keep a pass from reading what the other part is still writing. A
// fault flag per pass: a flag is read after the barrier that closes its pass, and the
// other thread cannot set it again before passing the next barrier, so both threads
// read the same value and stop at the same barrier.
struct TwoPartAdvance {
  const MsmModel* model;
  const PropagationPlan* plan;
  PropagationBuffers* p;
  const Eigen::Matrix3Xd* delta;
  const FrameSpec* frame;
  const double* FC;
  SpinBarrier barrier;
  std::atomic<bool> spring_fault{false}, node_fault{false};
};

SOFTSERVO_TARGET_AVX2 void AdvancePart(TwoPartAdvance& job, int part) {
  PropagationBuffers& p = *job.p;
  const FrameSpec& frame = *job.frame;
  Eigen::Matrix3Xd& to = p.manip_part[part];
  to = p.manip_next;
  const int begin = job.plan->springs.part_begin[part], end = job.plan->springs.part_begin[part + 1];
  for (int k = 0; k < frame.substeps; ++k) {
    if (frame.profile == ManipulationProfile::kRamp)
      to = p.manip_start + *job.delta * (static_cast<double>(k + 1) / frame.substeps);
    if (!SpringPassPartAvx2(job.plan->springs, part, p.xf.data())) job.spring_fault.store(true, std::memory_order_relaxed);
    job.barrier.Wait();
    if (job.spring_fault.load(std::memory_order_relaxed)) return;
    if (!NodePass(*job.model, -1, *job.plan, p, job.FC, false, begin, end))
      job.node_fault.store(true, std::memory_order_relaxed);
    MoveManipulated(*job.model, p, to, begin, end);
    job.barrier.Wait();
    if (job.node_fault.load(std::memory_order_relaxed)) return;
  }
}

// AdvanceFrame on the packed layout: the substeps of StepMsm (the spring pass with no
// tangent, the node pass without gamma), the manipulated nodes moved after each one.
// Two threads: the second is the state's persistent worker.
SOFTSERVO_TARGET_AVX2 bool RunAdvance(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                                      const FrameSpec& frame, PropagationState& s) {
  const PropagationPlan& plan = s.plan();
  PropagationBuffers& p = s.buffers();
  const int n = model.num_nodes;
  const double* FC = nullptr;
  // the manipulated positions, computed as AdvanceFrame computes them; a step profile
  // places them before the frame
  Eigen::Matrix3Xd& start = p.manip_start;
  Eigen::Matrix3Xd& next = p.manip_next;
  if (state.x.cols() != n) return false;
  for (size_t k = 0; k < model.manipulated.size(); ++k) start.col(k) = state.x.col(model.manipulated[k]);
  const bool step = frame.profile == ManipulationProfile::kStep;
  if (step) next = start + delta;
  if (!LoadFrame(model, plan, p, state, frame, step ? &next : nullptr, FC)) return false;
  if (frame.threads >= 2 && n >= 2) {
    TwoPartAdvance job{&model, &plan, &p, &delta, &frame, FC, {}, {false}, {false}};
    TwoPartAdvance* ctx = &job;
    // the halves meet at barriers: noexcept, so that a throw terminates rather than
    // leaving the other half waiting (nothing in AdvancePart allocates: the buffers are
    // sized by PropagationBuffers)
    p.worker.Run([ctx](int part) noexcept { AdvancePart(*ctx, part); });
    if (job.spring_fault.load() || job.node_fault.load()) return false;
  } else {
    for (int k = 0; k < frame.substeps; ++k) {
      if (frame.profile == ManipulationProfile::kRamp) next = start + delta * (static_cast<double>(k + 1) / frame.substeps);
      if (!SpringPassAvx2(plan.springs, -1, p.xf.data(), p.xf.data() + 4, p.g.data(), p.gs.data())) return false;
      if (!NodePass(model, -1, plan, p, FC, false)) return false;
      MoveManipulated(model, p, next, 0, n);
    }
  }
  StoreFrame(model, p, frame.substeps, state);
  return true;
}

}  // namespace
#endif

bool AdvanceFramePacked(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                        const FrameSpec& frame, PropagationState& scratch) {
#if defined(SOFTSERVO_PACKED_AVX2)
  if (!CpuHasAvx2() || state.fault || delta.cols() != static_cast<int>(model.manipulated.size())) return false;
  return RunAdvance(model, state, delta, frame, scratch);
#else
  (void)model, (void)state, (void)delta, (void)frame, (void)scratch;
  return false;
#endif
}

bool PropagateFramePacked(const MsmModel& model, const MsmState& start, const FrameSpec& frame,
                          PropagationMode mode, PropagationState& state) {
#if defined(SOFTSERVO_PACKED_AVX2)
  if (!CpuHasAvx2() || start.fault || mode == PropagationMode::kDrift) return false;
  return Run(model, start, frame, mode, state);
#else
  (void)model, (void)start, (void)frame, (void)mode, (void)state;
  return false;
#endif
}

}  // namespace softservo::detail

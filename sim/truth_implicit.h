// Backward Euler for the truth MSM: the explicit integrator's physics (springs (2), damping
// D_i v_i, weight, the table's penalty, fixed nodes, the kinematic tool node), not held to
// the explicit stability limit (docs/findings.md#truth, docs/performance.md#frame).
//
// One linearised backward-Euler step of h (Baraff-Witkin): u = x+ - x solves
//   (M/h^2 + D/h - J) u = M v/h + f(x),   v+ = u/h,
// f the force at x without damping, J its tangent: springs K_s S_s with
// S_s = a I + (1 - a) d^ d^T, a = max(1 - l0/|d|, 0) (the transverse term of a compressed
// spring dropped: P(S) of SpringS (core/model/spring_kernel.h), positive semi-definite), and -k_t on z of
// nodes below the table at x. K_s = c_s K0 with one diagonal K0 for every spring (the
// scenarios' truth: K times a per-spring factor), so that K0^-1 (M/h^2 + D/h - J) is
// symmetric positive definite: it is solved by conjugate gradients with the Jacobi
// preconditioner, warm-started from u = h v, to |r| <= tolerance (|W| + |b|) (W the weight).
//
// Deterministic whatever the thread count (1 or 2): springs and nodes are split in two
// fixed halves, each half sums its springs in index order into its own buffer, a node adds
// the two in order, every dot product is the sum
// of the two halves' partial sums in that order; the second thread is a persistent
// WorkerPair (core/util/two_threads.h). With SOFTSERVO_TRUTH_STATS set in the environment
// the destructor prints the CG statistics to stderr (steps, iterations a step).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/model/msm.h"

namespace softservo::sim {

struct ImplicitTruthOptions {
  int substeps = 1;         // backward-Euler steps per frame
  double tolerance = 1e-4;  // CG: |r| <= tolerance (|W| + |b|), in the K0-scaled force [N]
  int max_iterations = 2000;
};

struct ImplicitTruthStats {
  int64_t steps = 0;
  int64_t cg_iterations = 0;  // summed over the steps
  int last_iterations = 0;
  int unconverged_steps = 0;  // steps that stopped at max_iterations
};

class ImplicitTruth {
 public:
  // Throws std::invalid_argument if the springs' K are not c_s K0 for one diagonal K0, or
  // the options are out of range.
  ImplicitTruth(const MsmModel& model, ImplicitTruthOptions options);
  ~ImplicitTruth();
  ImplicitTruth(const ImplicitTruth&) = delete;
  ImplicitTruth& operator=(const ImplicitTruth&) = delete;

  // One frame of frame_dt: options.substeps steps; the manipulated node (exactly one)
  // ramps from its position p0 to p0 + delta (k + 1)/S at step k. threads: 1 or 2.
  // Returns false once state.fault is set.
  bool AdvanceFrame(MsmState& state, const Eigen::Vector3d& delta, double frame_dt, int threads);
  // One step of h with the manipulated node moved to tip_next.
  bool Step(MsmState& state, const Eigen::Vector3d& tip_next, double h, int threads);

  // Starts the persistent second thread now (threads == 2), not within a frame.
  void Reserve(int threads);

  const ImplicitTruthStats& stats() const { return stats_; }
  const ImplicitTruthOptions& options() const { return options_; }

 private:
  struct Work;
  void Linearise(const MsmState& state, double h);
  void Solve(int threads);
  bool Commit(MsmState& state, double h);

  const MsmModel& model_;
  ImplicitTruthOptions options_;
  ImplicitTruthStats stats_;
  std::unique_ptr<Work> work_;
};

}  // namespace softservo::sim

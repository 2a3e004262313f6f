// Internal to core/model (and its tests and benches): what a PropagationState holds, and
// the plain paths that production runs without AVX2 or to reproduce a fault exactly,
// which the tests also hold the packed paths to, bit for bit.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/spring_kernel.h"
#include "core/util/two_threads.h"

namespace softservo::detail {

// The constant topology of a model, built once (PropagationState's constructor).
struct PropagationPlan {
  int num_nodes = 0, num_springs = 0;  // of the model it was built from (checked by every call)
  int manipulated = -1;             // the single manipulated node, or -1 (none or several)
  std::vector<int32_t> hop;         // graph distance of each node from the manipulated node(s)
  std::vector<int32_t> spring_hop;  // min hop of a spring's two nodes
  // front_nodes = nodes reachable from the manipulated node sorted by (hop, index),
  // node_level_end[h] = how many have hop <= h; spring_level_end[h] = how many springs
  // have spring_hop <= h
  std::vector<int32_t> front_nodes, node_level_end, spring_level_end;
  // for level h: the springs with spring_hop <= h as index runs [begin, end), stored as
  // pairs in spring_runs[2 spring_run_start[h] .. 2 spring_run_start[h + 1])
  std::vector<int32_t> spring_runs, spring_run_start;
  Eigen::VectorXd spring_inv_rest_length;  // [1/m] 1/l0
  PackedSprings springs;                   // the springs in the packed layout
  AlignedVector weight, rest;              // [N], [m] 4 doubles per node (x, y, z, 0)
  bool uniform_weight = false;  // every node's weight has the bits of node 0's (then only it is read)
};

PropagationPlan BuildPropagationPlan(const MsmModel& model);

// The buffers of a PropagationState, sized once.
struct PropagationBuffers {
  explicit PropagationBuffers(const MsmModel& model);
  // plain path
  MsmScratch msm;
  GammaField gamma_s;                      // [N/m] the spring sum of the tangent
  Eigen::VectorXd spring_alpha;            // alpha of every spring from the force pass
  std::vector<int32_t> front_springs;      // the springs of the current front (per substep)
  // the manipulated positions of an advance (3 x M): start, next, each part's next
  Eigen::Matrix3Xd manip_start, manip_next, manip_part[2], zero_delta;
  // packed layout (propagation_packed.cc): x and f interleaved, 8 doubles per node
  // (x, y, z, 0, fx, fy, fz, 0) + the scratch slots (nodes n, n + 1) of the two-part
  // advance; v [m/s], f_c [N] 4 per node; gamma [-], its rate [1/s] and the spring sum
  // [N/m], 12 per node (column c of gamma_i in [12 i + 4 c, 12 i + 4 c + 3))
  AlignedVector xf, v, fc, g, gv, gs;
  bool gs_zero = true;  // gs is all zero (every completed frame leaves it so)
  WorkerPair worker;    // the second thread of a two-thread advance (PropagationState::Reserve)
};

// ---- the plain paths (no AVX2; and to reproduce a fault exactly)
// PropagateFrame's kFrame / kAccumulated on the two-pass path.
Propagation PropagateFrameTwoPass(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                  const FrameSpec& frame, PropagationMode mode, PropagationState& state);
// AdvanceFrame as a StepMsm loop (frame.threads is not used); start, next: 3 x M
// scratch for the manipulated positions.
bool AdvanceFrameStepMsm(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                         const FrameSpec& frame, MsmScratch& msm, Eigen::Matrix3Xd& start, Eigen::Matrix3Xd& next);

// ---- the packed paths (propagation_packed.cc)
// PropagateFrame's kFrame / kAccumulated: writes state.ind (x, v, t, step), state.gamma,
// state.gamma_v and state.gamma_accumulated exactly as the two-pass path would, bit for
// bit. Returns false without touching any of them when it cannot (no AVX2 on this CPU,
// or a fault of the Delta_m = 0 prediction during the frame: a zero-length spring, a
// non-finite or diverging node); the caller then runs the two-pass path, which
// reproduces the fault exactly.
bool PropagateFramePacked(const MsmModel& model, const MsmState& start, const FrameSpec& frame,
                          PropagationMode mode, PropagationState& state);
// AdvanceFrame on the packed layout, bit-identical to the StepMsm loop. Returns false
// without touching `state` when it cannot (no AVX2, a faulted state, or a fault within
// the frame); the caller then runs the StepMsm loop, which reproduces the fault.
bool AdvanceFramePacked(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                        const FrameSpec& frame, PropagationState& scratch);

}  // namespace softservo::detail

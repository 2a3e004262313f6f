// Internal to core/model: the packed AVX2 path of PropagateFrame (propagation_packed.cc).
#pragma once

#include "core/model/msm.h"
#include "core/model/propagation.h"

namespace softservo::detail {

// Whether this CPU runs the AVX2 paths of core/model (probed once).
bool CpuHasAvx2();

// Fills scratch.packed from the model (called by the PropagationScratch constructor,
// after hop / spring_hop / spring_inv_rest_length are set).
void BuildPackedPropagationData(const MsmModel& model, PropagationScratch& scratch);

// One frame of PropagateFrame on the packed layout: writes scratch.ind (x, v, t, step),
// scratch.gamma, scratch.gamma_v and scratch.accumulated_valid exactly as the two-pass
// path would, bit for bit. Returns false without touching any of them when it cannot
// (no AVX2 on this CPU, or a fault of the Delta_m = 0 prediction during the frame: a
// zero-length spring, a non-finite or diverging node); the caller then runs the
// two-pass path, which reproduces the fault exactly.
bool PropagateFramePacked(const MsmModel& model, const MsmState& start, const FrameSpec& frame,
                          int manipulated, PropagationScratch& scratch);

// AdvanceFrame on the packed layout, bit-identical to the StepMsm loop. Returns false
// without touching `state` when it cannot (no AVX2, a faulted state, or a fault within
// the frame); the caller then runs the StepMsm loop, which reproduces the fault.
bool AdvanceFramePacked(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                        const FrameSpec& frame, PropagationScratch& scratch);

}  // namespace softservo::detail

// Internal to core/model: the packed AVX2 path of PropagateFrame (propagation_packed.cc).
#pragma once

#include <atomic>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "core/model/msm.h"
#include "core/model/propagation.h"

namespace softservo::detail {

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

// A barrier of two threads: the two-part advance meets it twice per substep, ~100 times
// a frame. It spins first (the other thread is usually a few microseconds away, less
// than a futex wake-up), then sleeps on the phase (std::atomic::wait), so that a
// machine with more runnable threads than cores does not lose whole time slices to it.
class SpinBarrier {
 public:
  void Wait() {
    const int phase = phase_.load(std::memory_order_acquire);
    if (arrived_.fetch_add(1, std::memory_order_acq_rel) == 1) {
      arrived_.store(0, std::memory_order_relaxed);
      phase_.store(phase + 1, std::memory_order_release);
      phase_.notify_one();
      return;
    }
    for (int spins = 0; spins < 4000; ++spins) {
      if (phase_.load(std::memory_order_acquire) != phase) return;
#if defined(__x86_64__)
      _mm_pause();
#endif
    }
    phase_.wait(phase, std::memory_order_acquire);
  }

 private:
  std::atomic<int> arrived_{0}, phase_{0};
};

}  // namespace softservo::detail

// Frame propagation: the propagation matrix gamma and the drift ^ind r of the paper
// (Section III-B and Appendix, equations (7), (14)-(22)).
//
// Over camera frame b (S = Delta t / dt substeps) the model is advanced with the
// manipulated node held still (Delta_m = 0): this is ^ind x. Alongside, the 3x3
// propagation matrix of every node, gamma_i = d x_i / d Delta_m, is carried as the
// forward-mode tangent of the very same semi-implicit Euler step:
//
//   Gv_i^{k+1} = Gv_i^k + dt/m_i ( sum_j J_ij (gamma_j^k - gamma_i^k) - D_i Gv_i^k
//                                   + C_i gamma_i^k )
//   gamma_i^{k+1} = gamma_i^k + dt Gv_i^{k+1}
//
// with J_ij = d f_s,ij / d x_j from (12) evaluated on ^ind x^k:
//   J_ij = K_ij [ (1 - l0/|d|) I + l0 d d^T / |d|^3 ],  d = x_j - x_i,
// C_i = -k_table e_z e_z^T when node i presses on the table (0 otherwise), gamma = 0
// on fixed nodes, and gamma_m^k = s_k I on the manipulated node. Eliminating Gv with
// dt Gv_i^k = gamma_i^k - gamma_i^{k-1} gives exactly the paper's recursion (19):
//   gamma^{k+1} = gamma^k + dt^2/m gamma_s^k + (1 - dt D/m)(gamma^k - gamma^{k-1}),
// we keep Gv because it is the tangent of what the code computes, bit for bit in
// structure. Then (20)-(22):
//   gamma_f = gamma_f^S,   ^ind r_f = ^ind x_f^S - x_f^0,
//   x_f^S ~= x_f^0 + gamma_f Delta_m + ^ind r_f                                (7)
//
// Manipulation profile (how the commanded Delta_m enters the frame):
//   kStep: x_m = x_m^0 + Delta_m from the first substep on, s_k = 1 (the paper's
//          gamma_m = I, Appendix (13)).
//   kRamp: x_m^k = x_m^0 + (k/S) Delta_m, s_k = k/S: the tool moves at constant
//          velocity over the frame, as a robot does (the truth's advance always).
// FrameSpec's default is kStep, the scenarios' default; the loop sets it from its
// LoopConfig once, in CoarseLink's constructor (core/loop/closed_loop.cc).
// Either way gamma is the exact derivative at Delta_m = 0 of the one-frame map, so it
// matches finite differences of AdvanceFrame to truncation and rounding.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>

#include "core/model/msm.h"
#include "core/util/enum_names.h"

namespace softservo {

enum class ManipulationProfile { kStep, kRamp };
// /loop/profile's values
inline constexpr EnumName<ManipulationProfile> kManipulationProfileNames[] = {{ManipulationProfile::kStep, "step"},
                                                                              {ManipulationProfile::kRamp, "ramp"}};
static_assert(NamesEveryValue(kManipulationProfileNames));

using GammaField = Eigen::Matrix<double, 9, Eigen::Dynamic>;  // column i = vec(gamma_i)

// A point embedded in the model by barycentric weights on (up to) three nodes.
struct EmbeddedPoint {
  std::array<int32_t, 3> nodes{0, 0, 0};
  Eigen::Vector3d weights{1.0, 0.0, 0.0};
  Eigen::Vector3d Position(const Eigen::Matrix3Xd& x) const {
    return weights[0] * x.col(nodes[0]) + weights[1] * x.col(nodes[1]) + weights[2] * x.col(nodes[2]);
  }
  // the point's propagation matrix: the same weights on the nodes' gamma
  Eigen::Matrix3d Gamma(const GammaField& gamma) const {
    Eigen::Matrix3d g = Eigen::Matrix3d::Zero();
    for (int a = 0; a < 3; ++a) g += weights[a] * Eigen::Map<const Eigen::Matrix3d>(gamma.col(nodes[a]).data());
    return g;
  }
};

struct FrameSpec {
  int substeps = 20;                                   // S = Delta t / dt
  ManipulationProfile profile = ManipulationProfile::kStep;  // as the scenarios; the loop sets it
  const Eigen::Matrix3Xd* constraint_force = nullptr;  // [N] f_c, held over the frame (may be null)
  // threads of the advance (AdvanceFrame, Settle, PropagateFrame's kDrift): 1 or 2; the
  // result is bit-identical whatever the count (each node's force terms are summed in
  // the same order)
  int threads = 1;
};

// What PropagateFrame computes.
enum class PropagationMode {
  // gamma_f (21) and ^ind r_f (22): gamma = 0 at the frame start, gamma_m = s_k I (the
  // paper, Appendix)
  kFrame,
  // the same recursion never reset: gamma and its rate carry over from the state's last
  // kAccumulated frame (PropagationState::gamma_accumulated), gamma_m = I; gamma_f then
  // tracks the eventual response to a step of x_m and tends to the static gamma^inf of
  // III-A as the model settles
  kAccumulated,
  // ^ind r_f only (and x_f_start, the fault; gamma_f = 0): the ^ind x trajectory without
  // the tangent, run as AdvanceFrame with a zero displacement; the same bits as kFrame's
  // ind_r_f and fault. For the loop with gamma = static (~3 of ~10 ms per frame at 7103
  // nodes).
  kDrift,
};

struct Propagation {
  Eigen::Matrix3d gamma_f = Eigen::Matrix3d::Zero();  // (21), [-]
  Eigen::Vector3d ind_r_f = Eigen::Vector3d::Zero();  // (22), [m]
  Eigen::Vector3d x_f_start = Eigen::Vector3d::Zero();  // [m]
  Fault fault;                                         // of the Delta_m = 0 prediction
};

namespace detail {
struct PropagationPlan;     // constant topology of a model (propagation_detail.h)
struct PropagationBuffers;  // packed layout and scratch (propagation_detail.h)
}  // namespace detail

// The mutable state of the propagation and advance of one model, owned by its user (the
// loop for the coarse model, the world for the truth). Built once from the model: the
// constant topology (hop levels from the manipulated node, front lists, the springs in
// the packed layout) and every buffer, so that nothing is allocated inside a frame; the
// second thread of a two-thread advance is started by the constructor or Reserve with
// threads >= 2 (else by the first two-thread advance) and kept. PropagateFrame,
// AdvanceFrame and Settle throw std::invalid_argument if the model passed in does not
// have the node and spring counts of the one it was built from, or if it was moved from
// (a moved-from state may only be destroyed or assigned to).
class PropagationState {
 public:
  explicit PropagationState(const MsmModel& model, int threads = 1);
  ~PropagationState();
  PropagationState(PropagationState&&) noexcept;
  PropagationState& operator=(PropagationState&&) noexcept;

  // Starts the second thread of a two-thread advance now (threads >= 2, where the
  // packed layout runs), so that no frame starts one.
  void Reserve(int threads);
  // Throws std::invalid_argument (naming `caller`) unless built for a model with the
  // node and spring counts of `model`, and not moved from.
  void CheckModel(const MsmModel& model, const char* caller) const;

  MsmState ind;              // ^ind x at the end of the last PropagateFrame
  GammaField gamma;          // [-] gamma of every node at the end of the last PropagateFrame
  GammaField gamma_v;        // [1/s] its rate
  // gamma and gamma_v hold an accumulated field, carried on by the next kAccumulated
  // frame (set by kAccumulated frames, cleared by kFrame ones; false: start from 0)
  bool gamma_accumulated = false;

  const detail::PropagationPlan& plan() const { return *plan_; }
  detail::PropagationBuffers& buffers() { return *buffers_; }

 private:
  static void CheckMoved(const PropagationState& s);  // throws if s was moved from
  std::unique_ptr<const detail::PropagationPlan> plan_;
  std::unique_ptr<detail::PropagationBuffers> buffers_;
};

// One camera frame of the Delta_m = 0 prediction from `start` (the model's single
// manipulated node held still, f_c held): gamma_f and ^ind r_f of `feature` per `mode`.
// Writes state.ind (and, but for kDrift, state.gamma, state.gamma_v). Where the CPU has
// AVX2 it runs on the packed layout (one spring pass and one node pass per substep);
// otherwise, and to reproduce a fault of the prediction exactly, the plain two-pass path
// (ComputeForces + IntegrateStep, and the tangent over the front lists), bit for bit the
// same (tests/core/msm_fast_test.cc). The front: gamma is zero beyond k hops at substep
// k, so springs and nodes the front has not reached are skipped.
Propagation PropagateFrame(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationMode mode, PropagationState& state);

// Advances the model over one frame with the commanded displacement `delta` (3 x M)
// applied per the profile (exact nonlinear steps, bit for bit a StepMsm loop: on the
// packed layout where the CPU has AVX2, on frame.threads threads). Returns false (and
// records state.fault, as the StepMsm loop would) on a fault.
bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, PropagationState& scratch);

// Brings the model to rest: substeps (every manipulated node held where it is) until
// every speed is below v_tol [m/s] (SettledAt, checked after every kSettleCheckSteps-th
// substep) or max_steps, advanced kSettleCheckSteps substeps at a time by AdvanceFrame
// (on `threads` threads, 1 or 2): the steps, checks and bits of a StepMsm loop. Returns
// the substeps taken, or -1 if it did not settle (or faulted).
int64_t Settle(const MsmModel& model, MsmState& state, double v_tol, int64_t max_steps,
               PropagationState& scratch, int threads = 1);

}  // namespace softservo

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
//          velocity over the frame, as a robot does. Default in scenarios.
// Either way gamma is the exact derivative at Delta_m = 0 of the one-frame map, so it
// matches finite differences of AdvanceFrame to truncation and rounding.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <new>
#include <vector>

#include "core/model/msm.h"

namespace softservo {

enum class ManipulationProfile { kStep, kRamp };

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
  ManipulationProfile profile = ManipulationProfile::kRamp;
  const Eigen::Matrix3Xd* constraint_force = nullptr;  // f_c, held over the frame
  // true (the paper, Appendix): gamma = 0 at the frame start, gamma_m = s_k I.
  // false ("accumulated"): gamma and its rate carry over from the previous call on the
  // same scratch, gamma_m = I: gamma_f then tracks the eventual response to a step of
  // x_m and tends to the static gamma^inf of III-A as the model settles.
  bool reset_gamma = true;
  // AdvanceFrame only: threads of its packed path (1 or 2); the result is bit-identical
  // whatever the count (each node's force terms are summed in the same order)
  int threads = 1;
};

struct Propagation {
  Eigen::Matrix3d gamma_f = Eigen::Matrix3d::Zero();  // (21), [-]
  Eigen::Vector3d ind_r_f = Eigen::Vector3d::Zero();  // (22), [m]
  Eigen::Vector3d x_f_start = Eigen::Vector3d::Zero();  // [m]
  Fault fault;                                         // of the Delta_m = 0 prediction
};

// Minimal 64-byte aligned allocator (cache-line aligned node arrays of the packed path).
template <class T>
struct CacheAlignedAllocator {
  using value_type = T;
  CacheAlignedAllocator() = default;
  template <class U>
  CacheAlignedAllocator(const CacheAlignedAllocator<U>&) {}
  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(64))); }
  void deallocate(T* p, std::size_t) { ::operator delete(p, std::align_val_t(64)); }
  template <class U>
  bool operator==(const CacheAlignedAllocator<U>&) const { return true; }
};

// Data of PropagateFrame's packed AVX2 path (core/model/propagation_packed.cc), built
// once with the scratch. Node vectors are padded to 4 doubles (x, y, z, 0) and gamma to
// three padded columns (12 doubles per node), so every gather and scatter is one aligned
// 32-byte access; spring arrays are padded to a multiple of 4 springs (the padding
// repeats the last spring and is never in the front nor scattered).
struct PackedPropagationData {
  using AlignedVector = std::vector<double, CacheAlignedAllocator<double>>;
  int num_springs4 = 0;               // num_springs rounded up to a multiple of 4
  std::vector<uint32_t> a4, b4;       // 8 x the spring end nodes (offsets of x_a, x_b in xf) (num_springs4)
  std::vector<int32_t> spring_hop;    // min hop of the ends (num_springs4); padding: unreachable
  AlignedVector l0, inv_l0;           // [m], [1/m] rest length and its inverse (num_springs4)
  AlignedVector k;                    // [N/m] kx (num_springs4) | ky | kz: K of every spring, SoA
  bool uniform_k = false;             // every spring has the K of spring 0 (then k is unused)
  bool uniform_weight = false;        // every node's weight has the bits of node 0's (then only it is read)
  // x [m] and f [N] interleaved, 8 doubles per node (x, y, z, 0, fx, fy, fz, 0): the
  // spring pass reads x_b and updates f_b in one cache line
  AlignedVector xf;
  // node arrays, 4 doubles per node: v [m/s], weight [N], rest [m], f_c [N]
  AlignedVector v, weight, rest, fc;
  // 12 doubles per node, column c of gamma_i in [12 i + 4 c, 12 i + 4 c + 3): gamma [-],
  // its rate gamma_v [1/s] and the spring sum gamma_s [N/m]
  AlignedVector g, gv, gs;
  bool gs_zero = true;  // gs is all zero (every completed frame leaves it so)
  // The two parts of a two-thread AdvanceFrame (built on its first call): part P owns
  // the nodes [part_begin[P], part_begin[P + 1]) and its list holds, in spring index
  // order, every spring with an end in P. The force offsets fa4 / fb4 of an end outside
  // P point to a scratch slot (node num_nodes + P of xf), so that each part writes only
  // its own nodes' forces, each receiving its terms in the order of the one-thread pass.
  struct SpringList {
    int count = 0;                            // springs in the list (arrays padded to 4)
    std::vector<uint32_t> a4, b4, fa4, fb4;   // position / force offsets in xf
    std::vector<int32_t> hop;                 // unreachable (the advance has no gamma front)
    AlignedVector l0, k;                      // as l0 and k above (k: stride count rounded up to 4)
  };
  SpringList parts[2];
  int part_begin[3] = {0, 0, 0};
  bool parts_built = false;
};

struct PropagationScratch {
  MsmState ind;        // ^ind x trajectory
  MsmScratch msm;
  GammaField gamma, gamma_v, gamma_s;
  std::vector<int32_t> hop;         // graph distance of each node from the manipulated node
  std::vector<int32_t> spring_hop;  // min hop of a spring's two nodes
  bool accumulated_valid = false;   // gamma holds an accumulated field from the last call
  // Used by PropagateFrame (built with hop): front_nodes = nodes reachable from the
  // manipulated node sorted by (hop, index), node_level_end[h] = how many have hop <= h;
  // spring_alpha = per-substep (|d| - l0)/|d| from ComputeForces; spring_inv_rest_length = 1/l0.
  std::vector<int32_t> front_nodes, node_level_end;
  // spring_level_end[h] = how many springs have spring_hop <= h; front_springs = the
  // springs of the current front in index order (rebuilt per substep, sized once).
  std::vector<int32_t> spring_level_end, front_springs;
  // for level h: the springs with spring_hop <= h as index runs [begin, end), stored as
  // pairs in spring_runs[2 spring_run_start[h] .. 2 spring_run_start[h + 1])
  std::vector<int32_t> spring_runs, spring_run_start;
  Eigen::VectorXd spring_alpha, spring_inv_rest_length;
  PackedPropagationData packed;
  explicit PropagationScratch(const MsmModel& model);
};

// Plain reference implementation: separate force pass (ComputeForces) and gamma pass.
Propagation PropagateFrameReference(const MsmModel& model, const MsmState& start,
                                    const EmbeddedPoint& feature, const FrameSpec& frame,
                                    PropagationScratch& scratch);

// Fused, front-limited implementation (the one the loop uses): one pass over the
// springs computes forces and J (gamma_b - gamma_a) together, and skips springs the
// front has not reached (gamma is zero beyond k hops at substep k). Tested against
// the reference.
//
// Where the CPU has AVX2 it runs on a packed layout (core/model/propagation_packed.cc:
// one spring pass and one node pass per substep), bit-identical to
// PropagateFrameTwoPass below; otherwise, and to reproduce a fault of the prediction,
// it runs PropagateFrameTwoPass.
Propagation PropagateFrame(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationScratch& scratch);

// The same fused, front-limited arithmetic as two passes per substep (ComputeForces +
// IntegrateStep, and the gamma tangent over the front lists). Same results as
// PropagateFrame, bit for bit (tests compare them); kept as its portable form.
Propagation PropagateFrameTwoPass(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                  const FrameSpec& frame, PropagationScratch& scratch);

// Only the drift ^ind r_f of (22) (and x_f_start, the fault): the ^ind x trajectory of
// PropagateFrame - the manipulated node held still, f_c held - without the tangent,
// run as AdvanceFrame with a zero displacement on scratch.ind. The same bits as
// PropagateFrame's ind_r_f and fault (tests compare them); gamma_f is left zero. For
// the loop with gamma = static, where the one-frame gamma_f is not used (it replaces
// PropagateFrame there: ~3 of its ~10 ms per frame at 7103 nodes).
Propagation PropagateDrift(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationScratch& scratch);

// Advances the model over one frame with the commanded displacement `delta` (3 x M)
// applied per the profile (exact nonlinear steps). Returns false on a fault.
bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, MsmScratch& scratch);

// The same, bit for bit, on the packed layout of PropagateFrame where the CPU has AVX2
// (about half the instructions of the StepMsm loop); otherwise, and to reproduce a fault
// exactly, the overload above with scratch.msm.
bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, PropagationScratch& scratch);

// Settle (msm.h) on the packed path: the same steps, checks and result, bit for bit,
// advanced kSettleCheckSteps substeps at a time by AdvanceFrame (on `threads` threads, 1
// or 2); every manipulated node is held where it is. A test compares the two.
int64_t Settle(const MsmModel& model, MsmState& state, double v_tol, int64_t max_steps,
               PropagationScratch& scratch, int threads = 1);

// Static case (III-A): gamma^inf of every node at equilibrium, by solving the linear
// static problem  sum_j J_ij (gamma_j - gamma_i) + C_i gamma_i = 0  on free nodes with
// gamma_m = I, gamma = 0 on fixed nodes (sparse LU, Eigen). J at the given state.
GammaField StaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x);

// Static case by running the tangent recursion with a step profile until it converges
// (max change < tol) or max_substeps; model held still. Returns gamma of every node.
GammaField StaticGammaByRecursion(const MsmModel& model, const MsmState& state, double tol,
                                  int64_t max_substeps, int64_t* substeps_taken = nullptr);

}  // namespace softservo

// The oracles of core/model that the tests (and benches) hold its paths to. Not
// production code (tests/support, library softservo::test_support).
//  - Independent forms (no core/model kernel inside, the spring tangent (12) and S
//    written out here with 1/|d| from the norm): PropagateFrameReference, StaticGamma and its
//    system StaticGammaSystem (sparse LU), StaticGammaByRecursion.
//  - Entry points to core's plain (scalar) paths, which the fast paths must reproduce
//    bit for bit: SolveStaticGammaCgReference (detail::SolveStaticGammaCgPlain),
//    AdvanceFrameByStepMsm (StepMsm loop), SettleByStepMsm (StepMsm loop).
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <vector>
#include <cstdint>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/static_gamma.h"

namespace softservo::testing {

// PropagateFrame's kFrame by the plain recursion: every spring and node every substep
// (no front), the tangent pass separate from StepMsm. Writes state.ind and state.gamma.
Propagation PropagateFrameReference(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                    const FrameSpec& frame, PropagationState& state);

// Static case (III-A): gamma^inf of every node at equilibrium, by solving the linear
// static problem  sum_j J_ij (gamma_j - gamma_i) + C_i gamma_i = 0  on free nodes with
// gamma_m = I, gamma = 0 on fixed nodes (sparse LU, Eigen). J at x. Throws when singular.
// `op` chooses each spring's S = (1 - l0/|d|) I + l0 d d^T/|d|^3:
//   kExact: as it is (the exact tangent; indefinite where springs are compressed);
//   kPsdProjection: its positive semi-definite projection, by a dense eigendecomposition
//     with the negative eigenvalues set to 0 (1 along the spring, 0 across a compressed
//     one): the operator SolveStaticGammaCg solves.
enum class SpringOperator { kExact, kPsdProjection };
GammaField StaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op = SpringOperator::kExact);

// The linear system StaticGamma solves, A G = B on the free nodes' gammas (3 x 3 blocks,
// free node i at rows 3 index[i] .. +2, index -1 elsewhere), in the positive form:
//   A_ii = sum_j K S_ij + k_table e_z e_z^T (pressing),  A_ij = -K S_ij (j free),
//   B_i  = K S_im (i a neighbour of the manipulated node m).
struct StaticSystem {
  Eigen::SparseMatrix<double> a;
  Eigen::MatrixXd b;  // 3 num_free x 3
  std::vector<int> index;
};
StaticSystem StaticGammaSystem(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op);

// The same for one tool of a model with several manipulated nodes: B from the springs to
// manipulated node `tool` alone, every other manipulated node held (gamma 0, like a fixed
// node). With one tool, StaticGamma and StaticGammaSystem are these with tool 0.
StaticSystem StaticGammaSystemForTool(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op, int tool);
GammaField StaticGammaForTool(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op, int tool);

// Static case by running the tangent recursion with a step profile until it converges
// (max change < tol) or max_substeps; model held still. Returns gamma of every node.
GammaField StaticGammaByRecursion(const MsmModel& model, const MsmState& state, double tol,
                                  int64_t max_substeps, int64_t* substeps_taken = nullptr);

// SolveStaticGammaCg with the plain spring pass (Eigen, per spring and column).
bool SolveStaticGammaCgReference(const MsmModel& model, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                                 double tol = 1e-8, int max_iter = 2000, int threads = 1);

// AdvanceFrame as the plain StepMsm loop (what the packed path reproduces bit for bit).
bool AdvanceFrameByStepMsm(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                           const FrameSpec& frame, MsmScratch& scratch);

// Settle as the plain StepMsm loop: steps (manipulated nodes held) until SettledAt or
// max_steps, checked after every kSettleCheckSteps steps. Returns steps taken, or -1.
int64_t SettleByStepMsm(const MsmModel& model, MsmState& state, double v_tol, int64_t max_steps,
                        MsmScratch& scratch);

}  // namespace softservo::testing

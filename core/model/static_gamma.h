// Matrix-free conjugate gradients for the static propagation matrix gamma^inf (III-A),
// fast enough to be re-solved every frame with a warm start.
//
// The static problem at x is, for every free node i (gamma_m = I, gamma_fixed = 0),
//   (G1)  sum_j K S_ij (gamma_j - gamma_i) + C_i gamma_i = 0,   C_i = -k_table e_z e_z^T
// on nodes pressing on the table, S_ij the spring's block of the force tangent (12):
//   (G2)  S = n n^T + c (I - n n^T),  n = d/|d|,  c = 1 - l0/|d|.
// A compressed spring (c < 0) has the negative eigenvalue c twice (across the spring), so
// the operator of (G1) with (G2) can be indefinite and its gamma blows up as its smallest
// eigenvalue crosses 0. gamma^inf is solved here with every S replaced by its positive
// semi-definite projection (spring_kernel.h (S2)):
//   (G3)  P(S) = n n^T + max(0, c) (I - n n^T),
// from the first iteration, whatever the state: one operator, positive definite when every
// free node is connected to a fixed one. When every spring has the same K (the coarse
// model), multiplying (G1) by K^-1 gives one symmetric system per column c of gamma:
//   (G4)  (A u)_i = sum_j P(S_ij) u_i - sum_{j free} P(S_ij) u_j + (k_table / k_z) P_z u_i
//         b_i     = P(S_im) e_c  (i a neighbour of the manipulated node m),
// solved by block-Jacobi preconditioned CG (the blocks sums of P(S): positive definite
// too). The oracle is the sparse LU of tests/support/model_oracles.h
// (SpringOperator::kPsdProjection, P(S) by a dense eigendecomposition).
//
// Diagnostics of each solve: the springs with c < 0 and the smallest |d|/l0 at x, and
// lambda_min, the smallest Ritz value of the preconditioned operator D^-1/2 A D^-1/2 from
// the CG coefficients (Lanczos: T_11 = 1/alpha_1, T_jj = 1/alpha_j + beta_j-1/alpha_j-1,
// T_j,j+1 = sqrt(beta_j)/alpha_j), an upper bound of its smallest eigenvalue that
// tightens with the iterations (a warm start that needs few iterations sees little).
#pragma once

#include <memory>

#include "core/model/propagation.h"

namespace softservo {

namespace detail {
struct CgWorkspace;  // static_gamma.cc
}

struct StaticGammaSolver {
  GammaField gamma;        // current solution (warm start), 9 x num_nodes
  bool has_solution = false;
  int last_iterations = 0;
  double last_residual = 0;  // relative residual reached
  bool last_ok = false;
  bool last_negative_curvature = false;  // CG met p^T A p <= 0 (a singular operator)
  // Of the last solve's state and iterations (see above), set whether it converged or not:
  int last_compressed = 0;        // springs with |d| < l0 at x
  double last_min_stretch = 0;    // smallest |d| / l0 at x
  double last_lambda_min = 0;     // smallest Ritz value over the columns that iterated (NaN: none did)
  // The solve's buffers and its second thread, kept for one model (the key: its address,
  // node and spring counts). A solve on another model than the last makes them anew and
  // drops the warm start; a gamma set before the first solve is used. Made by Reserve,
  // else by the first solve; the second thread is started by Reserve(model, threads >= 2),
  // else by the first two-thread solve. Later solves of the same model allocate nothing
  // and start no thread. A copy keeps the warm start and the key but not the buffers nor
  // the thread (its next solve makes them); a move takes them along (the moved-from
  // solver has none and drops its warm start at its next solve).
  struct Workspace {
    std::unique_ptr<detail::CgWorkspace> p;
    const MsmModel* model = nullptr;  // the key: the model the warm start and p belong to
    int num_nodes = -1, num_springs = -1;
    Workspace();
    Workspace(const Workspace&);
    Workspace& operator=(const Workspace&);
    Workspace(Workspace&&) noexcept;
    Workspace& operator=(Workspace&&) noexcept;
    ~Workspace();
  } workspace;

  // Makes the workspace for `model` and, with threads >= 2, starts the second thread, so
  // that no solve starts one (the loop calls it before its first frame).
  void Reserve(const MsmModel& model, int threads);
  // A solve begun by BeginStaticGammaCg has not ended yet.
  bool solving() const;
};

// Solves (G4) to relative residual `tol` (or max_iter). Returns false if it did not
// converge or met negative curvature; the previous solution is then kept whole. The three columns
// are independent CGs; where the CPU has AVX2 one spring pass serves all three (in
// lanes), and `threads` >= 2 runs column 2 and half of that pass (by nodes) on the
// solver's second thread; without AVX2, column 2 alone. The result is bit-identical
// whatever `threads` (each column's arithmetic does not depend on it). Throws if the
// springs do not share one K (the sparse-LU oracle has no such limit).
bool SolveStaticGammaCg(const MsmModel& model, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                        double tol = 1e-8, int max_iter = 2000, int threads = 1);

// The same solve spread over calls (the loop: over frames), so that no call runs more
// than a fixed number of iterations. BeginStaticGammaCg takes the operator, the right-hand
// sides and the warm start at x (copied: later changes of x do not matter) and runs no
// iteration; each ContinueStaticGammaCg runs up to `iterations` CG iterations (the first
// call also the start r = b - A u, one more pass) and returns true on the call where the
// solve ends, its outcome then set as SolveStaticGammaCg sets it (gamma committed if it
// converged, last_*). The call at which the solve ends and its
// bits depend on the iteration counts only: whatever `threads`, and the same as
// SolveStaticGammaCg from the same x and warm start. Beginning a solve drops one in
// flight; Continue without one in flight (or for another model) returns true at once.
void BeginStaticGammaCg(const MsmModel& model, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                        double tol = 1e-8, int max_iter = 2000, int threads = 1);
bool ContinueStaticGammaCg(const MsmModel& model, StaticGammaSolver& solver, int iterations);

}  // namespace softservo

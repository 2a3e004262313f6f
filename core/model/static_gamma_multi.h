// The static propagation matrix gamma^inf (III-A) stacked to 3F x 3M: several feature
// points, several manipulated points (docs/multipoint.md (M4)-(M5)).
//
// At x with every tool held, tool k's columns solve (G1) of static_gamma.h with
// gamma_(m_k) = I and gamma = 0 on the other tools and the fixed nodes:
//   (M4) A u^(k)_c = b^(k)_c,   b^(k)_(c,i) = P(S_(i m_k)) e_c  (i a free neighbour of m_k),
// one operator A for all k (its free set excludes every tool), M right-hand-side sets. Set k
// is SolveStaticGammaCg on tool k's view (propagation_multi.h: the other tools fixed where
// they stand), whose operator is A and whose right-hand side is b^(k). By superposition
// the settled response to moving every tool is sum_k gamma^inf(k) Delta_k to first order;
// stacked for the features, block (p, k) = f_p.Gamma(gamma^inf(k)). With one tool its
// solver is SolveStaticGammaCg on the model itself: the same bits.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/model/propagation_multi.h"
#include "core/model/static_gamma.h"

namespace softservo {

// One StaticGammaSolver per tool view (warm start, outcome and workspace each its own).
struct StackedStaticGammaSolver {
  std::vector<StaticGammaSolver> per_tool;  // (M)
  int spreading = 0;                        // the tool the spread solve is on (BeginStaticGammaCgStacked)
  explicit StackedStaticGammaSolver(int num_tools = 1) : per_tool(static_cast<size_t>(num_tools)) {}
  // Each tool solver's Reserve on its view.
  void Reserve(const ToolViews& views, int threads);
  // Every tool converged in its last solve (each keeps its previous solution where not).
  bool last_ok() const;
  bool solving() const;
};

// Every tool's columns at x (SolveStaticGammaCg on each view, in tool order). Returns true
// iff every tool's solve converged; a tool whose solve failed keeps its previous solution
// (StaticGammaSolver's rule), so the caller keeps its previous stacked gamma too.
// Throws std::invalid_argument when the solver does not have one entry per tool.
bool SolveStaticGammaCgStacked(const ToolViews& views, const Eigen::Matrix3Xd& x, StackedStaticGammaSolver& solver,
                               double tol = 1e-8, int max_iter = 2000, int threads = 1);

// The same spread over calls: Begin takes x for every tool (BeginStaticGammaCg on each
// view); each Continue runs up to `iterations` on the first tool still solving
// (ContinueStaticGammaCg) and returns true on the call where the last tool ends. The call
// and the bits depend on the iteration counts only, as for one tool; the bits are
// SolveStaticGammaCgStacked's from the same x and warm starts.
void BeginStaticGammaCgStacked(const ToolViews& views, const Eigen::Matrix3Xd& x, StackedStaticGammaSolver& solver,
                               double tol = 1e-8, int max_iter = 2000, int threads = 1);
bool ContinueStaticGammaCgStacked(const ToolViews& views, StackedStaticGammaSolver& solver, int iterations);

// The stacked gamma^inf (3F x 3M) of the solvers' current solutions.
Eigen::MatrixXd StackedStaticGamma(const std::vector<EmbeddedPoint>& features, const StackedStaticGammaSolver& solver);

}  // namespace softservo

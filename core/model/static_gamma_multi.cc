#include "core/model/static_gamma_multi.h"

#include <stdexcept>
#include <string>

namespace softservo {
namespace {

void CheckSolver(const ToolViews& views, const StackedStaticGammaSolver& solver, const char* caller) {
  if (static_cast<int>(solver.per_tool.size()) != views.num_tools())
    throw std::invalid_argument(std::string(caller) + ": the solver holds " + std::to_string(solver.per_tool.size()) +
                                " tool solvers, the model has " + std::to_string(views.num_tools()) + " tools");
}

}  // namespace

void StackedStaticGammaSolver::Reserve(const ToolViews& views, int threads) {
  CheckSolver(views, *this, "StackedStaticGammaSolver::Reserve");
  for (int k = 0; k < views.num_tools(); ++k) per_tool[static_cast<size_t>(k)].Reserve(views.view(k), threads);
}

bool StackedStaticGammaSolver::last_ok() const {
  for (const StaticGammaSolver& s : per_tool)
    if (!s.last_ok) return false;
  return !per_tool.empty();
}

bool StackedStaticGammaSolver::solving() const {
  for (const StaticGammaSolver& s : per_tool)
    if (s.solving()) return true;
  return false;
}

bool SolveStaticGammaCgStacked(const ToolViews& views, const Eigen::Matrix3Xd& x, StackedStaticGammaSolver& solver,
                               double tol, int max_iter, int threads) {
  CheckSolver(views, solver, "SolveStaticGammaCgStacked");
  bool ok = true;
  for (int k = 0; k < views.num_tools(); ++k)  // (M5): set k on tool k's view
    ok = SolveStaticGammaCg(views.view(k), x, solver.per_tool[static_cast<size_t>(k)], tol, max_iter, threads) && ok;
  return ok;
}

void BeginStaticGammaCgStacked(const ToolViews& views, const Eigen::Matrix3Xd& x, StackedStaticGammaSolver& solver,
                               double tol, int max_iter, int threads) {
  CheckSolver(views, solver, "BeginStaticGammaCgStacked");
  for (int k = 0; k < views.num_tools(); ++k)
    BeginStaticGammaCg(views.view(k), x, solver.per_tool[static_cast<size_t>(k)], tol, max_iter, threads);
  solver.spreading = 0;
}

bool ContinueStaticGammaCgStacked(const ToolViews& views, StackedStaticGammaSolver& solver, int iterations) {
  CheckSolver(views, solver, "ContinueStaticGammaCgStacked");
  const int num_m = views.num_tools();
  if (solver.spreading >= num_m) return true;
  // one tool per call: a call where tool k ends leaves tool k + 1 to the next call
  const int k = solver.spreading;
  if (ContinueStaticGammaCg(views.view(k), solver.per_tool[static_cast<size_t>(k)], iterations)) ++solver.spreading;
  return solver.spreading >= num_m;
}

Eigen::MatrixXd StackedStaticGamma(const std::vector<EmbeddedPoint>& features, const StackedStaticGammaSolver& solver) {
  std::vector<const GammaField*> gammas;
  gammas.reserve(solver.per_tool.size());
  for (const StaticGammaSolver& s : solver.per_tool) gammas.push_back(&s.gamma);
  return StackFeatureGammas(features, gammas);
}

}  // namespace softservo

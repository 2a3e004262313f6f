// The model's static equilibrium with its manipulated nodes held, and its derivative with
// respect to them (III-A at equilibrium: the quasi-static response of the object).
//
// Equilibrium: on every free node i,
//   f_i(x) = sum_springs (2) + weight_i + table_i = 0,
// fixed nodes at rest, manipulated nodes held at the tool position p. Newton on f_u = 0
// with the stiffness H = -df/dx assembled from the spring tangent (12) (per spring
// H_aa = H_bb = K S, H_ab = H_ba = -K S) and the table's k_t e_z e_z^T on nodes below it;
// a backtracking line search on |f_u|; continuation in load steps (the tool moved to p in
// increments, each solved from the last). The factorisation held is reused while |f| at
// least halves a step; else H is factorised anew: exact, then clamped (each spring's S
// replaced by its positive semi-definite projection P(S), SpringS (S2) in
// core/model/spring_kernel.h), then regularised (H + lambda I), until a step descends.
//
// Derivative: at equilibrium, H_uu dx_u = -H_um dp, so the 3 x 3 block of every node,
// gamma^inf_i = dx_i/dp, is -(H_uu^-1 H_um)_i (the manipulated node's: I, fixed: 0); the
// tool's reaction F = sum of (2) over its springs changes by dF = -(H_mm + H_mu dx_u/dp) dp.
// The exact tangent is used; only where it is indefinite (a negative pivot: the
// equilibrium is not a stable one of the exact model) is the clamped one used, and the
// result says so.
//
// When every spring shares K (the coarse model), K^-1 H is symmetric and is factored by a
// sparse LDL^T; otherwise H by a sparse LU. One manipulated node.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>

#include "core/model/msm.h"
#include "core/model/propagation.h"

namespace softservo {

struct EquilibriumOptions {
  double force_tolerance = 1e-10;  // [N] converged when max |f_i| over free nodes is below this
  int max_newton_iterations = 30;  // per load step
  double max_load_step = 2.5e-3;   // [m] the tool moves at most this far per load step
  int max_subdivisions = 1;        // a load step that fails is halved at most this many times
  std::function<bool()> stop;      // asked before every Newton step (may be empty): true ends the solve, not ok
};

struct EquilibriumResult {
  bool ok = false;
  int load_steps = 0;           // load steps solved
  int newton_iterations = 0;    // over all load steps
  int clamped_steps = 0;        // Newton steps taken on the clamped tangent
  int factorisations = 0;       // of H, over all load steps
  bool stopped = false;         // ended by options.stop
  double max_force_n = 0;       // [N] max |f_i| over free nodes at the end
  std::string why;              // when !ok
};

// The tangent at an equilibrium: gamma^inf of every node and the reaction's derivative.
struct EquilibriumTangent {
  GammaField gamma;                                   // 9 x num_nodes, column i = vec(dx_i/dp)
  Eigen::Matrix3d force_gradient = Eigen::Matrix3d::Zero();  // dF/dp [N/m], F = springs' force on the tool node
  bool clamped = false;         // the exact tangent was indefinite; the clamped one was used
  int negative_pivots = 0;      // of the exact tangent's factorisation (LDL^T); -1 with LU
};

// The static problem of one model, its sparsity and factorisation kept between calls.
class StaticEquilibrium {
 public:
  // Throws std::invalid_argument unless the model has exactly one manipulated node.
  explicit StaticEquilibrium(const MsmModel& model);
  ~StaticEquilibrium();
  StaticEquilibrium(StaticEquilibrium&&) noexcept;
  StaticEquilibrium& operator=(StaticEquilibrium&&) noexcept;

  // Moves the tool from where x holds it to `tool` [m] and solves the equilibrium there,
  // x (3 x num_nodes, an equilibrium or the rest state) the warm start and the result.
  // On failure x is left at the last equilibrium reached.
  EquilibriumResult Solve(const Eigen::Vector3d& tool, Eigen::Matrix3Xd& x, const EquilibriumOptions& options = {});

  // gamma^inf and dF/dp at x (an equilibrium). kExact: the exact tangent, the projected
  // one only where it is indefinite (`clamped` then set); kProjected: every S replaced by
  // P(S) (S2), the operator of the loop's gamma^inf (docs/plan.md#tangent, (P9)-(P10)).
  enum class Operator { kExact, kProjected };
  EquilibriumTangent Tangent(const Eigen::Matrix3Xd& x, Operator op = Operator::kExact);

  // Factorisations of H made so far (solves and tangents).
  int factorisations() const;

  // The force the springs exert on the tool node at x [N] (the force sensor's reading).
  Eigen::Vector3d ToolForce(const Eigen::Matrix3Xd& x) const;

  // max over free nodes of |f_i(x)| [N] (springs, weight, table).
  double MaxFreeForce(const Eigen::Matrix3Xd& x) const;

  int tool_node() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Largest |(|d| - l0) / l0| over the springs at x, and its spring.
double MaxSpringStrain(const MsmModel& model, const Eigen::Matrix3Xd& x, int* spring = nullptr);

}  // namespace softservo

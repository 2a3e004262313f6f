// The static equilibrium with the tool held, as the minimum of the model's energy: the
// plan's fast path when every spring has the same K (the coarse model). Derivation, with
// the equation numbers used in the code: docs/plan.md.
//
//   (P1) E(x) = sum_s 1/2 (|d_s| - l0_s)^2 + sum_i 1/2 kappa max(0, z_t - z_i)^2 - sum_i (K^-1 w_i) . x_i
//   (P3) grad_i E = -K^-1 f_i (f: the force (1)-(2) at rest velocity), 0 on non-free nodes
//   (P4) hess E  = K^-1 H, H = -df/dx (the stiffness the direct path assembles)
//
// Newton on E: each step solves (P5) hess E delta = -grad E by block-Jacobi preconditioned
// CG from 0, to the Eisenstat-Walker tolerance (P6), stopped at negative curvature (so the
// step descends whatever the definiteness), then an Armijo line search on E (P7), the
// change of E summed without cancellation (P8). Converged when max |f_i| < tolerance.
// The oracle: StaticEquilibrium (static_equilibrium.h), the same equilibria by sparse
// LDL^T Newton on the force balance (tests/core/plan_fast_test.cc).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>

#include "core/model/msm.h"

namespace softservo {

struct NewtonCgOptions {
  double force_tolerance = 1e-10;  // [N] converged when max |f_i| (componentwise) over free nodes is below this
  int max_newton_iterations = 60;  // per solve
  int max_cg_iterations = 2000;    // per Newton step (a step that reaches it is taken as it is)
  double forcing_max = 0.5;        // eta_max of (P6)
  double armijo = 1e-4;            // c_1 of (P7)
  int max_halvings = 30;           // of the line search (P7)
  double weight_scale = 1;         // [-] the share of the weight applied (the start solve's ramp)
  std::function<bool()> stop;      // asked before every Newton step (may be empty): true ends the solve, not ok
};

struct NewtonCgResult {
  bool ok = false;
  bool stopped = false;          // ended by options.stop
  int newton_iterations = 0;
  int cg_iterations = 0;         // over all Newton steps
  int halvings = 0;              // of the line searches
  int negative_curvature = 0;    // Newton steps whose CG met negative curvature
  double max_force_n = 0;        // [N] max |f_i| over free nodes at the end
  double energy_decrease = 0;    // [m^2] E(start) - E(end), summed by (P8)
  std::string why;               // when !ok
};

class EnergyEquilibrium {
 public:
  // Whether the model has an energy (P1): one manipulated node, every spring with spring 0's K.
  static bool Applies(const MsmModel& model);
  // Throws std::invalid_argument unless Applies(model), naming what is not so.
  explicit EnergyEquilibrium(const MsmModel& model);
  ~EnergyEquilibrium();
  EnergyEquilibrium(EnergyEquilibrium&&) noexcept;
  EnergyEquilibrium& operator=(EnergyEquilibrium&&) noexcept;

  // Newton on E from x (3 x num_nodes; the tool node where x holds it, fixed nodes at
  // rest): x is the start and the result (on failure, the last iterate, which E never
  // exceeds the start's).
  NewtonCgResult Solve(Eigen::Matrix3Xd& x, const NewtonCgOptions& options = {});

  // (P1) [m^2], the weight times weight_scale.
  double Energy(const Eigen::Matrix3Xd& x, double weight_scale = 1) const;
  // (P3) into g (3 x num_nodes; 0 on non-free nodes).
  void Gradient(const Eigen::Matrix3Xd& x, Eigen::Matrix3Xd& g, double weight_scale = 1) const;
  // E(x + t delta) - E(x) by (P8) (delta 3 x num_nodes, read on free nodes only).
  double EnergyChange(const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& delta, double t,
                      double weight_scale = 1) const;
  // hess E at x (P4) times v (3 x num_nodes, read on free nodes) into hv (0 on non-free nodes).
  void HessianProduct(const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& v, Eigen::Matrix3Xd& hv);
  // max over free nodes and axes of |f_i| [N] at x (the weight times weight_scale).
  double MaxFreeForce(const Eigen::Matrix3Xd& x, double weight_scale = 1) const;

  int tool_node() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace softservo

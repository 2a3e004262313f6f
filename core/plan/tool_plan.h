// Feasibility predicted before anything moves: the quasi-static tool position that brings
// the feature closest to the desired point, on the model's static equilibrium, within the
// tool's workspace and force limit.
//
//   min_p  |x_f(p) - x_f^des|^2   s.t.  box_min <= p <= box_max,  p_z >= floor,
//                                       |F(p)| <= force_limit
// by a trust-region Gauss-Newton iteration on the tool position p (docs/plan.md#gauss-newton):
// at the equilibrium x(p), the residual r = x_f - x_f^des, its Jacobian gamma^inf_f (the
// feature's weights on the nodes' dx/dp, from the projected operator P(S) the loop's
// gamma^inf uses, (P9)) and the tool force's dF/dp (P10); each step solves the 3-variable
// problem  min |gamma_f dp + r|^2 + mu |dp|^2  with the bounds and the linearised force
// limit |F| + (F/|F|)^T dF/dp dp <= force_limit as linear constraints (every active set of
// up to three of them tried; the best feasible one kept), mu = 0 inside the trust region
// and |dp(mu)| = radius outside (P11); the radius follows the ratio of the actual to the
// predicted decrease (P12). Each trial is one equilibrium, its start predicted by
// x_u += gamma_u dp, subdivided only when that solve fails. The tool force is the springs'
// force on the tool node, what the force sensor reads. Speed plays no part.
//
// The equilibria come from Newton on the model's energy with CG (energy_equilibrium.h,
// when every spring shares K) or from the direct LDL^T / LU Newton (static_equilibrium.h,
// the oracle, and the path for non-uniform K).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/plan/energy_equilibrium.h"
#include "core/plan/static_equilibrium.h"
#include "core/util/enum_names.h"

namespace softservo {

// Where the tool may go, table frame [m]. Infinite entries: no bound.
struct ToolWorkspace {
  Eigen::Vector3d box_min = Eigen::Vector3d::Constant(-std::numeric_limits<double>::infinity());
  Eigen::Vector3d box_max = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  double floor_z = -std::numeric_limits<double>::infinity();  // the tip's lowest z (the robot's floor)
};

struct PlanTask {
  EmbeddedPoint feature;                                // on the model
  Eigen::Vector3d desired = Eigen::Vector3d::Zero();    // x_f^des [m]
  ToolWorkspace workspace;
  double force_limit = std::numeric_limits<double>::infinity();  // [N] on |F|
  double band = 1e-3;                                   // [m] feasible when the residual is within it
};

// Which equilibrium solver the plan uses (docs/plan.md).
enum class PlanSolver {
  kAuto,      // kNewtonCg when every spring shares K, else kDirect
  kNewtonCg,  // Newton on the energy, CG inner solves; the tangent by SolveStaticGammaCg
  kDirect,    // StaticEquilibrium: LDL^T (uniform K) / LU Newton with load steps; the tangent by LDL^T
};
inline constexpr EnumName<PlanSolver> kPlanSolverNames[] = {
    {PlanSolver::kAuto, "auto"}, {PlanSolver::kNewtonCg, "newton-cg"}, {PlanSolver::kDirect, "direct"}};
static_assert(NamesEveryValue(kPlanSolverNames));
constexpr const char* PlanSolverName(PlanSolver solver) { return NameOf(kPlanSolverNames, solver); }

// What the plan reports after each trial (a progress line; core has no clock).
struct PlanProgress {
  int trial = 0;                 // 1-based
  bool accepted = false;
  double feature_distance = 0;   // [m] |x_f - x_f^des| at the plan's current point
  double force_residual = 0;     // [N] max |f_i| of the trial's equilibrium
  double radius = 0;             // [m] the trust region's radius after the trial
  int newton_iterations = 0, cg_iterations = 0, factorisations = 0;  // so far
};

struct PlanOptions {
  int max_iterations = 80;      // Gauss-Newton trials (accepted or not)
  double initial_radius = 0.005;     // [m] the trust region's first radius (P12)
  double max_radius = 0.02;          // [m] its largest
  double residual_tolerance = 1e-6;  // [m] stop below this residual
  double decrease_tolerance = 1e-16; // [m^2] stop when the predicted decrease of |r|^2 is below this
  double step_tolerance = 1e-8;      // [m] stop when the step (or the radius) is shorter
  int max_subdivisions = 4;          // a trial whose single equilibrium fails: halved at most this many levels
  double gamma_tolerance = 1e-13;    // relative residual of the tangent's CG (P9) (kNewtonCg)
  int gamma_max_iterations = 20000;
  PlanSolver solver = PlanSolver::kAuto;
  EquilibriumOptions equilibrium;    // kDirect's
  NewtonCgOptions newton;            // kNewtonCg's
  std::function<bool()> stop;        // asked before every trial and Newton step (may be empty): true ends
                                     // the plan with the best point so far, not converged (a time budget)
  std::function<void(const PlanProgress&)> progress;  // after every trial (may be empty)
};

// Names of the constraints that bind at the plan's tool position: "floor", "box_min_x",
// "box_max_x", ..., "force_limit".
struct ToolPlan {
  bool solved = false;     // every equilibrium needed was found (else `reason` says which not)
  bool converged = false;  // the iteration ended by a tolerance, not by the budget or the iteration cap
  std::string stopped_by;  // "residual", "decrease", "step", "radius", "iterations", "budget", "no equilibrium"
  bool feasible = false;   // solved and residual <= band
  std::string reason;      // why (in)feasible, in words
  Eigen::Vector3d tool_start = Eigen::Vector3d::Zero(), tool_end = Eigen::Vector3d::Zero();  // [m]
  Eigen::Vector3d feature_start = Eigen::Vector3d::Zero(), feature_end = Eigen::Vector3d::Zero();  // [m]
  Eigen::Vector3d desired = Eigen::Vector3d::Zero();  // [m]
  double initial_error = 0;   // [m] |x_f(start) - x_f^des|
  double residual = 0;        // [m] |x_f(end) - x_f^des|
  double path_length = 0;     // [m] along the accepted steps
  std::vector<Eigen::Vector3d> path;  // [m] tool positions, start to end
  Eigen::Vector3d tool_force = Eigen::Vector3d::Zero();  // [N] springs' force on the tool node at the end
  double max_spring_strain = 0;  // [-] largest |(|d| - l0) / l0| at the end
  int max_strain_spring = -1;
  std::vector<std::string> binding;  // constraints active at the end
  double sigma_min = 0, sigma_max = 0;  // singular values of gamma^inf_f at the end
  Eigen::Vector3d weak_direction = Eigen::Vector3d::Zero();  // right singular vector of sigma_min
  bool clamped_tangent = false;  // some tangent used the projected operator where the exact one differs
  PlanSolver solver = PlanSolver::kAuto;  // the one used
  int iterations = 0, accepted = 0;  // Gauss-Newton trials, accepted
  int newton_iterations = 0, load_steps = 0;  // of every equilibrium solve (load steps: kDirect's)
  int cg_iterations = 0;         // of the Newton steps' CG (kNewtonCg)
  int tangent_cg_iterations = 0;  // of the tangents' CG, the largest column per tangent, summed (kNewtonCg)
  int factorisations = 0;        // of H (kDirect)
  int tangents = 0;              // tangents computed
  int subdivisions = 0;          // trials whose single equilibrium failed and were subdivided
  int failed_trials = 0;         // trials with no equilibrium even subdivided
  double largest_increment = 0;  // [m] longest tool move solved by a single equilibrium (kNewtonCg)
  double force_residual = 0;     // [N] max |f_i| of the final equilibrium
  Eigen::Matrix3Xd x;            // [m] the predicted equilibrium at tool_end (3 x num_nodes)
  GammaField gamma;              // [-] gamma^inf at x, of the projected operator (P9) (9 x num_nodes)
};

// Plans from x_start (the model's state with the tool where it starts; solved to
// equilibrium first). The model must have one manipulated node. Throws
// std::invalid_argument for kNewtonCg on a model without an energy (springs with
// different K).
ToolPlan PlanToolDisplacement(const MsmModel& model, const Eigen::Matrix3Xd& x_start, const PlanTask& task,
                              const PlanOptions& options = {});

// The 3-variable step: argmin |A dp + r|^2 + mu |dp|^2 s.t. C dp <= d (rows of C: the
// constraints), every active set of up to 3 rows tried. `active` (may be null) receives
// the rows active at the result. Exposed for its tests.
Eigen::Vector3d ConstrainedStep(const Eigen::Matrix3d& A, const Eigen::Vector3d& r, double mu,
                                const Eigen::Matrix<double, Eigen::Dynamic, 3>& C, const Eigen::VectorXd& d,
                                std::vector<int>* active = nullptr);

}  // namespace softservo

// Feasibility predicted before anything moves: the quasi-static tool position that brings
// the feature closest to the desired point, on the model's static equilibrium
// (core/plan/static_equilibrium.h), within the tool's workspace and force limit.
//
//   min_p  |x_f(p) - x_f^des|^2   s.t.  box_min <= p <= box_max,  p_z >= floor,
//                                       |F(p)| <= force_limit
// by a Gauss-Newton (Levenberg-Marquardt) iteration on the tool position p: at the
// equilibrium x(p), the residual r = x_f - x_f^des, its Jacobian gamma^inf_f (the feature's
// weights on the nodes' dx/dp) and the tool force's dF/dp; each step solves the 3-variable
// problem  min |gamma_f dp + r|^2 + mu |dp|^2  with the bounds and the linearised force
// limit |F| + (F/|F|)^T dF/dp dp <= force_limit as linear constraints (every active set of
// up to three of them tried; the best feasible one kept), is capped at max_step, and is
// accepted when the new equilibrium lowers |r| (mu / 3), else mu x 10. The tool force is
// the springs' force on the tool node, what the force sensor reads. Speed plays no part.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/plan/static_equilibrium.h"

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

struct PlanOptions {
  int max_iterations = 80;      // Gauss-Newton steps tried (accepted or not)
  double max_step = 0.005;      // [m] longest tool step
  double residual_tolerance = 1e-6;  // [m] stop below this residual
  double step_tolerance = 1e-8;      // [m] stop when the step is shorter
  EquilibriumOptions equilibrium;
};

// Names of the constraints that bind at the plan's tool position: "floor", "box_min_x",
// "box_max_x", ..., "force_limit".
struct ToolPlan {
  bool solved = false;     // every equilibrium needed was found (else `reason` says which not)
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
  bool clamped_tangent = false;  // some tangent used the clamped operator (exact one indefinite)
  int iterations = 0, accepted = 0;  // Gauss-Newton steps tried, accepted
  int newton_iterations = 0, load_steps = 0;  // of every equilibrium solve
  Eigen::Matrix3Xd x;            // [m] the predicted equilibrium at tool_end (3 x num_nodes)
};

// Plans from x_start (the model's state with the tool where it starts; solved to
// equilibrium first). The model must have one manipulated node.
ToolPlan PlanToolDisplacement(const MsmModel& model, const Eigen::Matrix3Xd& x_start, const PlanTask& task,
                              const PlanOptions& options = {});

// The 3-variable step: argmin |A dp + r|^2 + mu |dp|^2 s.t. C dp <= d (rows of C: the
// constraints), every active set of up to 3 rows tried. `active` (may be null) receives
// the rows active at the result. Exposed for its tests.
Eigen::Vector3d ConstrainedStep(const Eigen::Matrix3d& A, const Eigen::Vector3d& r, double mu,
                                const Eigen::Matrix<double, Eigen::Dynamic, 3>& C, const Eigen::VectorXd& d,
                                std::vector<int>* active = nullptr);

}  // namespace softservo

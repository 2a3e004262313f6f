#include "core/plan/tool_plan.h"

#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>

namespace softservo {
namespace {

constexpr double kActiveTolerance = 1e-7;   // [m] a bound within this is active
constexpr double kForceActiveShare = 1e-3;  // |F| within this share of the limit: it binds

struct Constraints {
  Eigen::Matrix<double, Eigen::Dynamic, 3> C;
  Eigen::VectorXd d;
  std::vector<std::string> names;
  void Add(const Eigen::Vector3d& row, double rhs, const std::string& name) {
    C.conservativeResize(C.rows() + 1, 3);
    d.conservativeResize(d.size() + 1);
    C.row(C.rows() - 1) = row.transpose();
    d[d.size() - 1] = rhs;
    names.push_back(name);
  }
};

// the workspace as rows of C dp <= d at p; the force limit linearised at F with gradient G
Constraints StepConstraints(const PlanTask& task, const Eigen::Vector3d& p, const Eigen::Vector3d& F,
                            const Eigen::Matrix3d& G) {
  static const char* kAxis[3] = {"x", "y", "z"};
  Constraints c;
  const ToolWorkspace& w = task.workspace;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(i);
    if (std::isfinite(w.box_max[i])) c.Add(e, w.box_max[i] - p[i], std::string("box_max_") + kAxis[i]);
    const bool floor_higher = i == 2 && w.floor_z >= w.box_min[2];
    if (std::isfinite(w.box_min[i]) && !floor_higher) c.Add(-e, p[i] - w.box_min[i], std::string("box_min_") + kAxis[i]);
  }
  if (std::isfinite(w.floor_z) && w.floor_z >= w.box_min[2]) c.Add(-Eigen::Vector3d::UnitZ(), p.z() - w.floor_z, "floor");
  const double f = F.norm();
  if (std::isfinite(task.force_limit) && f > 0) c.Add(G.transpose() * (F / f), task.force_limit - f, "force_limit");
  return c;
}

// the constraints that bind at p (bounds within kActiveTolerance, force within its share)
std::vector<std::string> Binding(const PlanTask& task, const Eigen::Vector3d& p, const Eigen::Vector3d& F) {
  const Constraints c = StepConstraints(task, p, F, Eigen::Matrix3d::Zero());
  std::vector<std::string> out;
  for (Eigen::Index k = 0; k < c.C.rows(); ++k) {
    const bool force = c.names[k] == "force_limit";
    if (force ? F.norm() >= (1.0 - kForceActiveShare) * task.force_limit : c.d[k] <= kActiveTolerance)
      out.push_back(c.names[k]);
  }
  return out;
}

std::string Mm(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f mm", 1e3 * v);
  return buf;
}

std::string Describe(const ToolPlan& plan, const PlanTask& task) {
  char buf[400];
  if (plan.feasible) {
    std::snprintf(buf, sizeof buf, "predicted residual %.3f mm within the %.3f mm band", 1e3 * plan.residual,
                  1e3 * task.band);
    return buf;
  }
  std::string why;
  for (const std::string& b : plan.binding) {
    if (!why.empty()) why += ", ";
    if (b == "floor") why += "the tool on its floor (z = " + Mm(task.workspace.floor_z) + ")";
    else if (b == "force_limit") {
      std::snprintf(buf, sizeof buf, "the tool force at the %.3g N limit", task.force_limit);
      why += buf;
    } else why += "the tool on its workspace box (" + b + ")";
  }
  if (why.empty()) {
    std::snprintf(buf, sizeof buf,
                  "no constraint binds: the closest the model reaches, along gamma^inf_f's weak direction "
                  "(sigma_min/sigma_max = %.3g)",
                  plan.sigma_max > 0 ? plan.sigma_min / plan.sigma_max : 0.0);
    why = buf;
  }
  std::snprintf(buf, sizeof buf, "predicted residual %.3f mm > the %.3f mm band: ", 1e3 * plan.residual,
                1e3 * task.band);
  return buf + why;
}

}  // namespace

Eigen::Vector3d ConstrainedStep(const Eigen::Matrix3d& A, const Eigen::Vector3d& r, double mu,
                                const Eigen::Matrix<double, Eigen::Dynamic, 3>& C, const Eigen::VectorXd& d,
                                std::vector<int>* active) {
  const Eigen::Matrix3d Q = A.transpose() * A + mu * Eigen::Matrix3d::Identity();
  const Eigen::Vector3d g = A.transpose() * r;
  const int k = static_cast<int>(C.rows());
  auto objective = [&](const Eigen::Vector3d& dp) { return (A * dp + r).squaredNorm() + mu * dp.squaredNorm(); };
  auto feasible = [&](const Eigen::Vector3d& dp) {
    for (int i = 0; i < k; ++i)
      if (C.row(i).dot(dp) > d[i] + 1e-12 * (1.0 + std::abs(d[i]))) return false;
    return true;
  };
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  double best_value = std::numeric_limits<double>::infinity();
  std::vector<int> best_set;
  if (feasible(best)) best_value = objective(best);
  std::vector<int> set;
  // every active set W (|W| <= 3): Q dp + C_W^T lambda = -g, C_W dp = d_W
  auto try_set = [&] {
    const int w = static_cast<int>(set.size());
    Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(3 + w, 3 + w);
    Eigen::VectorXd rhs(3 + w);
    kkt.topLeftCorner<3, 3>() = Q;
    rhs.head<3>() = -g;
    for (int j = 0; j < w; ++j) {
      kkt.block(0, 3 + j, 3, 1) = C.row(set[j]).transpose();
      kkt.block(3 + j, 0, 1, 3) = C.row(set[j]);
      rhs[3 + j] = d[set[j]];
    }
    const Eigen::FullPivLU<Eigen::MatrixXd> lu(kkt);
    if (!lu.isInvertible()) return;
    const Eigen::Vector3d dp = lu.solve(rhs).head<3>();
    if (!dp.allFinite() || !feasible(dp)) return;
    const double v = objective(dp);
    if (v < best_value) best_value = v, best = dp, best_set = set;
  };
  try_set();
  for (int a = 0; a < k; ++a) {
    set = {a};
    try_set();
    for (int b = a + 1; b < k; ++b) {
      set = {a, b};
      try_set();
      for (int c = b + 1; c < k; ++c) {
        set = {a, b, c};
        try_set();
      }
    }
  }
  if (active) *active = best_set;
  return best;
}

ToolPlan PlanToolDisplacement(const MsmModel& model, const Eigen::Matrix3Xd& x_start, const PlanTask& task,
                              const PlanOptions& o) {
  ToolPlan plan;
  StaticEquilibrium eq(model);
  const int tool = eq.tool_node();
  plan.x = x_start;
  plan.desired = task.desired;
  plan.tool_start = plan.tool_end = x_start.col(tool);
  plan.path.push_back(plan.tool_start);
  auto account = [&](const EquilibriumResult& r) {
    plan.newton_iterations += r.newton_iterations;
    plan.load_steps += r.load_steps;
  };
  const EquilibriumResult start = eq.Solve(plan.tool_start, plan.x, o.equilibrium);
  account(start);
  if (!start.ok) {
    plan.reason = "the start state has no equilibrium: " + start.why;
    return plan;
  }
  Eigen::Vector3d p = plan.tool_start;
  plan.feature_start = task.feature.Position(plan.x);
  Eigen::Vector3d r = plan.feature_start - task.desired;
  plan.initial_error = r.norm();
  Eigen::Vector3d F = eq.ToolForce(plan.x);
  EquilibriumTangent t = eq.Tangent(plan.x);
  plan.clamped_tangent = t.clamped;
  Eigen::Matrix3d J = task.feature.Gamma(t.gamma);
  const double sigma0 = Eigen::JacobiSVD<Eigen::Matrix3d>(J).singularValues()[0];
  const double mu_floor = 1e-12 * sigma0 * sigma0;
  double mu = 1e-3 * sigma0 * sigma0;
  plan.solved = true;
  Eigen::Matrix3Xd x_trial;
  for (; plan.iterations < o.max_iterations && r.norm() > o.residual_tolerance; ++plan.iterations) {
    const Constraints c = StepConstraints(task, p, F, t.force_gradient);
    Eigen::Vector3d dp = ConstrainedStep(J, r, mu, c.C, c.d);
    if (dp.norm() > o.max_step) dp *= o.max_step / dp.norm();
    if (dp.norm() < o.step_tolerance) break;
    const double predicted = r.squaredNorm() - (J * dp + r).squaredNorm();
    x_trial = plan.x;
    const EquilibriumResult e = eq.Solve(p + dp, x_trial, o.equilibrium);
    account(e);
    const Eigen::Vector3d r_trial = task.feature.Position(x_trial) - task.desired;
    const Eigen::Vector3d F_trial = eq.ToolForce(x_trial);
    const double actual = r.squaredNorm() - r_trial.squaredNorm();
    const bool within_force = !(F_trial.norm() > task.force_limit * (1.0 + kForceActiveShare));
    if (!e.ok || !within_force || !(actual > 1e-4 * predicted) || !(actual > 0)) {
      mu = std::max(10.0 * mu, mu_floor);
      if (mu > 1e8 * sigma0 * sigma0) break;
      continue;
    }
    ++plan.accepted;
    p += dp;
    plan.path_length += dp.norm();
    plan.path.push_back(p);
    plan.x = x_trial;
    r = r_trial;
    F = F_trial;
    t = eq.Tangent(plan.x);
    plan.clamped_tangent = plan.clamped_tangent || t.clamped;
    J = task.feature.Gamma(t.gamma);
    mu = std::max(mu / 3.0, mu_floor);
  }
  plan.tool_end = p;
  plan.feature_end = task.feature.Position(plan.x);
  plan.residual = r.norm();
  plan.tool_force = F;
  plan.max_spring_strain = MaxSpringStrain(model, plan.x, &plan.max_strain_spring);
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(J, Eigen::ComputeFullV);
  plan.sigma_max = svd.singularValues()[0];
  plan.sigma_min = svd.singularValues()[2];
  plan.weak_direction = svd.matrixV().col(2);
  plan.binding = Binding(task, p, F);
  plan.feasible = plan.residual <= task.band;
  plan.reason = Describe(plan, task);
  return plan;
}

}  // namespace softservo

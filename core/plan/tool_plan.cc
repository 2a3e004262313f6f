#include "core/plan/tool_plan.h"

#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <stdexcept>

#include "core/model/spring_kernel.h"  // SpringS: P(S) of (P10)
#include "core/model/static_gamma.h"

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

namespace {

// The equilibria and tangents of one plan, on the solver chosen, with its work counted
// into the plan.
class PlanEquilibria {
 public:
  PlanEquilibria(const MsmModel& m, PlanSolver solver, const PlanOptions& o, ToolPlan& plan)
      : m_(m), solver_(solver), o_(o), plan_(plan), direct_(m) {
    if (solver_ == PlanSolver::kNewtonCg) energy_.emplace(m);
    newton_ = o.newton;
    direct_options_ = o.equilibrium;
    if (o.stop) newton_.stop = direct_options_.stop = o.stop;
    tool_ = direct_.tool_node();
  }

  bool stopped() const { return stopped_; }
  int tool() const { return tool_; }

  // The start: the equilibrium with the tool where x holds it; with the energy, the weight
  // ramped (1/4, 1/2, ... then in 16ths) only when the direct solve fails.
  bool Start(Eigen::Matrix3Xd& x, std::string* why) {
    if (solver_ == PlanSolver::kDirect) {
      const EquilibriumResult r = direct_.Solve(x.col(tool_), x, direct_options_);
      Account(r);
      if (!r.ok) *why = r.why;
      return r.ok;
    }
    const Eigen::Matrix3Xd x0 = x;
    for (int pieces : {1, 4, 16}) {
      x = x0;
      bool ok = true;
      for (int j = 1; j <= pieces && ok; ++j) {
        NewtonCgOptions o = newton_;
        o.weight_scale = static_cast<double>(j) / pieces;
        const NewtonCgResult r = energy_->Solve(x, o);
        Account(r);
        ok = r.ok;
        if (!ok) *why = r.why;
      }
      if (ok || stopped_) return ok;
    }
    return false;
  }

  // The equilibrium with the tool moved from x_from's to p (x_from an equilibrium, gamma its
  // tangent) into x_out; false when none was found.
  bool Move(const Eigen::Matrix3Xd& x_from, const GammaField& gamma, const Eigen::Vector3d& p, Eigen::Matrix3Xd& x_out,
            std::string* why) {
    if (solver_ == PlanSolver::kDirect) {
      x_out = x_from;
      const EquilibriumResult r = direct_.Solve(p, x_out, direct_options_);
      Account(r);
      if (!r.ok) *why = r.why;
      return r.ok;
    }
    return MoveByEnergy(x_from, gamma, p, x_out, 0, why);
  }

  // gamma^inf and dF/dp at the equilibrium x, from the projected operator (P9)-(P10)
  EquilibriumTangent Tangent(const Eigen::Matrix3Xd& x) {
    ++plan_.tangents;
    if (solver_ == PlanSolver::kDirect) {
      const int before = direct_.factorisations();
      EquilibriumTangent t = direct_.Tangent(x, StaticEquilibrium::Operator::kProjected);
      plan_.factorisations += direct_.factorisations() - before;
      return t;
    }
    bool ok = SolveStaticGammaCg(m_, x, gamma_solver_, o_.gamma_tolerance, o_.gamma_max_iterations, 1);
    plan_.tangent_cg_iterations += gamma_solver_.last_iterations;
    if (!ok) {  // from a cold start once
      gamma_solver_.has_solution = false;
      ok = SolveStaticGammaCg(m_, x, gamma_solver_, o_.gamma_tolerance, o_.gamma_max_iterations, 1);
      plan_.tangent_cg_iterations += gamma_solver_.last_iterations;
    }
    if (!ok) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "the tangent's CG (P9) did not converge: relative residual %.3g after %d iterations",
                    gamma_solver_.last_residual, gamma_solver_.last_iterations);
      throw std::runtime_error(buf);
    }
    EquilibriumTangent t;
    t.gamma = gamma_solver_.gamma;
    t.clamped = true;
    // (P10): dF/dp = sum over the tool's springs of K P(S) (gamma_j - I)
    for (int s = 0; s < m_.num_springs; ++s) {
      const int a = m_.spring_a[s], b = m_.spring_b[s];
      if (a != tool_ && b != tool_) continue;
      const int j = a == tool_ ? b : a;
      const Eigen::Matrix3d gj = Eigen::Map<const Eigen::Matrix3d>(t.gamma.col(j).data());
      t.force_gradient += m_.spring_k.col(s).asDiagonal() * detail::SpringS(m_, x, s, true) *
                          (gj - Eigen::Matrix3d::Identity());
    }
    return t;
  }

  Eigen::Vector3d ToolForce(const Eigen::Matrix3Xd& x) const { return direct_.ToolForce(x); }
  double MaxForce(const Eigen::Matrix3Xd& x) const { return direct_.MaxFreeForce(x); }

 private:
  void Account(const EquilibriumResult& r) {
    plan_.newton_iterations += r.newton_iterations;
    plan_.load_steps += r.load_steps;
    plan_.factorisations += r.factorisations;
    stopped_ = stopped_ || r.stopped;
  }
  void Account(const NewtonCgResult& r) {
    plan_.newton_iterations += r.newton_iterations;
    plan_.cg_iterations += r.cg_iterations;
    stopped_ = stopped_ || r.stopped;
  }

  // one equilibrium from the prediction x_u += gamma_u (p - p_from); on failure the move
  // in halves, each from the last equilibrium, up to max_subdivisions levels
  bool MoveByEnergy(const Eigen::Matrix3Xd& x_from, const GammaField& gamma, const Eigen::Vector3d& p,
                    Eigen::Matrix3Xd& x_out, int depth, std::string* why) {
    const Eigen::Vector3d from = x_from.col(tool_);
    const Eigen::Vector3d dp = p - from;
    x_out = x_from;
    for (int i = 0; i < m_.num_nodes; ++i)
      if (m_.kind[i] == NodeKind::kFree) x_out.col(i) += Eigen::Map<const Eigen::Matrix3d>(gamma.col(i).data()) * dp;
    x_out.col(tool_) = p;
    const NewtonCgResult r = energy_->Solve(x_out, newton_);
    Account(r);
    if (r.ok) {
      plan_.largest_increment = std::max(plan_.largest_increment, dp.norm());
      return true;
    }
    *why = r.why;
    if (stopped_ || depth >= o_.max_subdivisions) return false;
    if (depth == 0) ++plan_.subdivisions;
    const Eigen::Vector3d mid = from + 0.5 * dp;
    Eigen::Matrix3Xd x_mid;
    return MoveByEnergy(x_from, gamma, mid, x_mid, depth + 1, why) &&
           MoveByEnergy(x_mid, gamma, p, x_out, depth + 1, why);
  }

  const MsmModel& m_;
  const PlanSolver solver_;
  const PlanOptions& o_;
  ToolPlan& plan_;
  StaticEquilibrium direct_;  // kDirect's solver; the tool force and the force residual on both
  std::optional<EnergyEquilibrium> energy_;
  StaticGammaSolver gamma_solver_;
  NewtonCgOptions newton_;
  EquilibriumOptions direct_options_;
  int tool_ = -1;
  bool stopped_ = false;
};

// (P11): the constrained step within the trust region: mu_floor inside, else the mu with
// |dp(mu)| = radius by bisection on log mu (|dp(mu)| <= 2 |J^T r| / mu bounds the search)
Eigen::Vector3d TrustRegionStep(const Eigen::Matrix3d& J, const Eigen::Vector3d& r, double mu_floor,
                                const Constraints& c, double radius) {
  Eigen::Vector3d dp = ConstrainedStep(J, r, mu_floor, c.C, c.d);
  if (dp.norm() <= radius) return dp;
  double lo = std::max(mu_floor, 1e-300), hi = std::max(2.0 * (J.transpose() * r).norm() / radius, 2.0 * lo);
  Eigen::Vector3d best = ConstrainedStep(J, r, hi, c.C, c.d);
  for (int k = 0; k < 60 && hi > lo * (1 + 1e-6); ++k) {
    const double mid = std::sqrt(lo * hi);
    const Eigen::Vector3d step = ConstrainedStep(J, r, mid, c.C, c.d);
    if (step.norm() > radius) {
      lo = mid;
    } else {
      hi = mid;
      best = step;
    }
  }
  if (best.norm() > radius) best *= radius / best.norm();
  return best;
}

}  // namespace

ToolPlan PlanToolDisplacement(const MsmModel& model, const Eigen::Matrix3Xd& x_start, const PlanTask& task,
                              const PlanOptions& o) {
  ToolPlan plan;
  plan.solver = o.solver;
  if (plan.solver == PlanSolver::kAuto)
    plan.solver = EnergyEquilibrium::Applies(model) ? PlanSolver::kNewtonCg : PlanSolver::kDirect;
  PlanEquilibria eq(model, plan.solver, o, plan);
  const int tool = eq.tool();
  plan.x = x_start;
  plan.desired = task.desired;
  plan.tool_start = plan.tool_end = x_start.col(tool);
  plan.path.push_back(plan.tool_start);
  std::string why;
  if (!eq.Start(plan.x, &why)) {
    plan.stopped_by = eq.stopped() ? "budget" : "no equilibrium";
    plan.reason = eq.stopped() ? "stopped (budget) before the start state's equilibrium"
                               : "the start state has no equilibrium: " + why;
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
  double radius = o.initial_radius;
  plan.solved = true;
  Eigen::Matrix3Xd x_trial;
  double trial_force = eq.MaxForce(plan.x);
  plan.force_residual = trial_force;
  auto report = [&](bool accepted) {
    if (!o.progress) return;
    PlanProgress pr;
    pr.trial = plan.iterations;
    pr.accepted = accepted;
    pr.feature_distance = r.norm();
    pr.force_residual = trial_force;
    pr.radius = radius;
    pr.newton_iterations = plan.newton_iterations;
    pr.cg_iterations = plan.cg_iterations;
    pr.factorisations = plan.factorisations;
    o.progress(pr);
  };
  auto stop = [&](const char* by, bool converged) {
    plan.stopped_by = by;
    plan.converged = converged;
  };
  for (;;) {
    if (r.norm() <= o.residual_tolerance) {
      stop("residual", true);
      break;
    }
    if (plan.iterations >= o.max_iterations) {
      stop("iterations", false);
      break;
    }
    if (o.stop && o.stop()) {
      stop("budget", false);
      break;
    }
    if (radius < o.step_tolerance) {
      stop("radius", true);
      break;
    }
    const Constraints c = StepConstraints(task, p, F, t.force_gradient);
    const Eigen::Vector3d dp = TrustRegionStep(J, r, mu_floor, c, radius);
    if (dp.norm() < o.step_tolerance) {
      stop("step", true);
      break;
    }
    const double predicted = r.squaredNorm() - (J * dp + r).squaredNorm();
    if (!(predicted > o.decrease_tolerance)) {
      stop("decrease", true);
      break;
    }
    ++plan.iterations;
    const bool found = eq.Move(plan.x, t.gamma, p + dp, x_trial, &why);
    if (eq.stopped()) {
      stop("budget", false);
      break;
    }
    if (!found) {
      ++plan.failed_trials;
      radius = 0.25 * dp.norm();
      report(false);
      continue;
    }
    trial_force = eq.MaxForce(x_trial);
    const Eigen::Vector3d r_trial = task.feature.Position(x_trial) - task.desired;
    const Eigen::Vector3d F_trial = eq.ToolForce(x_trial);
    const double rho = (r.squaredNorm() - r_trial.squaredNorm()) / predicted;
    const bool within_force = !(F_trial.norm() > task.force_limit * (1.0 + kForceActiveShare));
    if (!within_force || !(rho > 1e-4)) {  // (P12): rejected
      radius = 0.25 * dp.norm();
      report(false);
      continue;
    }
    ++plan.accepted;
    p += dp;
    plan.path_length += dp.norm();
    plan.path.push_back(p);
    plan.x = x_trial;
    plan.force_residual = trial_force;
    r = r_trial;
    F = F_trial;
    t = eq.Tangent(plan.x);
    plan.clamped_tangent = plan.clamped_tangent || t.clamped;
    J = task.feature.Gamma(t.gamma);
    if (rho < 0.25) radius = 0.25 * dp.norm();  // (P12)
    else if (rho > 0.75 && dp.norm() >= 0.99 * radius) radius = std::min(2.0 * radius, o.max_radius);
    report(true);
  }
  plan.tool_end = p;
  plan.gamma = t.gamma;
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
  if (!plan.converged) plan.reason += " (not converged: " + plan.stopped_by + ")";
  return plan;
}

}  // namespace softservo

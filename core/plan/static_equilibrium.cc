#include "core/plan/static_equilibrium.h"

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <Eigen/SparseLU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "core/model/spring_kernel.h"

namespace softservo {

using SparseMatrix = Eigen::SparseMatrix<double>;

struct StaticEquilibrium::Impl {
  const MsmModel& model;
  int tool = -1;
  int num_free = 0;
  std::vector<int32_t> dof;          // free node -> its index among free nodes, else -1 (num_nodes)
  std::vector<int32_t> tool_springs;  // springs with an end at the tool node
  bool uniform_k = false;            // every spring has spring 0's K: K^-1 H is symmetric
  Eigen::Vector3d inv_k = Eigen::Vector3d::Ones();  // [m/N] K^-1 of the uniform K (else 1)
  Eigen::Matrix3Xd zero_v, force;    // scratch (3 x num_nodes)
  // H (times K^-1 when uniform_k) split by node kind; m = the tool node's 3 coordinates
  SparseMatrix h_uu;                 // (3 num_free)^2
  Eigen::MatrixXd h_um;              // 3 num_free x 3
  Eigen::MatrixXd h_mu;              // 3 x 3 num_free, springs only, without K^-1
  Eigen::Matrix3d h_mm = Eigen::Matrix3d::Zero();  // springs only, without K^-1
  Eigen::SimplicialLDLT<SparseMatrix> ldlt;
  Eigen::SparseLU<SparseMatrix> lu;
  bool analyzed = false;
  bool factor_ok = false;            // the held factorisation is usable (of H at some recent x)
  double diag_scale = 1;             // mean |diagonal| of h_uu at rest (the regularisation's scale)
  int factorisations = 0;            // made so far

  explicit Impl(const MsmModel& m) : model(m) {
    if (m.manipulated.size() != 1)
      throw std::invalid_argument("StaticEquilibrium: expected exactly 1 manipulated node, got " +
                                  std::to_string(m.manipulated.size()));
    tool = m.manipulated[0];
    dof.assign(m.num_nodes, -1);
    for (int i = 0; i < m.num_nodes; ++i)
      if (m.kind[i] == NodeKind::kFree) dof[i] = num_free++;
    for (int s = 0; s < m.num_springs; ++s)
      if (m.spring_a[s] == tool || m.spring_b[s] == tool) tool_springs.push_back(s);
    uniform_k = m.num_springs > 0;
    for (int s = 1; s < m.num_springs && uniform_k; ++s) uniform_k = (m.spring_k.col(s) == m.spring_k.col(0));
    if (uniform_k) inv_k = m.spring_k.col(0).cwiseInverse();
    zero_v = Eigen::Matrix3Xd::Zero(3, m.num_nodes);
    force.resize(3, m.num_nodes);
    if (num_free > 0) {
      Assemble(m.rest_position, true);
      diag_scale = std::max(1e-300, h_uu.diagonal().cwiseAbs().mean());
    }
  }

  // the forces on every node at x (springs (2), weight, table)
  const Eigen::Matrix3Xd& Forces(const Eigen::Matrix3Xd& x) {
    ComputeForces(model, x, zero_v, nullptr, force);
    return force;
  }

  double MaxFree(const Eigen::Matrix3Xd& f) const {
    double worst = 0;
    for (int i = 0; i < model.num_nodes; ++i)
      if (dof[i] >= 0) worst = std::max(worst, f.col(i).cwiseAbs().maxCoeff());
    return worst;
  }

  // the free nodes' forces as one vector, times K^-1 when uniform_k (the right-hand side
  // of the scaled Newton system)
  Eigen::VectorXd FreeVector(const Eigen::Matrix3Xd& f) const {
    Eigen::VectorXd r(3 * num_free);
    for (int i = 0; i < model.num_nodes; ++i)
      if (dof[i] >= 0) r.segment<3>(3 * dof[i]) = f.col(i).cwiseProduct(inv_k);
    return r;
  }

  // H = -df/dx at x from (12) (clamped: each spring's S projected, SpringS (S2)) and the table, split by kind;
  // lambda added to the diagonal (the regularised step of Newton())
  void Assemble(const Eigen::Matrix3Xd& x, bool clamp, double lambda = 0) {
    std::vector<Eigen::Triplet<double>> t;
    t.reserve(static_cast<size_t>(model.num_springs) * 36 + 3 * num_free);
    h_um.setZero(3 * num_free, 3);
    h_mu.setZero(3, 3 * num_free);
    h_mm.setZero();
    auto add = [&](int row_node, int col_node, const Eigen::Matrix3d& b) {
      const int r = dof[row_node], c = dof[col_node];
      if (r >= 0 && c >= 0) {
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) t.emplace_back(3 * r + i, 3 * c + j, inv_k[i] * b(i, j));
      } else if (r >= 0 && col_node == tool) {
        h_um.block<3, 3>(3 * r, 0) += inv_k.asDiagonal() * b;
      } else if (row_node == tool && c >= 0) {
        h_mu.block<3, 3>(0, 3 * c) += b;
      } else if (row_node == tool && col_node == tool) {
        h_mm += b;
      }
    };
    for (int s = 0; s < model.num_springs; ++s) {
      const int a = model.spring_a[s], b = model.spring_b[s];
      const Eigen::Matrix3d ks = model.spring_k.col(s).asDiagonal() * detail::SpringS(model, x, s, clamp);
      add(a, a, ks);
      add(b, b, ks);
      add(a, b, -ks);
      add(b, a, -ks);
    }
    // the table: k_t on z of nodes below it; lambda on the diagonal (in the pattern always)
    for (int i = 0; i < model.num_nodes; ++i) {
      if (dof[i] < 0) continue;
      const bool pressing = model.table && model.table_z - x(2, i) > 0;
      t.emplace_back(3 * dof[i], 3 * dof[i], lambda);
      t.emplace_back(3 * dof[i] + 1, 3 * dof[i] + 1, lambda);
      t.emplace_back(3 * dof[i] + 2, 3 * dof[i] + 2, lambda + (pressing ? inv_k[2] * model.table_stiffness : 0.0));
    }
    h_uu.resize(3 * num_free, 3 * num_free);
    h_uu.setFromTriplets(t.begin(), t.end());
  }

  // factorises h_uu; false if singular. negative_pivots: of LDL^T (-1 with LU)
  bool Factorize(int* negative_pivots) {
    ++factorisations;
    if (uniform_k) {
      if (!analyzed) ldlt.analyzePattern(h_uu);
      analyzed = true;
      ldlt.factorize(h_uu);
      if (ldlt.info() != Eigen::Success) return false;
      if (negative_pivots) *negative_pivots = static_cast<int>((ldlt.vectorD().array() < 0).count());
      return true;
    }
    if (!analyzed) lu.analyzePattern(h_uu);
    analyzed = true;
    lu.factorize(h_uu);
    if (negative_pivots) *negative_pivots = -1;
    return lu.info() == Eigen::Success;
  }

  template <class Rhs>
  Eigen::MatrixXd SolveWith(const Rhs& rhs) {
    if (uniform_k) return ldlt.solve(rhs);
    return lu.solve(rhs);
  }

  void AddToFree(Eigen::Matrix3Xd& x, const Eigen::VectorXd& dx, double step) const {
    for (int i = 0; i < model.num_nodes; ++i)
      if (dof[i] >= 0) x.col(i) += step * dx.segment<3>(3 * dof[i]);
  }

  // the step dx = A^-1 f with the factorisation held (A: H at some x, perhaps clamped or
  // regularised), with a backtracking line search on |f_u|; false if it does not descend
  bool LineSearchStep(Eigen::Matrix3Xd& x, double f_norm, double* new_norm) {
    const Eigen::VectorXd dx = SolveWith(FreeVector(force));  // H dx = f: f(x + dx) ~ f - H dx = 0
    if (!dx.allFinite()) return false;
    const Eigen::Matrix3Xd x0 = x;
    for (double step = 1.0; step > 1.0 / 128; step *= 0.5) {
      x = x0;
      AddToFree(x, dx, step);
      const double trial = FreeNorm(Forces(x));
      if (std::isfinite(trial) && trial < (1.0 - 1e-4 * step) * f_norm) {
        *new_norm = trial;
        return true;
      }
    }
    x = x0;
    Forces(x);
    return false;
  }

  // H at x factorised (clamped, + lambda I), then a line-search step
  bool NewtonStep(Eigen::Matrix3Xd& x, double f_norm, bool clamp, double lambda, double* new_norm) {
    Assemble(x, clamp, lambda);
    factor_ok = Factorize(nullptr);
    return factor_ok && LineSearchStep(x, f_norm, new_norm);
  }

  double FreeNorm(const Eigen::Matrix3Xd& f) const {
    double sum = 0;
    for (int i = 0; i < model.num_nodes; ++i)
      if (dof[i] >= 0) sum += f.col(i).squaredNorm();
    return std::sqrt(sum);
  }

  // Newton at the tool position held in x. The factorisation held (the last one made, at
  // a nearby x) is used while it converges fast (|f| at least halved a step); else H is
  // factorised anew at x: exact, clamped, then regularised (H + lambda I) dx = f with
  // lambda from 1e-3 to 10 x the stiffness scale, until a step descends.
  bool Newton(Eigen::Matrix3Xd& x, const EquilibriumOptions& o, EquilibriumResult& r) {
    for (int it = 0; it <= o.max_newton_iterations; ++it) {
      Forces(x);
      r.max_force_n = MaxFree(force);
      if (!std::isfinite(r.max_force_n)) return false;
      if (r.max_force_n < o.force_tolerance) return true;
      if (it == o.max_newton_iterations) return false;
      if (o.stop && o.stop()) {
        r.stopped = true;
        return false;
      }
      const double f_norm = FreeNorm(force);
      ++r.newton_iterations;
      double new_norm = f_norm;
      if (factor_ok && LineSearchStep(x, f_norm, &new_norm) && new_norm < 0.5 * f_norm) continue;
      if (new_norm < f_norm) Forces(x);  // the held factorisation's step descended a little: keep it
      const double norm_here = FreeNorm(force);
      if (NewtonStep(x, norm_here, false, 0, &new_norm)) continue;
      ++r.clamped_steps;
      if (NewtonStep(x, norm_here, true, 0, &new_norm)) continue;
      bool moved = false;
      for (double lambda = 1e-3 * diag_scale; lambda <= 10 * diag_scale && !moved; lambda *= 10)
        moved = NewtonStep(x, norm_here, true, lambda, &new_norm);
      if (!moved) return false;
    }
    return false;
  }

  // the tool from p_from (held in x) to p_to, halving the step on failure
  bool Segment(const Eigen::Vector3d& p_from, const Eigen::Vector3d& p_to, Eigen::Matrix3Xd& x,
               const EquilibriumOptions& o, EquilibriumResult& r, int depth) {
    const Eigen::Matrix3Xd x0 = x;
    x.col(tool) = p_to;
    if (Newton(x, o, r)) {
      ++r.load_steps;
      return true;
    }
    x = x0;
    if (r.stopped || depth >= o.max_subdivisions) return false;
    const Eigen::Vector3d mid = 0.5 * (p_from + p_to);
    return Segment(p_from, mid, x, o, r, depth + 1) && Segment(mid, p_to, x, o, r, depth + 1);
  }
};

StaticEquilibrium::StaticEquilibrium(const MsmModel& model) : impl_(std::make_unique<Impl>(model)) {}
StaticEquilibrium::~StaticEquilibrium() = default;
StaticEquilibrium::StaticEquilibrium(StaticEquilibrium&&) noexcept = default;
StaticEquilibrium& StaticEquilibrium::operator=(StaticEquilibrium&&) noexcept = default;

int StaticEquilibrium::tool_node() const { return impl_->tool; }

EquilibriumResult StaticEquilibrium::Solve(const Eigen::Vector3d& tool, Eigen::Matrix3Xd& x,
                                           const EquilibriumOptions& o) {
  Impl& p = *impl_;
  EquilibriumResult r;
  if (x.cols() != p.model.num_nodes) {
    r.why = "x has " + std::to_string(x.cols()) + " columns, the model " + std::to_string(p.model.num_nodes) + " nodes";
    return r;
  }
  const int factorisations_before = p.factorisations;
  const Eigen::Vector3d start = x.col(p.tool);
  const Eigen::Vector3d delta = tool - start;
  const int steps = std::max(1, static_cast<int>(std::ceil(delta.norm() / o.max_load_step)));
  Eigen::Vector3d from = start;
  for (int k = 1; k <= steps; ++k) {
    const Eigen::Vector3d to = start + (static_cast<double>(k) / steps) * delta;
    if (!p.Segment(from, to, x, o, r, 0)) {
      r.factorisations = p.factorisations - factorisations_before;
      if (r.stopped) {
        r.why = "stopped (budget)";
        return r;
      }
      char buf[200];
      std::snprintf(buf, sizeof buf, "no equilibrium found with the tool at (%.3f, %.3f, %.3f) mm (max |f| %.3g N)",
                    1e3 * to.x(), 1e3 * to.y(), 1e3 * to.z(), r.max_force_n);
      r.why = buf;
      return r;
    }
    from = to;
  }
  r.factorisations = p.factorisations - factorisations_before;
  r.ok = true;
  return r;
}

int StaticEquilibrium::factorisations() const { return impl_->factorisations; }

EquilibriumTangent StaticEquilibrium::Tangent(const Eigen::Matrix3Xd& x, Operator op) {
  Impl& p = *impl_;
  EquilibriumTangent t;
  const bool projected = op == Operator::kProjected;
  p.Assemble(x, projected);
  bool factored = p.Factorize(&t.negative_pivots);
  t.clamped = projected;
  if (!projected && (!factored || t.negative_pivots > 0)) {
    t.clamped = true;
    p.Assemble(x, true);
    factored = p.Factorize(nullptr);
  }
  t.gamma = GammaField::Zero(9, p.model.num_nodes);
  Eigen::Map<Eigen::Matrix3d>(t.gamma.col(p.tool).data()).setIdentity();
  p.factor_ok = factored;
  if (!factored) throw std::runtime_error("StaticEquilibrium: the static problem is singular (is any node fixed?)");
  const Eigen::MatrixXd dxu = -p.SolveWith(p.h_um);  // H_uu dx_u = -H_um dp
  for (int i = 0; i < p.model.num_nodes; ++i)
    if (p.dof[i] >= 0) Eigen::Map<Eigen::Matrix3d>(t.gamma.col(i).data()) = dxu.block<3, 3>(3 * p.dof[i], 0);
  t.force_gradient = -(p.h_mm + p.h_mu * dxu);
  return t;
}

Eigen::Vector3d StaticEquilibrium::ToolForce(const Eigen::Matrix3Xd& x) const {
  return SpringForceOnNode(impl_->model, x, impl_->tool, impl_->tool_springs);
}

double StaticEquilibrium::MaxFreeForce(const Eigen::Matrix3Xd& x) const {
  Eigen::Matrix3Xd f(3, impl_->model.num_nodes);
  ComputeForces(impl_->model, x, impl_->zero_v, nullptr, f);
  return impl_->MaxFree(f);
}

double MaxSpringStrain(const MsmModel& model, const Eigen::Matrix3Xd& x, int* spring) {
  double worst = 0;
  int worst_s = -1;
  for (int s = 0; s < model.num_springs; ++s) {
    const double l0 = model.rest_length[s];
    const double e = std::abs((x.col(model.spring_b[s]) - x.col(model.spring_a[s])).norm() - l0) / l0;
    if (e > worst || worst_s < 0) worst = e, worst_s = s;
  }
  if (spring) *spring = worst_s;
  return worst;
}

}  // namespace softservo

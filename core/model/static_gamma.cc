#include "core/model/static_gamma.h"

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>

namespace softservo {
namespace {

// S_ij of (12) without K; `clamp`: the transverse coefficient 1 - l0/|d| of a compressed
// spring (negative) is replaced by 0, which keeps S positive semi-definite
inline Eigen::Matrix3d SpringS(const MsmModel& m, const Eigen::Matrix3Xd& x, int s, bool clamp) {
  const Eigen::Vector3d d = x.col(m.spring_b[s]) - x.col(m.spring_a[s]);
  const double len = d.norm(), l0 = m.rest_length[s];
  const double c1 = 1.0 - l0 / len;
  return (clamp ? std::max(0.0, c1) : c1) * Eigen::Matrix3d::Identity() + (l0 / (len * len * len)) * d * d.transpose();
}

// y = A u for one column field u (3 x N; entries of non-free nodes ignored);
// S holds SpringS of every spring (precomputed once per solve)
void Apply(const MsmModel& m, const Eigen::Matrix3Xd& x, const std::vector<Eigen::Matrix3d>& springs_s,
           const Eigen::Matrix3Xd& u, double table_ratio, Eigen::Matrix3Xd& y) {
  y.setZero(3, m.num_nodes);
  for (int s = 0; s < m.num_springs; ++s) {
    const int a = m.spring_a[s], b = m.spring_b[s];
    const bool fa = m.kind[a] == NodeKind::kFree, fb = m.kind[b] == NodeKind::kFree;
    if (!fa && !fb) continue;
    const Eigen::Matrix3d& S = springs_s[s];
    const Eigen::Vector3d ua = fa ? Eigen::Vector3d(u.col(a)) : Eigen::Vector3d::Zero();
    const Eigen::Vector3d ub = fb ? Eigen::Vector3d(u.col(b)) : Eigen::Vector3d::Zero();
    const Eigen::Vector3d Sd = S * (ua - ub);
    if (fa) y.col(a) += Sd;
    if (fb) y.col(b) -= Sd;
  }
  if (m.table)
    for (int i = 0; i < m.num_nodes; ++i)
      if (m.kind[i] == NodeKind::kFree && m.table_z - x(2, i) > 0) y(2, i) += table_ratio * u(2, i);
}

}  // namespace

namespace {

bool Solve(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol, int max_iter,
           bool clamp) {
  if (m.manipulated.size() != 1) throw std::invalid_argument("SolveStaticGammaCg: expected one manipulated node");
  for (int s = 1; s < m.num_springs; ++s)
    if (m.spring_k.col(s) != m.spring_k.col(0))
      throw std::invalid_argument("SolveStaticGammaCg: springs must share one K (use StaticGamma)");
  const int n = m.num_nodes, man = m.manipulated[0];
  const Eigen::Vector3d k = m.spring_k.col(0);
  const double table_ratio = m.table_stiffness / k.z();
  if (!solver.has_solution) solver.gamma = GammaField::Zero(9, n);
  // block-Jacobi preconditioner
  solver.block_inverse.assign(n, Eigen::Matrix3d::Zero());
  std::vector<Eigen::Matrix3d> diag(n, Eigen::Matrix3d::Zero());
  std::vector<Eigen::Matrix3d> springs_s(m.num_springs);
  for (int s = 0; s < m.num_springs; ++s) {
    springs_s[s] = SpringS(m, x, s, clamp);
    const Eigen::Matrix3d& S = springs_s[s];
    diag[m.spring_a[s]] += S;
    diag[m.spring_b[s]] += S;
  }
  for (int i = 0; i < n; ++i) {
    if (m.kind[i] != NodeKind::kFree) continue;
    if (m.table && m.table_z - x(2, i) > 0) diag[i](2, 2) += table_ratio;
    const Eigen::Matrix3d inv = diag[i].inverse();
    solver.block_inverse[i] = inv.allFinite() ? inv : Eigen::Matrix3d::Identity();
  }
  bool ok = true;
  solver.last_negative_curvature = false;
  int worst_iter = 0;
  double worst_res = 0;
  Eigen::Matrix3Xd u(3, n), b(3, n), known(3, n), Au(3, n);
  GammaField next = solver.gamma;  // committed only if all three columns converge
  for (int c = 0; c < 3 && ok; ++c) {
    // right-hand side: -A_(free, m) e_c = S_im e_c on neighbours of m
    known.setZero();
    known.col(man) = Eigen::Vector3d::Unit(c);
    b.setZero();
    for (int s = 0; s < m.num_springs; ++s) {
      const int a = m.spring_a[s], bb = m.spring_b[s];
      if (a == man && m.kind[bb] == NodeKind::kFree) b.col(bb) += springs_s[s] * known.col(man);
      if (bb == man && m.kind[a] == NodeKind::kFree) b.col(a) += springs_s[s] * known.col(man);
    }
    for (int i = 0; i < n; ++i) u.col(i) = solver.gamma.col(i).segment<3>(3 * c);
    for (int i = 0; i < n; ++i)
      if (m.kind[i] != NodeKind::kFree) u.col(i).setZero();
    Apply(m, x, springs_s, u, table_ratio, Au);
    solver.r = b - Au;
    for (int i = 0; i < n; ++i)
      if (m.kind[i] != NodeKind::kFree) solver.r.col(i).setZero();
    const double bnorm = std::max(b.norm(), 1e-300);
    solver.z.resize(3, n);
    for (int i = 0; i < n; ++i) solver.z.col(i) = solver.block_inverse[i] * solver.r.col(i);
    solver.p = solver.z;
    double rz = (solver.r.array() * solver.z.array()).sum();
    int it = 0;
    double res = solver.r.norm() / bnorm;
    for (; it < max_iter && res > tol; ++it) {
      Apply(m, x, springs_s, solver.p, table_ratio, solver.q);
      const double pq = (solver.p.array() * solver.q.array()).sum();
      if (!(pq > 0)) {  // negative curvature: compressed springs make A indefinite
        ok = false;
        solver.last_negative_curvature = true;
        break;
      }
      const double alpha = rz / pq;
      u += alpha * solver.p;
      solver.r -= alpha * solver.q;
      for (int i = 0; i < n; ++i) solver.z.col(i) = solver.block_inverse[i] * solver.r.col(i);
      const double rz_new = (solver.r.array() * solver.z.array()).sum();
      solver.p = solver.z + (rz_new / rz) * solver.p;
      rz = rz_new;
      res = solver.r.norm() / bnorm;
    }
    if (res > tol) ok = false;
    worst_iter = std::max(worst_iter, it);
    worst_res = std::max(worst_res, res);
    for (int i = 0; i < n; ++i) next.col(i).segment<3>(3 * c) = u.col(i);
  }
  if (ok) solver.gamma = next;
  // known values
  for (int i = 0; i < n; ++i)
    if (m.kind[i] == NodeKind::kFixed) solver.gamma.col(i).setZero();
  solver.gamma.col(man).setZero();
  solver.gamma(0, man) = solver.gamma(4, man) = solver.gamma(8, man) = 1.0;
  solver.last_iterations = worst_iter;
  solver.last_residual = worst_res;
  solver.last_ok = ok;
  solver.has_solution = solver.has_solution || ok;
  return ok;
}

}  // namespace

bool SolveStaticGammaCg(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol,
                        int max_iter, bool clamp_on_negative_curvature) {
  solver.last_clamped = false;
  if (Solve(m, x, solver, tol, max_iter, false)) return true;
  if (!clamp_on_negative_curvature || !solver.last_negative_curvature) return false;
  solver.last_clamped = true;
  return Solve(m, x, solver, tol, max_iter, true);
}

}  // namespace softservo

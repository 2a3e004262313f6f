#include "core/model/static_gamma.h"

#include <Eigen/Dense>
#include <array>
#include <atomic>
#include <functional>
#include <thread>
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

// One column's CG (the right-hand side of column c of gamma, its iterate and residuals).
struct ColumnCg {
  int c = 0;
  Eigen::Matrix3Xd u, b, r, z, p, q;
  double rz = 0, res = 0, bnorm = 1;
  int it = 0;
  bool running = true, negative_curvature = false;
  bool abandoned = false;  // stopped because a column before it failed (its result is not used)
};

// Block-Jacobi preconditioning z = D^-1 r.
void Precondition(const std::vector<Eigen::Matrix3d>& block_inverse, const Eigen::Matrix3Xd& r, Eigen::Matrix3Xd& z) {
  for (int i = 0; i < static_cast<int>(block_inverse.size()); ++i) z.col(i) = block_inverse[i] * r.col(i);
}

// CG on the given columns together: one pass over the springs applies A to every running
// column (y_c += S (u_c,a - u_c,b) spring by spring, the same arithmetic in the same order
// as Apply on one column), so that each column's iterates are those of its own solve,
// bit for bit, whichever columns share the pass. A column ends converged, at max_iter or
// at a negative curvature (failed); the solve's outcome is that of the columns in order
// up to the first failed one, as if they were solved one after the other, so a failed
// column abandons the columns after it (in any group: `first_failed` is shared) and the
// columns before it run to their own end.
void SolveColumns(const MsmModel& m, const Eigen::Matrix3Xd& x, const std::vector<Eigen::Matrix3d>& springs_s,
                  const std::vector<Eigen::Matrix3d>& block_inverse, double table_ratio, double tol, int max_iter,
                  std::vector<ColumnCg*> cols, std::atomic<int>& first_failed) {
  auto fail = [&](const ColumnCg* k) {
    int cur = first_failed.load();
    while (k->c < cur && !first_failed.compare_exchange_weak(cur, k->c)) {
    }
  };
  const int n = m.num_nodes;
  std::vector<ColumnCg*> live;
  auto apply_live = [&](bool to_q) {
    for (ColumnCg* k : live) (to_q ? k->q : k->r).setZero(3, n);
    for (int s = 0; s < m.num_springs; ++s) {
      const int a = m.spring_a[s], b = m.spring_b[s];
      const bool fa = m.kind[a] == NodeKind::kFree, fb = m.kind[b] == NodeKind::kFree;
      if (!fa && !fb) continue;
      const Eigen::Matrix3d& S = springs_s[s];
      for (ColumnCg* k : live) {
        const Eigen::Matrix3Xd& u = to_q ? k->p : k->u;
        Eigen::Matrix3Xd& y = to_q ? k->q : k->r;
        const Eigen::Vector3d ua = fa ? Eigen::Vector3d(u.col(a)) : Eigen::Vector3d::Zero();
        const Eigen::Vector3d ub = fb ? Eigen::Vector3d(u.col(b)) : Eigen::Vector3d::Zero();
        const Eigen::Vector3d Sd = S * (ua - ub);
        if (fa) y.col(a) += Sd;
        if (fb) y.col(b) -= Sd;
      }
    }
    if (m.table)
      for (int i = 0; i < n; ++i)
        if (m.kind[i] == NodeKind::kFree && m.table_z - x(2, i) > 0)
          for (ColumnCg* k : live) (to_q ? k->q : k->r)(2, i) += table_ratio * (to_q ? k->p : k->u)(2, i);
  };
  // r = b - A u (A u is formed in r first)
  live = cols;
  apply_live(false);
  for (ColumnCg* k : cols) {
    k->r = k->b - k->r;
    for (int i = 0; i < n; ++i)
      if (m.kind[i] != NodeKind::kFree) k->r.col(i).setZero();
    k->bnorm = std::max(k->b.norm(), 1e-300);
    k->z.resize(3, n);
    Precondition(block_inverse, k->r, k->z);
    k->p = k->z;
    k->rz = (k->r.array() * k->z.array()).sum();
    k->it = 0;
    k->res = k->r.norm() / k->bnorm;
    k->running = k->res > tol && max_iter > 0;
    if (k->res > tol && max_iter <= 0) fail(k);
  }
  for (;;) {
    live.clear();
    const int failed = first_failed.load();
    for (ColumnCg* k : cols) {
      if (k->running && k->c > failed) {
        k->running = false;
        k->abandoned = true;
      }
      if (k->running) live.push_back(k);
    }
    if (live.empty()) break;
    apply_live(true);
    for (ColumnCg* k : live) {
      const double pq = (k->p.array() * k->q.array()).sum();
      if (!(pq > 0)) {  // negative curvature: compressed springs make A indefinite
        k->negative_curvature = true;
        k->running = false;
        fail(k);
        continue;
      }
      const double alpha = k->rz / pq;
      k->u += alpha * k->p;
      k->r -= alpha * k->q;
      Precondition(block_inverse, k->r, k->z);
      const double rz_new = (k->r.array() * k->z.array()).sum();
      k->p = k->z + (rz_new / k->rz) * k->p;
      k->rz = rz_new;
      k->res = k->r.norm() / k->bnorm;
      ++k->it;
      k->running = k->it < max_iter && k->res > tol;
      if (!k->running && k->res > tol) fail(k);
    }
  }
}

bool Solve(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol, int max_iter,
           bool clamp, int threads) {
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
  solver.last_negative_curvature = false;
  std::array<ColumnCg, 3> cols;
  for (int c = 0; c < 3; ++c) {
    ColumnCg& col = cols[c];
    col.c = c;
    // right-hand side: -A_(free, m) e_c = S_im e_c on neighbours of m
    col.b = Eigen::Matrix3Xd::Zero(3, n);
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(c);
    for (int s = 0; s < m.num_springs; ++s) {
      const int a = m.spring_a[s], bb = m.spring_b[s];
      if (a == man && m.kind[bb] == NodeKind::kFree) col.b.col(bb) += springs_s[s] * e;
      if (bb == man && m.kind[a] == NodeKind::kFree) col.b.col(a) += springs_s[s] * e;
    }
    col.u.resize(3, n);
    for (int i = 0; i < n; ++i) col.u.col(i) = solver.gamma.col(i).segment<3>(3 * c);
    for (int i = 0; i < n; ++i)
      if (m.kind[i] != NodeKind::kFree) col.u.col(i).setZero();
  }
  // the columns are independent: one thread solves {0, 1} (sharing the spring pass), a
  // second {2}; or one thread all three. Each column's arithmetic is the same either way,
  // and so is the outcome (below: the columns in order up to the first failed one).
  std::atomic<int> first_failed{3};
  if (threads >= 2) {
    std::thread second(SolveColumns, std::cref(m), std::cref(x), std::cref(springs_s), std::cref(solver.block_inverse),
                       table_ratio, tol, max_iter, std::vector<ColumnCg*>{&cols[2]}, std::ref(first_failed));
    SolveColumns(m, x, springs_s, solver.block_inverse, table_ratio, tol, max_iter, {&cols[0], &cols[1]},
                 first_failed);
    second.join();
  } else {
    SolveColumns(m, x, springs_s, solver.block_inverse, table_ratio, tol, max_iter, {&cols[0], &cols[1], &cols[2]},
                 first_failed);
  }
  bool ok = true;
  int worst_iter = 0;
  double worst_res = 0;
  for (const ColumnCg& col : cols) {  // as the columns one after the other would end
    worst_iter = std::max(worst_iter, col.it);
    worst_res = std::max(worst_res, col.res);
    if (col.negative_curvature || col.res > tol) {
      ok = false;
      solver.last_negative_curvature = col.negative_curvature;
      break;
    }
  }
  if (ok)  // committed only if all three columns converge
    for (int c = 0; c < 3; ++c)
      for (int i = 0; i < n; ++i) solver.gamma.col(i).segment<3>(3 * c) = cols[c].u.col(i);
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
                        int max_iter, bool clamp_on_negative_curvature, int threads) {
  solver.last_clamped = false;
  if (Solve(m, x, solver, tol, max_iter, false, threads)) return true;
  if (!clamp_on_negative_curvature || !solver.last_negative_curvature) return false;
  solver.last_clamped = true;
  return Solve(m, x, solver, tol, max_iter, true, threads);
}

}  // namespace softservo

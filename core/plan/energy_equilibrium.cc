#include "core/plan/energy_equilibrium.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

namespace softservo {

// Vectors of the free nodes are 3 x (n + 1) matrices: column i of node i (0 on non-free
// nodes), column n a scratch column that the spring pass writes a non-free end's terms to
// (zeroed after each pass), so the pass has no branch.
struct EnergyEquilibrium::Impl {
  const MsmModel& model;
  int n = 0;
  int tool = -1;
  std::vector<uint8_t> free;          // (n) 1 on free nodes
  Eigen::Vector3d k = Eigen::Vector3d::Ones(), inv_k = Eigen::Vector3d::Ones();  // [N/m], [m/N] the uniform K
  double kappa = 0;                   // [-] k_t / k_z (P1)
  Eigen::Matrix3Xd scaled_weight;     // [m] K^-1 w_i on free nodes, 0 elsewhere (3 x n)
  // the springs with a free end: their ends (read) and where their terms go (write: n for a non-free end)
  std::vector<int32_t> spring, read_a, read_b, write_a, write_b;
  std::vector<double> l0;             // [m] their rest lengths
  std::vector<double> s6;             // [-] S (P4) of each at the point set: xx, xy, xz, yy, yz, zz
  std::vector<int32_t> pressing;      // free nodes below the table top at the point set
  std::vector<Eigen::Matrix3d> block_inverse;  // (n) the preconditioner's blocks (identity off free nodes, unused)
  Eigen::Matrix3Xd zero_v;            // 0 velocities (3 x n)
  mutable Eigen::Matrix3Xd force;     // scratch (3 x n)
  Eigen::Matrix3Xd g, r, z, p, q, delta;  // 3 x (n + 1)

  explicit Impl(const MsmModel& m) : model(m), n(m.num_nodes) {
    std::string why;
    if (m.manipulated.size() != 1)
      why = "expected exactly 1 manipulated node, got " + std::to_string(m.manipulated.size());
    else if (m.num_springs == 0)
      why = "the model has no spring";
    for (int s = 1; s < m.num_springs && why.empty(); ++s)
      if (m.spring_k.col(s) != m.spring_k.col(0))
        why = "spring " + std::to_string(s) + "'s K differs from spring 0's (no energy: use StaticEquilibrium)";
    if (!why.empty()) throw std::invalid_argument("EnergyEquilibrium: " + why);
    tool = m.manipulated[0];
    k = m.spring_k.col(0);
    inv_k = k.cwiseInverse();
    kappa = m.table ? m.table_stiffness * inv_k.z() : 0.0;
    free.assign(n, 0);
    scaled_weight = Eigen::Matrix3Xd::Zero(3, n);
    for (int i = 0; i < n; ++i)
      if (m.kind[i] == NodeKind::kFree) {
        free[i] = 1;
        scaled_weight.col(i) = m.weight.col(i).cwiseProduct(inv_k);
      }
    for (int s = 0; s < m.num_springs; ++s) {
      const int a = m.spring_a[s], b = m.spring_b[s];
      if (!free[a] && !free[b]) continue;
      spring.push_back(s);
      read_a.push_back(a);
      read_b.push_back(b);
      write_a.push_back(free[a] ? a : n);
      write_b.push_back(free[b] ? b : n);
      l0.push_back(m.rest_length[s]);
    }
    s6.resize(6 * spring.size());
    block_inverse.assign(n, Eigen::Matrix3d::Identity());
    pressing.reserve(n);
    zero_v = Eigen::Matrix3Xd::Zero(3, n);
    force.resize(3, n);
    for (Eigen::Matrix3Xd* v : {&g, &r, &z, &p, &q, &delta}) v->setZero(3, n + 1);
  }

  // ---------------------------------------------------------------- (P1)-(P3)

  double Energy(const Eigen::Matrix3Xd& x, double weight_scale) const {
    double e = 0;
    for (size_t t = 0; t < spring.size(); ++t) {
      const double stretch = (x.col(read_b[t]) - x.col(read_a[t])).norm() - l0[t];
      e += 0.5 * stretch * stretch;
    }
    for (int i = 0; i < n; ++i) {
      if (!free[i]) continue;
      const double pen = model.table ? std::max(0.0, model.table_z - x(2, i)) : 0.0;
      e += 0.5 * kappa * pen * pen - weight_scale * scaled_weight.col(i).dot(x.col(i));
    }
    return e;
  }

  // (P3) into out (3 x (n + 1) or 3 x n; columns past n untouched); returns max |f_i| [N]
  double Gradient(const Eigen::Matrix3Xd& x, double weight_scale, Eigen::Matrix3Xd& out) const {
    ComputeForces(model, x, zero_v, nullptr, force);  // springs (2), weight, table: the plain kernel
    double worst = 0;
    for (int i = 0; i < n; ++i) {
      if (!free[i]) {
        out.col(i).setZero();
        continue;
      }
      const Eigen::Vector3d f = force.col(i) + (weight_scale - 1.0) * model.weight.col(i);
      worst = std::max(worst, f.cwiseAbs().maxCoeff());
      out.col(i) = -f.cwiseProduct(inv_k);
    }
    return worst;
  }

  // (P8): E(x + t delta) - E(x), delta 3 x (n + 1) with 0 on non-free nodes
  double EnergyChange(const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& d, double t, double weight_scale) const {
    double sum = 0;
    for (size_t s = 0; s < spring.size(); ++s) {
      const int a = read_a[s], b = read_b[s];
      const Eigen::Vector3d dv = x.col(b) - x.col(a);
      const Eigen::Vector3d e = t * (d.col(b) - d.col(a));
      const double len = dv.norm(), len_new = (dv + e).norm();
      const double dlen = e.dot(2.0 * dv + e) / (len_new + len);
      sum += 0.5 * dlen * (len_new + len - 2.0 * l0[s]);
    }
    for (int i = 0; i < n; ++i) {
      if (!free[i]) continue;
      const Eigen::Vector3d step = t * d.col(i);
      if (model.table) {
        const double pen = model.table_z - x(2, i), pen_new = pen - step.z();
        const double q0 = std::max(0.0, pen), q1 = std::max(0.0, pen_new);
        const double dq = (pen > 0 && pen_new > 0) ? -step.z() : q1 - q0;
        sum += 0.5 * kappa * dq * (q1 + q0);
      }
      sum -= weight_scale * scaled_weight.col(i).dot(step);
    }
    return sum;
  }

  // ---------------------------------------------------------------- (P4), the preconditioner

  // S of every spring with a free end at x, the pressing nodes, and the block-Jacobi
  // preconditioner from P(S) (S2) and the table (docs/plan.md#newton)
  void SetPoint(const Eigen::Matrix3Xd& x) {
    std::vector<Eigen::Matrix3d>& blocks = block_inverse;
    for (int i = 0; i < n; ++i) blocks[i].setZero();
    for (size_t t = 0; t < spring.size(); ++t) {
      const Eigen::Vector3d d = x.col(read_b[t]) - x.col(read_a[t]);
      const double len = d.norm();
      const Eigen::Vector3d u = d / len;
      const double c = 1.0 - l0[t] / len;
      const Eigen::Matrix3d nn = u * u.transpose();
      const Eigen::Matrix3d S = c * Eigen::Matrix3d::Identity() + (1.0 - c) * nn;  // (S1)
      double* h = s6.data() + 6 * t;
      h[0] = S(0, 0), h[1] = S(0, 1), h[2] = S(0, 2), h[3] = S(1, 1), h[4] = S(1, 2), h[5] = S(2, 2);
      const Eigen::Matrix3d P = nn + std::max(0.0, c) * (Eigen::Matrix3d::Identity() - nn);  // (S2)
      if (free[read_a[t]]) blocks[read_a[t]] += P;
      if (free[read_b[t]]) blocks[read_b[t]] += P;
    }
    pressing.clear();
    if (model.table)
      for (int i = 0; i < n; ++i)
        if (free[i] && model.table_z - x(2, i) > 0) pressing.push_back(i);
    for (int i : pressing) blocks[i](2, 2) += kappa;
    for (int i = 0; i < n; ++i) {
      if (!free[i]) {
        blocks[i].setZero();
        continue;
      }
      const Eigen::Matrix3d inv = blocks[i].inverse();
      blocks[i] = inv.allFinite() ? inv : Eigen::Matrix3d::Identity();
    }
  }

  // y = hess E v at the point set (v, y: 3 x (n + 1), v 0 off free nodes)
  void Product(const Eigen::Matrix3Xd& v, Eigen::Matrix3Xd& y) const {
    y.setZero();
    const double* vp = v.data();
    double* yp = y.data();
    const double* h = s6.data();
    const int count = static_cast<int>(spring.size());
    for (int t = 0; t < count; ++t, h += 6) {
      const double* va = vp + 3 * read_a[t];
      const double* vb = vp + 3 * read_b[t];
      const double d0 = va[0] - vb[0], d1 = va[1] - vb[1], d2 = va[2] - vb[2];
      const double s0 = h[0] * d0 + h[1] * d1 + h[2] * d2;
      const double s1 = h[1] * d0 + h[3] * d1 + h[4] * d2;
      const double s2 = h[2] * d0 + h[4] * d1 + h[5] * d2;
      double* ya = yp + 3 * write_a[t];
      double* yb = yp + 3 * write_b[t];
      ya[0] += s0, ya[1] += s1, ya[2] += s2;
      yb[0] -= s0, yb[1] -= s1, yb[2] -= s2;
    }
    y.col(n).setZero();
    for (int i : pressing) y(2, i) += kappa * v(2, i);
  }

  void Precondition(const Eigen::Matrix3Xd& in, Eigen::Matrix3Xd& out) const {
    for (int i = 0; i < n; ++i) out.col(i) = block_inverse[i] * in.col(i);  // (0 blocks off free nodes)
    out.col(n).setZero();
  }

  static double Dot(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) { return (a.array() * b.array()).sum(); }

  // (P5)-(P6): delta ~ -hess^-1 g by preconditioned CG from 0 to |hess delta + g| <= eta |g|,
  // stopped at negative curvature (Steihaug). Returns the iterations; *negative set if met.
  int Cg(double eta, int max_iter, bool* negative) {
    *negative = false;
    delta.setZero();
    r = -g;
    Precondition(r, z);
    p = z;
    double rz = Dot(r, z);
    const double target = eta * g.norm();
    int it = 0;
    for (; it < max_iter; ++it) {
      Product(p, q);
      const double pq = Dot(p, q);
      if (!(pq > 0)) {
        *negative = true;
        if (it == 0) delta = p;  // the preconditioned steepest descent -M^-1 g
        return it + 1;
      }
      const double alpha = rz / pq;
      delta += alpha * p;
      r -= alpha * q;
      if (r.norm() <= target) return it + 1;
      Precondition(r, z);
      const double rz_new = Dot(r, z);
      p = z + (rz_new / rz) * p;
      rz = rz_new;
    }
    return it;
  }

  // Newton on E (docs/plan.md#newton)
  NewtonCgResult Solve(Eigen::Matrix3Xd& x, const NewtonCgOptions& o) {
    NewtonCgResult res;
    const double w = o.weight_scale;
    res.max_force_n = Gradient(x, w, g);
    g.col(n).setZero();
    double g_norm_prev = 0, eta_prev = o.forcing_max;
    // the linear solves need no more than this |hess delta + g| (K-scaled, 2-norm): a tenth of the tolerance
    const double g_floor = 0.1 * o.force_tolerance / k.maxCoeff();
    for (int it = 0;; ++it) {
      if (!std::isfinite(res.max_force_n)) {
        res.why = "a non-finite force";
        return res;
      }
      if (res.max_force_n < o.force_tolerance) {
        res.ok = true;
        return res;
      }
      if (it >= o.max_newton_iterations) {
        char buf[160];
        std::snprintf(buf, sizeof buf, "Newton did not converge in %d steps (max |f| %.3g N)", o.max_newton_iterations,
                      res.max_force_n);
        res.why = buf;
        return res;
      }
      if (o.stop && o.stop()) {
        res.stopped = true;
        res.why = "stopped (budget)";
        return res;
      }
      const double g_norm = g.norm();
      // (P6): Eisenstat-Walker, choice 2
      double eta = o.forcing_max;
      if (it > 0) {
        const double ratio = g_norm / g_norm_prev;
        eta = 0.9 * ratio * ratio;
        const double safeguard = 0.9 * eta_prev * eta_prev;
        if (safeguard > 0.1) eta = std::max(eta, safeguard);
        eta = std::min(eta, o.forcing_max);
      }
      eta = std::min(o.forcing_max, std::max(eta, g_floor / g_norm));
      SetPoint(x);
      bool negative = false;
      res.cg_iterations += Cg(eta, o.max_cg_iterations, &negative);
      res.negative_curvature += negative;
      ++res.newton_iterations;
      double slope = Dot(g, delta);
      if (!(slope < 0)) {  // (not expected from CG from 0; a safeguard) the preconditioned steepest descent
        Precondition(g, delta);
        delta = -delta;
        slope = Dot(g, delta);
      }
      if (!(slope < 0)) {
        res.why = "no descent direction";
        return res;
      }
      // (P7): Armijo on E, the change by (P8)
      double t = 1.0, change = 0;
      int halvings = 0;
      for (;; ++halvings, t *= 0.5) {
        if (halvings > o.max_halvings) {
          char buf[160];
          std::snprintf(buf, sizeof buf, "the line search on E failed (max |f| %.3g N)", res.max_force_n);
          res.why = buf;
          return res;
        }
        change = EnergyChange(x, delta, t, w);
        if (std::isfinite(change) && change <= o.armijo * t * slope) break;
      }
      res.halvings += halvings;
      res.energy_decrease -= change;
      for (int i = 0; i < n; ++i)
        if (free[i]) x.col(i) += t * delta.col(i);
      g_norm_prev = g_norm;
      eta_prev = eta;
      res.max_force_n = Gradient(x, w, g);
      g.col(n).setZero();
    }
  }
};

bool EnergyEquilibrium::Applies(const MsmModel& m) {
  if (m.manipulated.size() != 1 || m.num_springs == 0) return false;
  for (int s = 1; s < m.num_springs; ++s)
    if (m.spring_k.col(s) != m.spring_k.col(0)) return false;
  return true;
}

EnergyEquilibrium::EnergyEquilibrium(const MsmModel& model) : impl_(std::make_unique<Impl>(model)) {}
EnergyEquilibrium::~EnergyEquilibrium() = default;
EnergyEquilibrium::EnergyEquilibrium(EnergyEquilibrium&&) noexcept = default;
EnergyEquilibrium& EnergyEquilibrium::operator=(EnergyEquilibrium&&) noexcept = default;

int EnergyEquilibrium::tool_node() const { return impl_->tool; }

NewtonCgResult EnergyEquilibrium::Solve(Eigen::Matrix3Xd& x, const NewtonCgOptions& options) {
  if (x.cols() != impl_->n) {
    NewtonCgResult r;
    r.why = "x has " + std::to_string(x.cols()) + " columns, the model " + std::to_string(impl_->n) + " nodes";
    return r;
  }
  return impl_->Solve(x, options);
}

double EnergyEquilibrium::Energy(const Eigen::Matrix3Xd& x, double weight_scale) const {
  return impl_->Energy(x, weight_scale);
}

void EnergyEquilibrium::Gradient(const Eigen::Matrix3Xd& x, Eigen::Matrix3Xd& g, double weight_scale) const {
  g.resize(3, impl_->n);
  impl_->Gradient(x, weight_scale, g);
}

double EnergyEquilibrium::EnergyChange(const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& delta, double t,
                                       double weight_scale) const {
  Eigen::Matrix3Xd d = Eigen::Matrix3Xd::Zero(3, impl_->n + 1);
  for (int i = 0; i < impl_->n; ++i)
    if (impl_->free[i]) d.col(i) = delta.col(i);
  return impl_->EnergyChange(x, d, t, weight_scale);
}

void EnergyEquilibrium::HessianProduct(const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& v, Eigen::Matrix3Xd& hv) {
  Impl& p = *impl_;
  p.SetPoint(x);
  Eigen::Matrix3Xd in = Eigen::Matrix3Xd::Zero(3, p.n + 1), out(3, p.n + 1);
  for (int i = 0; i < p.n; ++i)
    if (p.free[i]) in.col(i) = v.col(i);
  p.Product(in, out);
  hv = out.leftCols(p.n);
}

double EnergyEquilibrium::MaxFreeForce(const Eigen::Matrix3Xd& x, double weight_scale) const {
  Eigen::Matrix3Xd g(3, impl_->n);
  return impl_->Gradient(x, weight_scale, g);
}

}  // namespace softservo

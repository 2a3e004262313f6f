#include "sim/truth_implicit.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "core/util/two_threads.h"

namespace softservo::sim {

struct ImplicitTruth::Work {
  int n = 0, ns = 0;
  Eigen::Vector3d kdir, inv_kdir;        // K0 (max component 1) and its inverse
  Eigen::VectorXd c;                     // c_s: K_s = c_s K0 (num_springs)
  std::vector<uint8_t> constrained;      // fixed or manipulated
  int tip = -1;
  Eigen::Vector3d tip_next = Eigen::Vector3d::Zero();
  // per step
  Eigen::Matrix3Xd zero_v, f;
  Eigen::VectorXd alpha;
  Eigen::Matrix4Xd ep;                   // per spring: sqrt(c (1 - a)) d^, c a
  Eigen::Matrix3Xd acc[2];               // the two spring halves' parts of A w
  Eigen::Matrix3Xd diag, b, u, r, z, p, q, minv;
  double threshold2 = 0;
  double weight_norm = 0;
  // partial sums of the two halves
  double rz[2] = {0, 0}, rr[2] = {0, 0}, pq[2] = {0, 0};
  int iterations = 0;
  WorkerPair pair;
  SpinBarrier barrier;

  int NodeBegin(int t) const { return t == 0 ? 0 : n / 2; }
  int NodeEnd(int t) const { return t == 0 ? n / 2 : n; }
  int SpringBegin(int t) const { return t == 0 ? 0 : ns / 2; }
  int SpringEnd(int t) const { return t == 0 ? ns / 2 : ns; }

  // half t's springs' part of A w: acc[t] = sum of +-c S_s (w_a - w_b) (in spring order)
  void SpringProducts(const Eigen::Matrix3Xd& w, const MsmModel& m, int t) {
    Eigen::Matrix3Xd& out = acc[t];
    out.setZero();
    const int32_t* sa = m.spring_a.data();
    const int32_t* sb = m.spring_b.data();
    for (int s = SpringBegin(t); s < SpringEnd(t); ++s) {
      const Eigen::Vector4d e = ep.col(s);  // (sqrt(c (1 - a)) d^, c a)
      const Eigen::Vector3d d = w.col(sa[s]) - w.col(sb[s]);
      const Eigen::Vector3d y = e[3] * d + (e.head<3>().dot(d)) * e.head<3>();
      out.col(sa[s]) += y;
      out.col(sb[s]) -= y;
    }
  }
  // out = A w on the free nodes of half t (0 on constrained ones), from SpringProducts(w)
  // of both halves; returns the partial w . out
  double NodeProducts(const Eigen::Matrix3Xd& w, Eigen::Matrix3Xd& out, int t) {
    double dot = 0;
    for (int i = NodeBegin(t); i < NodeEnd(t); ++i) {
      if (constrained[i]) {
        out.col(i).setZero();
        continue;
      }
      const Eigen::Vector3d y = (diag.col(i).cwiseProduct(w.col(i)) + acc[0].col(i)) + acc[1].col(i);
      out.col(i) = y;
      dot += w.col(i).dot(y);
    }
    return dot;
  }
  // u += alpha p; r -= alpha q; z = M^-1 r; partial r.z and r.r of half t
  void Update(double step, int t) {
    double sz = 0, sr = 0;
    for (int i = NodeBegin(t); i < NodeEnd(t); ++i) {
      u.col(i) += step * p.col(i);
      r.col(i) -= step * q.col(i);
      z.col(i) = minv.col(i).cwiseProduct(r.col(i));
      sz += r.col(i).dot(z.col(i));
      sr += r.col(i).squaredNorm();
    }
    rz[t] = sz;
    rr[t] = sr;
  }
};

ImplicitTruth::ImplicitTruth(const MsmModel& model, ImplicitTruthOptions options)
    : model_(model), options_(options), work_(std::make_unique<Work>()) {
  if (options.substeps < 1) throw std::invalid_argument("ImplicitTruth: substeps must be >= 1");
  if (!(options.tolerance > 0)) throw std::invalid_argument("ImplicitTruth: tolerance must be > 0");
  if (options.max_iterations < 1) throw std::invalid_argument("ImplicitTruth: max_iterations must be >= 1");
  if (model.manipulated.size() > 1)
    throw std::invalid_argument("ImplicitTruth: at most one manipulated node (the tool tip)");
  Work& w = *work_;
  w.n = model.num_nodes;
  w.ns = model.num_springs;
  if (w.ns == 0) throw std::invalid_argument("ImplicitTruth: the model has no springs");
  w.kdir = model.spring_k.col(0) / model.spring_k.col(0).maxCoeff();
  w.inv_kdir = w.kdir.cwiseInverse();
  w.c.resize(w.ns);
  for (int s = 0; s < w.ns; ++s) {
    w.c[s] = model.spring_k.col(s).maxCoeff();
    if ((model.spring_k.col(s) - w.c[s] * w.kdir).cwiseAbs().maxCoeff() > 1e-12 * w.c[s])
      throw std::invalid_argument("ImplicitTruth: spring " + std::to_string(s) +
                                  "'s K is not a multiple of the other springs' (K_s = c_s K0 is needed)");
  }
  w.constrained.resize(w.n);
  for (int i = 0; i < w.n; ++i) w.constrained[i] = model.kind[i] != NodeKind::kFree;
  if (!model.manipulated.empty()) w.tip = model.manipulated[0];
  w.zero_v = Eigen::Matrix3Xd::Zero(3, w.n);
  for (Eigen::Matrix3Xd* m : {&w.f, &w.diag, &w.b, &w.u, &w.r, &w.z, &w.p, &w.q, &w.minv}) m->setZero(3, w.n);
  w.ep.setZero(4, w.ns);
  w.acc[0].setZero(3, w.n);
  w.acc[1].setZero(3, w.n);
  w.weight_norm = model.weight.norm();
}

ImplicitTruth::~ImplicitTruth() {
  if (std::getenv("SOFTSERVO_TRUTH_STATS"))
    std::fprintf(stderr, "implicit truth: %lld steps, %lld CG iterations (%.1f a step), %d unconverged\n",
                 static_cast<long long>(stats_.steps), static_cast<long long>(stats_.cg_iterations),
                 stats_.steps ? double(stats_.cg_iterations) / stats_.steps : 0.0, stats_.unconverged_steps);
}

void ImplicitTruth::Reserve(int threads) {
  if (threads >= 2) work_->pair.Start();
}

bool ImplicitTruth::AdvanceFrame(MsmState& state, const Eigen::Vector3d& delta, double frame_dt, int threads) {
  const int steps = options_.substeps;
  const double h = frame_dt / steps;
  const Eigen::Vector3d tip0 = work_->tip >= 0 ? Eigen::Vector3d(state.x.col(work_->tip)) : Eigen::Vector3d::Zero();
  for (int k = 0; k < steps; ++k)
    if (!Step(state, tip0 + delta * (static_cast<double>(k + 1) / steps), h, threads)) return false;
  return true;
}

bool ImplicitTruth::Step(MsmState& state, const Eigen::Vector3d& tip_next, double h, int threads) {
  if (state.fault) return false;
  Work& w = *work_;
  w.tip_next = tip_next;
  const int degenerate = ComputeForces(model_, state.x, w.zero_v, nullptr, w.f, &w.alpha);
  if (degenerate >= 0) {
    state.fault = {FaultKind::kDegenerateSpring, state.step, degenerate};
    return false;
  }
  Linearise(state, h);
  Solve(threads);
  return Commit(state, h);
}

// The matrix (diag, ps, es, its Jacobi inverse), b and the warm start u = h v, from the
// force pass of Step (w.f, w.alpha).
void ImplicitTruth::Linearise(const MsmState& state, double h) {
  Work& w = *work_;
  const MsmModel& m = model_;
  for (int s = 0; s < w.ns; ++s) {
    const Eigen::Vector3d d = state.x.col(m.spring_b[s]) - state.x.col(m.spring_a[s]);
    const double a = std::max(w.alpha[s], 0.0);
    w.ep.col(s) << (std::sqrt(w.c[s] * (1.0 - a)) / d.norm()) * d, w.c[s] * a;
  }
  const bool table = m.table;
  double b2 = 0;
  for (int i = 0; i < w.n; ++i) {
    if (w.constrained[i]) {
      w.u.col(i) = i == w.tip ? Eigen::Vector3d(w.tip_next - state.x.col(i)) : Eigen::Vector3d::Zero();
      w.diag.col(i).setOnes();
      w.b.col(i).setZero();
      continue;
    }
    const double md = m.mass[i] / (h * h) + m.damping[i] / h;
    Eigen::Vector3d dg = Eigen::Vector3d::Constant(md);
    if (table && state.x(2, i) < m.table_z) dg.z() += m.table_stiffness;
    w.diag.col(i) = dg.cwiseProduct(w.inv_kdir);
    w.b.col(i) = ((m.mass[i] / h) * state.v.col(i) + w.f.col(i)).cwiseProduct(w.inv_kdir);
    b2 += w.b.col(i).squaredNorm();
    w.u.col(i) = h * state.v.col(i);
  }
  Eigen::Matrix3Xd& jd = w.minv;  // the Jacobi diagonal, then inverted
  jd = w.diag;
  for (int s = 0; s < w.ns; ++s) {
    const Eigen::Vector3d dj = Eigen::Vector3d::Constant(w.ep(3, s)) + w.ep.col(s).head<3>().cwiseAbs2();
    jd.col(m.spring_a[s]) += dj;
    jd.col(m.spring_b[s]) += dj;
  }
  jd = jd.cwiseInverse();
  const double scale = options_.tolerance * (w.weight_norm + std::sqrt(b2));
  w.threshold2 = scale * scale;
}

// CG on the free nodes from the warm start w.u (the constrained entries of u are the
// prescribed displacements; those of r, z, p, q stay 0).
void ImplicitTruth::Solve(int threads) {
  Work& w = *work_;
  const MsmModel& m = model_;
  const int max_it = options_.max_iterations;
  auto body = [&w, &m, max_it](int t0, int t1, auto&& sync) noexcept {
    for (int t = t0; t < t1; ++t) w.SpringProducts(w.u, m, t);
    sync();
    for (int t = t0; t < t1; ++t) {
      w.NodeProducts(w.u, w.q, t);
      for (int i = w.NodeBegin(t); i < w.NodeEnd(t); ++i)
        if (!w.constrained[i]) w.r.col(i) = w.b.col(i) - w.q.col(i);
      w.p.middleCols(w.NodeBegin(t), w.NodeEnd(t) - w.NodeBegin(t)).setZero();
      w.Update(0.0, t);  // z = M^-1 r, partial sums
      w.p.middleCols(w.NodeBegin(t), w.NodeEnd(t) - w.NodeBegin(t)) =
          w.z.middleCols(w.NodeBegin(t), w.NodeEnd(t) - w.NodeBegin(t));
    }
    sync();
    double rz = w.rz[0] + w.rz[1];
    int it = 0;
    while (w.rr[0] + w.rr[1] > w.threshold2 && it < max_it) {
      for (int t = t0; t < t1; ++t) w.SpringProducts(w.p, m, t);
      sync();
      for (int t = t0; t < t1; ++t) w.pq[t] = w.NodeProducts(w.p, w.q, t);
      sync();
      const double step = rz / (w.pq[0] + w.pq[1]);
      for (int t = t0; t < t1; ++t) w.Update(step, t);
      sync();
      const double rz_new = w.rz[0] + w.rz[1];
      const double beta = rz_new / rz;
      rz = rz_new;
      for (int t = t0; t < t1; ++t)
        for (int i = w.NodeBegin(t); i < w.NodeEnd(t); ++i) w.p.col(i) = w.z.col(i) + beta * w.p.col(i);
      sync();
      ++it;
    }
    if (t0 == 0) w.iterations = it;
  };
  if (threads >= 2) {
    w.pair.Run([&](int t) { body(t, t + 1, [&w] { w.barrier.Wait(); }); });
  } else {
    body(0, 2, [] {});
  }
  ++stats_.steps;
  stats_.cg_iterations += w.iterations;
  stats_.last_iterations = w.iterations;
  if (w.iterations >= max_it) ++stats_.unconverged_steps;
}

// x += u, v = u/h on free nodes; the tool node to tip_next; the checks of IntegrateStep.
bool ImplicitTruth::Commit(MsmState& state, double h) {
  Work& w = *work_;
  const MsmModel& m = model_;
  const double r2 = m.divergence_radius * m.divergence_radius;
  int bad_node = -1;
  FaultKind bad_kind = FaultKind::kNone;
  for (int i = 0; i < w.n; ++i) {
    if (w.constrained[i]) continue;
    state.x.col(i) += w.u.col(i);
    state.v.col(i) = w.u.col(i) / h;
    const double dist2 = (state.x.col(i) - m.rest_position.col(i)).squaredNorm();
    if (bad_node >= 0) continue;
    if (!state.v.col(i).allFinite() || !std::isfinite(dist2))
      bad_node = i, bad_kind = FaultKind::kNonFinite;
    else if (dist2 > r2)
      bad_node = i, bad_kind = FaultKind::kDivergence;
  }
  if (w.tip >= 0) {
    state.v.col(w.tip) = (w.tip_next - state.x.col(w.tip)) / h;
    state.x.col(w.tip) = w.tip_next;
  }
  state.t += h;
  ++state.step;
  if (bad_node >= 0) {
    state.fault = {bad_kind, state.step - 1, bad_node};
    return false;
  }
  return true;
}

}  // namespace softservo::sim

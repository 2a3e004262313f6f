#include "core/model/propagation.h"

#include <Eigen/Sparse>
#include <Eigen/SparseLU>
#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <stdexcept>

namespace softservo {
namespace {

int SingleManipulated(const MsmModel& m) {
  if (m.manipulated.size() != 1)
    throw std::invalid_argument("propagation: expected exactly 1 manipulated node, model has " +
                                std::to_string(m.manipulated.size()));
  return m.manipulated[0];
}

// r = J (g_b - g_a) for one spring, J = K [(1 - l0/l) I + l0 d d^T / l^3]   (12)
// added to gs_a, subtracted from gs_b (J_ba = J_ab).
inline void AccumulateSpringTangent(const double* k, double l0, double dx, double dy, double dz,
                                    double len, const double* ga, const double* gb, double* gsa,
                                    double* gsb) {
  const double inv_len = 1.0 / len;
  const double c1 = 1.0 - l0 * inv_len;
  const double c2 = l0 * inv_len * inv_len * inv_len;
  for (int c = 0; c < 3; ++c) {
    const double g0 = gb[3 * c] - ga[3 * c];
    const double g1 = gb[3 * c + 1] - ga[3 * c + 1];
    const double g2 = gb[3 * c + 2] - ga[3 * c + 2];
    const double dg = c2 * (dx * g0 + dy * g1 + dz * g2);
    const double r0 = k[0] * (c1 * g0 + dx * dg);
    const double r1 = k[1] * (c1 * g1 + dy * dg);
    const double r2 = k[2] * (c1 * g2 + dz * dg);
    gsa[3 * c] += r0;
    gsa[3 * c + 1] += r1;
    gsa[3 * c + 2] += r2;
    gsb[3 * c] -= r0;
    gsb[3 * c + 1] -= r1;
    gsb[3 * c + 2] -= r2;
  }
}

double ProfileScale(ManipulationProfile profile, int k, int substeps) {
  return profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / substeps;
}

void SetManipulatedGamma(GammaField& gamma, int m, double scale) {
  gamma.col(m).setZero();
  gamma(0, m) = gamma(4, m) = gamma(8, m) = scale;
}

// Tangent of the integration: Gv += dt/m (gs - D Gv); gamma += dt Gv, on free nodes
// whose hop <= max_hop.
void IntegrateTangent(const MsmModel& model, PropagationScratch& s, int max_hop) {
  const double dt = model.dt;
  for (int i = 0; i < model.num_nodes; ++i) {
    const double im = model.inv_mass[i];
    if (im == 0.0 || s.hop[i] > max_hop) continue;
    const double d = model.damping[i];
    double* g = s.gamma.col(i).data();
    double* gv = s.gamma_v.col(i).data();
    const double* gs = s.gamma_s.col(i).data();
    for (int e = 0; e < 9; ++e) {
      gv[e] += dt * (gs[e] - d * gv[e]) * im;
      g[e] += dt * gv[e];
    }
  }
}

// table contact tangent: d f_z / d z = -k_table where a node presses on the table
void AccumulateTableTangent(const MsmModel& model, const Eigen::Matrix3Xd& x, PropagationScratch& s) {
  if (!model.table) return;
  for (int i = 0; i < model.num_nodes; ++i) {
    if (model.table_z - x(2, i) <= 0) continue;
    for (int c = 0; c < 3; ++c) s.gamma_s(3 * c + 2, i) -= model.table_stiffness * s.gamma(3 * c + 2, i);
  }
}

Propagation Finish(const MsmState& ind, const EmbeddedPoint& feature, const GammaField& gamma,
                   const Eigen::Vector3d& x_f_start) {
  Propagation p;
  for (int a = 0; a < 3; ++a)
    p.gamma_f += feature.weights[a] * Eigen::Map<const Eigen::Matrix3d>(gamma.col(feature.nodes[a]).data());
  p.x_f_start = x_f_start;
  p.ind_r_f = feature.Position(ind.x) - x_f_start;  // (22) summed = difference of ^ind x_f
  p.fault = ind.fault;
  return p;
}

}  // namespace

PropagationScratch::PropagationScratch(const MsmModel& model)
    : msm(model),
      gamma(9, model.num_nodes),
      gamma_v(9, model.num_nodes),
      gamma_s(9, model.num_nodes),
      hop(model.num_nodes, std::numeric_limits<int32_t>::max() / 2),
      spring_hop(model.num_springs) {
  // breadth-first hop distance from the manipulated node(s): gamma_i^k = 0 for hop_i > k
  std::vector<std::vector<int32_t>> adjacency(model.num_nodes);
  for (int s = 0; s < model.num_springs; ++s) {
    adjacency[model.spring_a[s]].push_back(model.spring_b[s]);
    adjacency[model.spring_b[s]].push_back(model.spring_a[s]);
  }
  std::deque<int32_t> queue;
  for (int m : model.manipulated) {
    hop[m] = 0;
    queue.push_back(m);
  }
  while (!queue.empty()) {
    const int i = queue.front();
    queue.pop_front();
    for (int j : adjacency[i])
      if (hop[j] > hop[i] + 1) {
        hop[j] = hop[i] + 1;
        queue.push_back(j);
      }
  }
  for (int s = 0; s < model.num_springs; ++s)
    spring_hop[s] = std::min(hop[model.spring_a[s]], hop[model.spring_b[s]]);
}

Propagation PropagateFrameReference(const MsmModel& model, const MsmState& start,
                                    const EmbeddedPoint& feature, const FrameSpec& frame,
                                    PropagationScratch& s) {
  const int m = SingleManipulated(model);
  s.ind = start;
  s.gamma.setZero();
  s.gamma_v.setZero();
  SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, 0, frame.substeps));
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  const int all = std::numeric_limits<int32_t>::max();
  for (int k = 0; k < frame.substeps; ++k) {
    // gamma_s^k = sum_j J_ij(^ind x^k) (gamma_j - gamma_i) + C_i gamma_i
    s.gamma_s.setZero();
    for (int sp = 0; sp < model.num_springs; ++sp) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const Eigen::Vector3d d = s.ind.x.col(b) - s.ind.x.col(a);
      AccumulateSpringTangent(model.spring_k.col(sp).data(), model.rest_length[sp], d[0], d[1], d[2],
                              d.norm(), s.gamma.col(a).data(), s.gamma.col(b).data(),
                              s.gamma_s.col(a).data(), s.gamma_s.col(b).data());
    }
    AccumulateTableTangent(model, s.ind.x, s);
    // ^ind x: manipulated node held still
    if (!StepMsm(model, s.ind, nullptr, frame.constraint_force, s.msm)) break;
    IntegrateTangent(model, s, all);
    SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, k + 1, frame.substeps));
  }
  return Finish(s.ind, feature, s.gamma, x_f_start);
}

Propagation PropagateFrame(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationScratch& s) {
  const int m = SingleManipulated(model);
  s.ind = start;
  const bool reset = frame.reset_gamma || !s.accumulated_valid;
  if (reset) {
    s.gamma.setZero();
    s.gamma_v.setZero();
  }
  s.accumulated_valid = !frame.reset_gamma;
  // accumulated: gamma is nonzero everywhere, the front does not limit anything
  const int front = frame.reset_gamma ? 0 : std::numeric_limits<int32_t>::max() / 4;
  const double scale0 = frame.reset_gamma ? ProfileScale(frame.profile, 0, frame.substeps) : 1.0;
  SetManipulatedGamma(s.gamma, m, scale0);
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  Eigen::Matrix3Xd& f = s.msm.force;
  for (int k = 0; k < frame.substeps; ++k) {
    // external forces, exactly as ComputeForces orders them (bit-identical ^ind x)
    const double* xp = s.ind.x.data();
    const double* vp = s.ind.v.data();
    double* fp = f.data();
    const double* wp = model.weight.data();
    for (int i = 0; i < model.num_nodes; ++i) {
      const double d = model.damping[i];
      for (int c = 0; c < 3; ++c) fp[3 * i + c] = wp[3 * i + c] - d * vp[3 * i + c];
    }
    if (frame.constraint_force) f += *frame.constraint_force;
    if (model.table)
      for (int i = 0; i < model.num_nodes; ++i) {
        const double pen = model.table_z - xp[3 * i + 2];
        if (pen > 0) fp[3 * i + 2] += model.table_stiffness * pen;
      }
    // fused spring pass: force (2) and tangent (12) on the same d, |d|
    for (int i = 0; i < model.num_nodes; ++i)
      if (s.hop[i] <= front + k + 1) s.gamma_s.col(i).setZero();
    const double* kp = model.spring_k.data();
    double* gp = s.gamma.data();
    double* gsp = s.gamma_s.data();
    int degenerate = -1;
    for (int sp = 0; sp < model.num_springs; ++sp) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const double dx = xp[3 * b] - xp[3 * a];
      const double dy = xp[3 * b + 1] - xp[3 * a + 1];
      const double dz = xp[3 * b + 2] - xp[3 * a + 2];
      const double len = std::sqrt(dx * dx + dy * dy + dz * dz);
      if (!(len > 0)) {
        degenerate = sp;
        continue;
      }
      const double l0 = model.rest_length[sp];
      const double alpha = (len - l0) / len;
      const double* ks = kp + 3 * sp;
      const double fx = ks[0] * alpha * dx;
      const double fy = ks[1] * alpha * dy;
      const double fz = ks[2] * alpha * dz;
      fp[3 * a] += fx;
      fp[3 * a + 1] += fy;
      fp[3 * a + 2] += fz;
      fp[3 * b] -= fx;
      fp[3 * b + 1] -= fy;
      fp[3 * b + 2] -= fz;
      if (s.spring_hop[sp] <= front + k)
        AccumulateSpringTangent(ks, l0, dx, dy, dz, len, gp + 9 * a, gp + 9 * b, gsp + 9 * a, gsp + 9 * b);
    }
    if (degenerate >= 0) {
      s.ind.fault = {FaultKind::kDegenerateSpring, s.ind.step, degenerate};
      break;
    }
    AccumulateTableTangent(model, s.ind.x, s);
    if (!IntegrateStep(model, s.ind, f, nullptr)) break;
    IntegrateTangent(model, s, front + k + 1);
    SetManipulatedGamma(s.gamma, m, frame.reset_gamma ? ProfileScale(frame.profile, k + 1, frame.substeps) : 1.0);
  }
  return Finish(s.ind, feature, s.gamma, x_f_start);
}

bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, MsmScratch& scratch) {
  const int num_m = static_cast<int>(model.manipulated.size());
  if (delta.cols() != num_m)
    throw std::invalid_argument("AdvanceFrame: delta has " + std::to_string(delta.cols()) +
                                " columns, model has " + std::to_string(num_m) + " manipulated nodes");
  Eigen::Matrix3Xd start(3, num_m), next(3, num_m);
  for (int k = 0; k < num_m; ++k) start.col(k) = state.x.col(model.manipulated[k]);
  if (frame.profile == ManipulationProfile::kStep) {
    next = start + delta;
    SetManipulatedPositions(model, state, next);
  }
  for (int k = 0; k < frame.substeps; ++k) {
    if (frame.profile == ManipulationProfile::kRamp)
      next = start + delta * (static_cast<double>(k + 1) / frame.substeps);
    if (!StepMsm(model, state, &next, frame.constraint_force, scratch)) return false;
  }
  return true;
}

GammaField StaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x) {
  const int m = SingleManipulated(model);
  // unknowns: gamma of free nodes, one 3x3 block each; solve A G = B for 3 columns
  std::vector<int> index(model.num_nodes, -1);
  int num_free = 0;
  for (int i = 0; i < model.num_nodes; ++i)
    if (model.kind[i] == NodeKind::kFree) index[i] = num_free++;
  std::vector<Eigen::Triplet<double>> triplets;
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(3 * num_free, 3);
  auto jacobian = [&](int sp) {
    const Eigen::Vector3d d = x.col(model.spring_b[sp]) - x.col(model.spring_a[sp]);
    const double len = d.norm(), l0 = model.rest_length[sp];
    const Eigen::Matrix3d S = (1.0 - l0 / len) * Eigen::Matrix3d::Identity() + (l0 / (len * len * len)) * d * d.transpose();
    return Eigen::Matrix3d(model.spring_k.col(sp).asDiagonal() * S);
  };
  auto add_block = [&](int row, int col, const Eigen::Matrix3d& block) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) triplets.emplace_back(3 * row + r, 3 * col + c, block(r, c));
  };
  for (int sp = 0; sp < model.num_springs; ++sp) {
    const Eigen::Matrix3d J = jacobian(sp);
    const int ends[2] = {model.spring_a[sp], model.spring_b[sp]};
    for (int e = 0; e < 2; ++e) {
      const int i = ends[e], j = ends[1 - e];
      if (index[i] < 0) continue;
      add_block(index[i], index[i], -J);  // -J gamma_i
      if (index[j] >= 0) add_block(index[i], index[j], J);
      else if (j == m) rhs.block(3 * index[i], 0, 3, 3) -= J;  // J * I moved to the right
    }
  }
  if (model.table)
    for (int i = 0; i < model.num_nodes; ++i)
      if (index[i] >= 0 && model.table_z - x(2, i) > 0)
        triplets.emplace_back(3 * index[i] + 2, 3 * index[i] + 2, -model.table_stiffness);
  Eigen::SparseMatrix<double> A(3 * num_free, 3 * num_free);
  A.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
  lu.compute(A);
  if (lu.info() != Eigen::Success)
    throw std::runtime_error("StaticGamma: the static problem is singular (is any node fixed?)");
  const Eigen::MatrixXd sol = lu.solve(rhs);
  GammaField gamma = GammaField::Zero(9, model.num_nodes);
  SetManipulatedGamma(gamma, m, 1.0);
  for (int i = 0; i < model.num_nodes; ++i)
    if (index[i] >= 0)
      Eigen::Map<Eigen::Matrix3d>(gamma.col(i).data()) = sol.block(3 * index[i], 0, 3, 3);
  return gamma;
}

GammaField StaticGammaByRecursion(const MsmModel& model, const MsmState& state, double tol,
                                  int64_t max_substeps, int64_t* substeps_taken) {
  const int m = SingleManipulated(model);
  PropagationScratch s(model);
  s.gamma.setZero();
  s.gamma_v.setZero();
  SetManipulatedGamma(s.gamma, m, 1.0);
  const int all = std::numeric_limits<int32_t>::max();
  int64_t k = 0;
  for (; k < max_substeps; ++k) {
    // J at the (fixed) state: the model is at equilibrium and held still
    s.gamma_s.setZero();
    for (int sp = 0; sp < model.num_springs; ++sp) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const Eigen::Vector3d d = state.x.col(b) - state.x.col(a);
      AccumulateSpringTangent(model.spring_k.col(sp).data(), model.rest_length[sp], d[0], d[1], d[2],
                              d.norm(), s.gamma.col(a).data(), s.gamma.col(b).data(),
                              s.gamma_s.col(a).data(), s.gamma_s.col(b).data());
    }
    AccumulateTableTangent(model, state.x, s);
    const GammaField before = s.gamma;  // allocation is fine here: not a hot path
    IntegrateTangent(model, s, all);
    if ((s.gamma - before).cwiseAbs().maxCoeff() < tol && k > 10) {
      ++k;
      break;
    }
  }
  if (substeps_taken) *substeps_taken = k;
  return s.gamma;
}

}  // namespace softservo

#include "tests/support/model_oracles.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Sparse>
#include <Eigen/SparseLU>
#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/model/propagation_detail.h"
#include "core/model/static_gamma_detail.h"

namespace softservo::testing {
namespace {

int SingleManipulated(const MsmModel& m) {
  if (m.manipulated.size() != 1) throw std::invalid_argument("oracle: expected exactly 1 manipulated node");
  return m.manipulated[0];
}

void SetManipulatedGamma(GammaField& gamma, int m, double scale) {
  gamma.col(m).setZero();
  gamma(0, m) = gamma(4, m) = gamma(8, m) = scale;
}

// r = J (g_b - g_a) for one spring, J = K [(1 - l0/l) I + l0 d d^T / l^3]   (12), added
// to gs_a, subtracted from gs_b (J_ba = J_ab). The plain written-out form with 1/|d| from
// the norm (not the production kernel's alpha / 1/l0 form): an independent oracle.
void AccumulateSpringTangent(const double* k, double l0, const Eigen::Vector3d& d, const double* ga,
                             const double* gb, double* gsa, double* gsb) {
  const double inv_len = 1.0 / d.norm();
  const double c1 = 1.0 - l0 * inv_len;
  const double c2 = l0 * inv_len * inv_len * inv_len;
  for (int c = 0; c < 3; ++c) {
    const double g0 = gb[3 * c] - ga[3 * c];
    const double g1 = gb[3 * c + 1] - ga[3 * c + 1];
    const double g2 = gb[3 * c + 2] - ga[3 * c + 2];
    const double dg = c2 * (d[0] * g0 + d[1] * g1 + d[2] * g2);
    const double r[3] = {k[0] * (c1 * g0 + d[0] * dg), k[1] * (c1 * g1 + d[1] * dg), k[2] * (c1 * g2 + d[2] * dg)};
    for (int e = 0; e < 3; ++e) {
      gsa[3 * c + e] += r[e];
      gsb[3 * c + e] -= r[e];
    }
  }
}

// gamma_s = sum_j J_ij(x) (gamma_j - gamma_i) + C_i gamma_i over every spring and node
void SpringSum(const MsmModel& model, const Eigen::Matrix3Xd& x, const GammaField& gamma, GammaField& gamma_s) {
  gamma_s.setZero();
  for (int sp = 0; sp < model.num_springs; ++sp) {
    const int a = model.spring_a[sp], b = model.spring_b[sp];
    AccumulateSpringTangent(model.spring_k.col(sp).data(), model.rest_length[sp], x.col(b) - x.col(a),
                            gamma.col(a).data(), gamma.col(b).data(), gamma_s.col(a).data(), gamma_s.col(b).data());
  }
  if (!model.table) return;
  for (int i = 0; i < model.num_nodes; ++i) {
    if (model.table_z - x(2, i) <= 0) continue;
    for (int c = 0; c < 3; ++c) gamma_s(3 * c + 2, i) -= model.table_stiffness * gamma(3 * c + 2, i);
  }
}

// Gv += dt/m (gs - D Gv); gamma += dt Gv on free nodes
void IntegrateTangent(const MsmModel& model, const GammaField& gamma_s, GammaField& gamma, GammaField& gamma_v) {
  const double dt = model.dt;
  for (int i = 0; i < model.num_nodes; ++i) {
    const double im = model.inv_mass[i];
    if (im == 0.0) continue;
    const double d = model.damping[i];
    for (int e = 0; e < 9; ++e) {
      gamma_v(e, i) += dt * (gamma_s(e, i) - d * gamma_v(e, i)) * im;
      gamma(e, i) += dt * gamma_v(e, i);
    }
  }
}

double ProfileScale(ManipulationProfile profile, int k, int substeps) {
  return profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / substeps;
}

}  // namespace

Propagation PropagateFrameReference(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                    const FrameSpec& frame, PropagationState& s) {
  const int m = SingleManipulated(model);
  s.ind = start;
  s.gamma.setZero();
  s.gamma_v.setZero();
  s.gamma_accumulated = false;
  SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, 0, frame.substeps));
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  MsmScratch msm(model);
  GammaField gamma_s(9, model.num_nodes);
  for (int k = 0; k < frame.substeps; ++k) {
    SpringSum(model, s.ind.x, s.gamma, gamma_s);
    // ^ind x: manipulated node held still
    if (!StepMsm(model, s.ind, nullptr, frame.constraint_force, msm)) break;
    IntegrateTangent(model, gamma_s, s.gamma, s.gamma_v);
    SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, k + 1, frame.substeps));
  }
  Propagation p;
  p.gamma_f = feature.Gamma(s.gamma);
  p.x_f_start = x_f_start;
  p.ind_r_f = feature.Position(s.ind.x) - x_f_start;
  p.fault = s.ind.fault;
  return p;
}

StaticSystem StaticGammaSystem(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op) {
  SingleManipulated(model);
  return StaticGammaSystemForTool(model, x, op, 0);
}

StaticSystem StaticGammaSystemForTool(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op, int tool) {
  if (tool < 0 || tool >= static_cast<int>(model.manipulated.size()))
    throw std::invalid_argument("oracle: tool " + std::to_string(tool) + " out of range");
  const int m = model.manipulated[static_cast<size_t>(tool)];
  StaticSystem sys;
  sys.index.assign(model.num_nodes, -1);
  int num_free = 0;
  for (int i = 0; i < model.num_nodes; ++i)
    if (model.kind[i] == NodeKind::kFree) sys.index[i] = num_free++;
  const std::vector<int>& index = sys.index;
  std::vector<Eigen::Triplet<double>> triplets;
  sys.b = Eigen::MatrixXd::Zero(3 * num_free, 3);
  auto add_block = [&](int row, int col, const Eigen::Matrix3d& block) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) triplets.emplace_back(3 * row + r, 3 * col + c, block(r, c));
  };
  for (int sp = 0; sp < model.num_springs; ++sp) {
    // J = K S of (12), written out here (not detail::SpringS): an independent oracle
    const Eigen::Vector3d d = x.col(model.spring_b[sp]) - x.col(model.spring_a[sp]);
    const double len = d.norm(), l0 = model.rest_length[sp];
    const double c1 = 1.0 - l0 / len;
    Eigen::Matrix3d S = c1 * Eigen::Matrix3d::Identity() + (l0 / (len * len * len)) * d * d.transpose();
    if (op == SpringOperator::kPsdProjection) {
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(S);
      S = eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).asDiagonal() * eig.eigenvectors().transpose();
    }
    const Eigen::Matrix3d J = model.spring_k.col(sp).asDiagonal() * S;
    const int ends[2] = {model.spring_a[sp], model.spring_b[sp]};
    for (int e = 0; e < 2; ++e) {
      const int i = ends[e], j = ends[1 - e];
      if (index[i] < 0) continue;
      add_block(index[i], index[i], J);
      if (index[j] >= 0) add_block(index[i], index[j], -J);
      else if (j == m) sys.b.block(3 * index[i], 0, 3, 3) += J;  // J * I moved to the right
    }
  }
  if (model.table)
    for (int i = 0; i < model.num_nodes; ++i)
      if (index[i] >= 0 && model.table_z - x(2, i) > 0)
        triplets.emplace_back(3 * index[i] + 2, 3 * index[i] + 2, model.table_stiffness);
  sys.a.resize(3 * num_free, 3 * num_free);
  sys.a.setFromTriplets(triplets.begin(), triplets.end());
  return sys;
}

GammaField StaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op) {
  SingleManipulated(model);
  return StaticGammaForTool(model, x, op, 0);
}

GammaField StaticGammaForTool(const MsmModel& model, const Eigen::Matrix3Xd& x, SpringOperator op, int tool) {
  const StaticSystem sys = StaticGammaSystemForTool(model, x, op, tool);
  const int m = model.manipulated[static_cast<size_t>(tool)];
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
  lu.compute(sys.a);
  if (lu.info() != Eigen::Success)
    throw std::runtime_error("StaticGamma: the static problem is singular (is any node fixed?)");
  const Eigen::MatrixXd sol = lu.solve(sys.b);
  GammaField gamma = GammaField::Zero(9, model.num_nodes);
  SetManipulatedGamma(gamma, m, 1.0);
  for (int i = 0; i < model.num_nodes; ++i)
    if (sys.index[i] >= 0) Eigen::Map<Eigen::Matrix3d>(gamma.col(i).data()) = sol.block(3 * sys.index[i], 0, 3, 3);
  return gamma;
}

GammaField StaticGammaByRecursion(const MsmModel& model, const MsmState& state, double tol, int64_t max_substeps,
                                  int64_t* substeps_taken) {
  const int m = SingleManipulated(model);
  GammaField gamma = GammaField::Zero(9, model.num_nodes), gamma_v = gamma, gamma_s = gamma;
  SetManipulatedGamma(gamma, m, 1.0);
  // J at the (fixed) state: the model is at equilibrium and held still
  int64_t k = 0;
  for (; k < max_substeps; ++k) {
    SpringSum(model, state.x, gamma, gamma_s);
    const GammaField before = gamma;
    IntegrateTangent(model, gamma_s, gamma, gamma_v);
    if ((gamma - before).cwiseAbs().maxCoeff() < tol && k > 10) {
      ++k;
      break;
    }
  }
  if (substeps_taken) *substeps_taken = k;
  return gamma;
}

bool SolveStaticGammaCgReference(const MsmModel& model, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                                 double tol, int max_iter, int threads) {
  return detail::SolveStaticGammaCgPlain(model, x, solver, tol, max_iter, threads);
}

bool AdvanceFrameByStepMsm(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                           const FrameSpec& frame, MsmScratch& scratch) {
  const Eigen::Index num_m = static_cast<Eigen::Index>(model.manipulated.size());
  if (delta.cols() != num_m) throw std::invalid_argument("AdvanceFrameByStepMsm: delta has the wrong size");
  Eigen::Matrix3Xd start(3, num_m), next(3, num_m);
  return detail::AdvanceFrameStepMsm(model, state, delta, frame, scratch, start, next);
}

int64_t SettleByStepMsm(const MsmModel& m, MsmState& s, double v_tol, int64_t max_steps, MsmScratch& scratch) {
  for (int64_t k = 0; k < max_steps; ++k) {
    if (!StepMsm(m, s, nullptr, nullptr, scratch)) return -1;
    if ((k + 1) % kSettleCheckSteps == 0 && SettledAt(s, v_tol)) return k + 1;
  }
  return -1;
}

}  // namespace softservo::testing

#include "core/model/propagation.h"

#include "core/model/propagation_detail.h"
#include "core/model/spring_kernel.h"
#include "core/util/cpu.h"

#include <algorithm>
#include <cmath>
#include <cstring>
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

double ProfileScale(ManipulationProfile profile, int k, int substeps) {
  return profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / substeps;
}

void SetManipulatedGamma(GammaField& gamma, int m, double scale) {
  gamma.col(m).setZero();
  gamma(0, m) = gamma(4, m) = gamma(8, m) = scale;
}

Propagation Finish(const MsmState& ind, const EmbeddedPoint& feature, const GammaField& gamma,
                   const Eigen::Vector3d& x_f_start) {
  Propagation p;
  p.gamma_f = feature.Gamma(gamma);
  p.x_f_start = x_f_start;
  p.ind_r_f = feature.Position(ind.x) - x_f_start;  // (22) summed = difference of ^ind x_f
  p.fault = ind.fault;
  return p;
}

// how many entries of a front list have level <= lim
inline int FrontCount(const std::vector<int32_t>& level_end, int64_t lim) {
  if (level_end.empty() || lim < 0) return 0;
  return level_end[static_cast<size_t>(std::min<int64_t>(lim, static_cast<int64_t>(level_end.size()) - 1))];
}

constexpr int32_t kUnreachable = std::numeric_limits<int32_t>::max() / 2;

// Breadth-first hop distance of every node from the manipulated node(s) (kUnreachable
// where none reaches): gamma_i^k = 0 for hop_i > k.
std::vector<int32_t> HopLevels(const MsmModel& model) {
  std::vector<int32_t> hop(model.num_nodes, kUnreachable);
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
  return hop;
}

// The reachable entries of `level` sorted by (level, index) into `order`, and
// level_end[h] = how many have level <= h.
void LevelOrder(const std::vector<int32_t>& level, std::vector<int32_t>& order, std::vector<int32_t>& level_end) {
  int32_t max_level = -1;
  for (int32_t h : level)
    if (h < kUnreachable) max_level = std::max(max_level, h);
  level_end.assign(max_level + 1, 0);
  for (int32_t h : level)
    if (h < kUnreachable) ++level_end[h];
  for (int32_t h = 1; h <= max_level; ++h) level_end[h] += level_end[h - 1];
  order.resize(max_level >= 0 ? level_end[max_level] : 0);
  std::vector<int32_t> next(max_level + 1, 0);
  for (int32_t h = 1; h <= max_level; ++h) next[h] = level_end[h - 1];
  for (int32_t i = 0; i < static_cast<int32_t>(level.size()); ++i)
    if (level[i] < kUnreachable) order[next[level[i]]++] = i;
}

// The hop levels and front lists of the plan.
void BuildFronts(const MsmModel& model, detail::PropagationPlan& plan) {
  plan.hop = HopLevels(model);
  plan.spring_hop.resize(model.num_springs);
  for (int s = 0; s < model.num_springs; ++s)
    plan.spring_hop[s] = std::min(plan.hop[model.spring_a[s]], plan.hop[model.spring_b[s]]);
  LevelOrder(plan.hop, plan.front_nodes, plan.node_level_end);
  std::vector<int32_t> spring_order;
  LevelOrder(plan.spring_hop, spring_order, plan.spring_level_end);
  // for each level h, the springs with spring_hop <= h as index runs
  const int num_levels = static_cast<int>(plan.spring_level_end.size());
  plan.spring_run_start.assign(1, 0);
  for (int h = 0; h < num_levels; ++h) {
    for (int sp = 0; sp < model.num_springs;) {
      if (plan.spring_hop[sp] > h) {
        ++sp;
        continue;
      }
      const int begin = sp;
      while (sp < model.num_springs && plan.spring_hop[sp] <= h) ++sp;
      plan.spring_runs.push_back(begin);
      plan.spring_runs.push_back(sp);
    }
    plan.spring_run_start.push_back(static_cast<int32_t>(plan.spring_runs.size() / 2));
  }
}

}  // namespace

namespace detail {

PropagationBuffers::PropagationBuffers(const MsmModel& model)
    : msm(model),
      gamma_s(9, model.num_nodes),
      spring_alpha(model.num_springs),
      front_springs(model.num_springs),
      manip_start(3, model.manipulated.size()),
      manip_next(3, model.manipulated.size()),
      manip_part{Eigen::Matrix3Xd(3, model.manipulated.size()), Eigen::Matrix3Xd(3, model.manipulated.size())},
      zero_delta(Eigen::Matrix3Xd::Zero(3, model.manipulated.size())) {
  const size_t n4 = 4 * static_cast<size_t>(model.num_nodes), n12 = 12 * static_cast<size_t>(model.num_nodes);
  xf.assign(2 * n4 + 16, 0.0);  // + the scratch slots (nodes n, n + 1) of the two-part advance
  for (auto* a : {&v, &fc}) a->assign(n4, 0.0);
  for (auto* a : {&g, &gv, &gs}) a->assign(n12, 0.0);
}

PropagationPlan BuildPropagationPlan(const MsmModel& model) {
  PropagationPlan plan;
  plan.num_nodes = model.num_nodes;
  plan.num_springs = model.num_springs;
  plan.manipulated = model.manipulated.size() == 1 ? model.manipulated[0] : -1;
  BuildFronts(model, plan);
  plan.spring_inv_rest_length = model.rest_length.cwiseInverse();
  plan.springs = BuildPackedSprings(model, plan.spring_hop);
  const int n = model.num_nodes;
  plan.weight.assign(4 * static_cast<size_t>(n), 0.0);
  plan.rest.assign(4 * static_cast<size_t>(n), 0.0);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      plan.weight[4 * i + c] = model.weight(c, i);
      plan.rest[4 * i + c] = model.rest_position(c, i);
    }
  plan.uniform_weight = n > 0;
  for (int i = 1; i < n && plan.uniform_weight; ++i)
    plan.uniform_weight =
        std::memcmp(model.weight.col(i).data(), model.weight.col(0).data(), 3 * sizeof(double)) == 0;
  return plan;
}

namespace {

// gamma_s = sum_j J_ij (gamma_j - gamma_i) + C_i gamma_i on the front at x: springs with
// hop <= lim in index order (the order of the reference sums), the first num_nodes front
// nodes (the table contact tangent d f_z / d z = -k_table where a node presses on it).
void FrontSpringSum(const MsmModel& model, const PropagationPlan& plan, PropagationBuffers& buf,
                    const Eigen::Matrix3Xd& x, const GammaField& gamma, int64_t lim, int num_nodes) {
  const int32_t* nodes = plan.front_nodes.data();
  double* gsp = buf.gamma_s.data();
  for (int q = 0; q < num_nodes; ++q) std::fill_n(gsp + 9 * nodes[q], 9, 0.0);
  const double* alpha = buf.spring_alpha.data();
  const double* inv_l0 = plan.spring_inv_rest_length.data();
  if (FrontCount(plan.spring_level_end, lim) == model.num_springs) {  // all: no list
    AddSpringTangents(model, x.data(), alpha, inv_l0, gamma.data(), gsp, nullptr, model.num_springs);
  } else {
    // expand the precomputed index runs of this level into the list
    const int levels = static_cast<int>(plan.spring_level_end.size());
    const int h = static_cast<int>(std::min<int64_t>(lim, levels - 1));
    int32_t* list = buf.front_springs.data();
    int count = 0;
    for (int r = plan.spring_run_start[h]; r < plan.spring_run_start[h + 1]; ++r)
      for (int32_t sp = plan.spring_runs[2 * r]; sp < plan.spring_runs[2 * r + 1]; ++sp) list[count++] = sp;
    AddSpringTangents(model, x.data(), alpha, inv_l0, gamma.data(), gsp, list, count);
  }
  if (!model.table) return;
  const double* xp = x.data();
  const double* gp = gamma.data();
  for (int q = 0; q < num_nodes; ++q) {
    const int i = nodes[q];
    if (model.table_z - xp[3 * i + 2] <= 0) continue;
    for (int c = 0; c < 3; ++c) gsp[9 * i + 3 * c + 2] -= model.table_stiffness * gp[9 * i + 3 * c + 2];
  }
}

// Tangent of the integration (3)-(4) on the free front nodes: Gv += dt (gamma_s - D Gv) / m;
// gamma += dt Gv.
void IntegrateFrontTangent(const MsmModel& model, const int32_t* nodes, int num_nodes, const GammaField& gamma_s,
                           GammaField& gamma, GammaField& gamma_v) {
  const double dt = model.dt;
  const double* gsp = gamma_s.data();
  double* g = gamma.data();
  double* gv = gamma_v.data();
  for (int q = 0; q < num_nodes; ++q) {
    const int i = nodes[q];
    const double im = model.inv_mass[i];
    if (im == 0.0) continue;
    const double d = model.damping[i];
    for (int e = 0; e < 9; ++e) {
      gv[9 * i + e] += dt * (gsp[9 * i + e] - d * gv[9 * i + e]) * im;
      g[9 * i + e] += dt * gv[9 * i + e];
    }
  }
}

}  // namespace

Propagation PropagateFrameTwoPass(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                  const FrameSpec& frame, PropagationMode mode, PropagationState& s) {
  const PropagationPlan& plan = s.plan();
  PropagationBuffers& buf = s.buffers();
  const bool reset_gamma = mode != PropagationMode::kAccumulated;
  const int m = SingleManipulated(model);
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  s.ind = start;
  const bool reset = reset_gamma || !s.gamma_accumulated;
  if (reset) {
    s.gamma.setZero();
    s.gamma_v.setZero();
  }
  s.gamma_accumulated = !reset_gamma;
  // accumulated: gamma is nonzero everywhere, the front does not limit anything
  const int64_t front = reset_gamma ? 0 : std::numeric_limits<int32_t>::max() / 4;
  const double scale0 = reset_gamma ? ProfileScale(frame.profile, 0, frame.substeps) : 1.0;
  SetManipulatedGamma(s.gamma, m, scale0);
  Eigen::Matrix3Xd& f = buf.msm.force;
  for (int k = 0; k < frame.substeps; ++k) {
    // ^ind x: the same force kernel as StepMsm (bit-identical), also giving alpha
    const int degenerate = ComputeForces(model, s.ind.x, s.ind.v, frame.constraint_force, f, &buf.spring_alpha);
    if (degenerate >= 0) {
      s.ind.fault = {FaultKind::kDegenerateSpring, s.ind.step, degenerate};
      break;
    }
    // gamma_s on the front: springs with hop <= front + k, nodes with hop <= front + k + 1
    const int num_nodes = FrontCount(plan.node_level_end, front + k + 1);
    FrontSpringSum(model, plan, buf, s.ind.x, s.gamma, front + k, num_nodes);
    if (!IntegrateStep(model, s.ind, f, nullptr)) break;
    IntegrateFrontTangent(model, plan.front_nodes.data(), num_nodes, buf.gamma_s, s.gamma, s.gamma_v);
    SetManipulatedGamma(s.gamma, m, reset_gamma ? ProfileScale(frame.profile, k + 1, frame.substeps) : 1.0);
  }
  return Finish(s.ind, feature, s.gamma, x_f_start);
}


bool AdvanceFrameStepMsm(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                         const FrameSpec& frame, MsmScratch& msm, Eigen::Matrix3Xd& start, Eigen::Matrix3Xd& next) {
  const int num_m = static_cast<int>(model.manipulated.size());
  for (int k = 0; k < num_m; ++k) start.col(k) = state.x.col(model.manipulated[k]);
  if (frame.profile == ManipulationProfile::kStep) {
    next = start + delta;
    SetManipulatedPositions(model, state, next);
  }
  for (int k = 0; k < frame.substeps; ++k) {
    if (frame.profile == ManipulationProfile::kRamp)
      next = start + delta * (static_cast<double>(k + 1) / frame.substeps);
    if (!StepMsm(model, state, &next, frame.constraint_force, msm)) return false;
  }
  return true;
}

}  // namespace detail

PropagationState::PropagationState(const MsmModel& model, int threads)
    : gamma(9, model.num_nodes),
      gamma_v(9, model.num_nodes),
      plan_(std::make_unique<const detail::PropagationPlan>(detail::BuildPropagationPlan(model))),
      buffers_(std::make_unique<detail::PropagationBuffers>(model)) {
  ind = MakeRestState(model);
  Reserve(threads);
}

void PropagationState::CheckMoved(const PropagationState& s) {
  if (!s.plan_) throw std::invalid_argument("PropagationState: used after it was moved from");
}

void PropagationState::Reserve(int threads) {
  CheckMoved(*this);
  // the two-thread advance runs on the packed layout only (AVX2, two nodes or more)
  if (threads >= 2 && CpuHasAvx2() && plan_->num_nodes >= 2) buffers_->worker.Start();
}

void PropagationState::CheckModel(const MsmModel& model, const char* caller) const {
  CheckMoved(*this);
  if (plan_->num_nodes != model.num_nodes || plan_->num_springs != model.num_springs)
    throw std::invalid_argument(std::string(caller) + ": the PropagationState was built for a model of " +
                                std::to_string(plan_->num_nodes) + " nodes and " + std::to_string(plan_->num_springs) +
                                " springs, not " + std::to_string(model.num_nodes) + " and " +
                                std::to_string(model.num_springs));
}
PropagationState::~PropagationState() = default;
PropagationState::PropagationState(PropagationState&&) noexcept = default;
PropagationState& PropagationState::operator=(PropagationState&&) noexcept = default;

Propagation PropagateFrame(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationMode mode, PropagationState& s) {
  s.CheckModel(model, "PropagateFrame");
  SingleManipulated(model);
  if (mode == PropagationMode::kDrift) {
    s.ind = start;
    // x_m + 0 = x_m: the manipulated node stays where it is, as in ^ind x
    AdvanceFrame(model, s.ind, s.buffers().zero_delta, frame, s);
    Propagation p;
    p.x_f_start = feature.Position(start.x);
    p.ind_r_f = feature.Position(s.ind.x) - p.x_f_start;
    p.fault = s.ind.fault;
    return p;
  }
  // the packed AVX2 path, bit-identical to the two-pass path, which runs without AVX2
  // and reproduces a fault of the prediction exactly
  if (detail::PropagateFramePacked(model, start, frame, mode, s))
    return Finish(s.ind, feature, s.gamma, feature.Position(start.x));
  return detail::PropagateFrameTwoPass(model, start, feature, frame, mode, s);
}

bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, PropagationState& scratch) {
  scratch.CheckModel(model, "AdvanceFrame");
  const int num_m = static_cast<int>(model.manipulated.size());
  if (delta.cols() != num_m)
    throw std::invalid_argument("AdvanceFrame: delta has " + std::to_string(delta.cols()) +
                                " columns, model has " + std::to_string(num_m) + " manipulated nodes");
  if (detail::AdvanceFramePacked(model, state, delta, frame, scratch)) return true;
  detail::PropagationBuffers& buf = scratch.buffers();
  return detail::AdvanceFrameStepMsm(model, state, delta, frame, buf.msm, buf.manip_start, buf.manip_next);
}

int64_t Settle(const MsmModel& model, MsmState& state, double v_tol, int64_t max_steps,
               PropagationState& scratch, int threads) {
  scratch.CheckModel(model, "Settle");
  // the speed is checked after every kSettleCheckSteps-th step
  constexpr int kChunk = kSettleCheckSteps;
  FrameSpec chunk;
  chunk.substeps = kChunk;
  chunk.profile = ManipulationProfile::kStep;
  chunk.threads = threads;
  const Eigen::Matrix3Xd& hold = scratch.buffers().zero_delta;
  int64_t done = 0;
  for (; done + kChunk <= max_steps; done += kChunk) {
    if (!AdvanceFrame(model, state, hold, chunk, scratch)) return -1;
    if (SettledAt(state, v_tol)) return done + kChunk;
  }
  if (done < max_steps) {  // the last steps: no check falls in them
    chunk.substeps = static_cast<int>(max_steps - done);
    if (!AdvanceFrame(model, state, hold, chunk, scratch)) return -1;
  }
  return -1;
}

}  // namespace softservo

#include "core/model/propagation_multi.h"

#include <stdexcept>
#include <string>

namespace softservo {

MsmModel MakeToolView(const MsmModel& model, int tool) {
  const int num_tools = static_cast<int>(model.manipulated.size());
  if (tool < 0 || tool >= num_tools)
    throw std::invalid_argument("MakeToolView: tool " + std::to_string(tool) + " out of range, the model has " +
                                std::to_string(num_tools) + " manipulated nodes");
  MsmModel view = model;
  const int32_t kept = model.manipulated[static_cast<size_t>(tool)];
  for (int32_t m : model.manipulated)
    if (m != kept) view.kind[m] = NodeKind::kFixed;  // inv_mass is 0 on both kinds
  view.manipulated = {kept};
  view.fixed.clear();
  for (int32_t i = 0; i < model.num_nodes; ++i)
    if (view.kind[i] == NodeKind::kFixed) view.fixed.push_back(i);
  return view;
}

ToolViews::ToolViews(const MsmModel& model)
    : model_(&model), num_tools_(static_cast<int>(model.manipulated.size())) {
  if (num_tools_ < 1) throw std::invalid_argument("ToolViews: the model has no manipulated node");
  if (num_tools_ > 1) {
    copies_.reserve(static_cast<size_t>(num_tools_));
    for (int k = 0; k < num_tools_; ++k) copies_.push_back(MakeToolView(model, k));
  }
}

Eigen::MatrixXd StackFeatureGammas(const std::vector<EmbeddedPoint>& features,
                                   const std::vector<const GammaField*>& gammas) {
  const int num_f = static_cast<int>(features.size()), num_m = static_cast<int>(gammas.size());
  Eigen::MatrixXd stacked(3 * num_f, 3 * num_m);
  for (int p = 0; p < num_f; ++p)
    for (int k = 0; k < num_m; ++k) stacked.block<3, 3>(3 * p, 3 * k) = features[p].Gamma(*gammas[k]);
  return stacked;
}

StackedPropagationState::StackedPropagationState(const ToolViews& views, int threads) {
  per_tool.reserve(static_cast<size_t>(views.num_tools()));
  for (int k = 0; k < views.num_tools(); ++k) per_tool.emplace_back(views.view(k), threads);
  if (views.num_tools() > 1) drift_.emplace_back(views.model(), threads);
  hold_ = Eigen::Matrix3Xd::Zero(3, views.num_tools());
}

StackedPropagation PropagateFrameStacked(const ToolViews& views, const MsmState& start,
                                         const std::vector<EmbeddedPoint>& features, const FrameSpec& frame,
                                         PropagationMode mode, StackedPropagationState& state) {
  const int num_f = static_cast<int>(features.size()), num_m = views.num_tools();
  if (num_f < 1) throw std::invalid_argument("PropagateFrameStacked: expected at least 1 feature point, got 0");
  if (static_cast<int>(state.per_tool.size()) != num_m)
    throw std::invalid_argument("PropagateFrameStacked: the state holds " + std::to_string(state.per_tool.size()) +
                                " tool views, the model has " + std::to_string(num_m) + " tools");
  StackedPropagation out;
  out.gamma_f = Eigen::MatrixXd::Zero(3 * num_f, 3 * num_m);
  out.ind_r_f.resize(3 * num_f);
  out.x_f_start.resize(3 * num_f);
  const MsmState* ind = nullptr;
  if (mode == PropagationMode::kDrift && num_m > 1) {
    // every tool held: one advance of the model itself (x_m + 0 = x_m), as PropagateFrame's kDrift
    PropagationState& s = state.drift_[0];
    s.CheckModel(views.model(), "PropagateFrameStacked");
    s.ind = start;
    AdvanceFrame(views.model(), s.ind, state.hold_, frame, s);
    out.fault = s.ind.fault;
    ind = &s.ind;
  } else {
    std::vector<const GammaField*> gammas(static_cast<size_t>(num_m));
    for (int k = 0; k < num_m; ++k) {
      PropagationState& s = state.per_tool[static_cast<size_t>(k)];
      // feature 0's block; the others from the same gamma field, as PropagateFrame computes it
      const Propagation p = PropagateFrame(views.view(k), start, features[0], frame, mode, s);
      if (k == 0) out.fault = p.fault;
      gammas[static_cast<size_t>(k)] = &s.gamma;
    }
    if (mode != PropagationMode::kDrift) out.gamma_f = StackFeatureGammas(features, gammas);
    ind = &state.per_tool[0].ind;
  }
  // (22) summed = the difference of ^ind x_f, per feature (PropagateFrame's expression)
  for (int p = 0; p < num_f; ++p) {
    const Eigen::Vector3d x0 = features[p].Position(start.x);
    out.x_f_start.segment<3>(3 * p) = x0;
    out.ind_r_f.segment<3>(3 * p) = features[p].Position(ind->x) - x0;
  }
  state.last_ind_ = ind;
  return out;
}

}  // namespace softservo

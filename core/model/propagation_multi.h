// Several feature points and several manipulated points: the propagation matrix stacked
// to 3F x 3M and the drift of every feature over one frame (docs/multipoint.md (M1)-(M3)).
//
// With M manipulated nodes m_1..m_M (the tools) the one-frame map is, to first order,
//   x_i^S = ^ind x_i^S + sum_k gamma_i^(k) Delta_k                                   (M1)
// where ^ind x is the model advanced with every tool held (one trajectory for all k) and
// gamma^(k) is the recursion (19) seeded on tool k alone: gamma_(m_k) = s I, gamma = 0 on the
// other tools and on fixed nodes. For that recursion the other tools are fixed nodes: they
// stand still over the frame (inverse mass 0) and their gamma stays 0. So column set k is
// PropagateFrame on tool k's *view* of the model: the model with m_k its one manipulated
// node and every other tool made a fixed node where it stands (MakeToolView). The view's
// ^ind x is the model's on every free node, bit for bit (a node's velocity enters only its
// own damping force, and fixed and held manipulated nodes both keep their positions).
// With one tool the view is the model itself, so everything here is then PropagateFrame's
// arithmetic.
//
// Stacked, for features f_1..f_F (embedded points):
//   Gamma_f (3F x 3M), block (p, k) = f_p.Gamma(gamma^(k)),
//   ^ind R (3F), block p = f_p(^ind x^S) - f_p(x^0),                                 (M2)
//   x_F^S ~= x_F^0 + Gamma_f Delta + ^ind R.                                         (M3)
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/model/propagation.h"

namespace softservo {

// Tool k's view of `model`: a copy with manipulated = {model.manipulated[k]} and every
// other manipulated node a fixed node (kind, the fixed list in index order); the rest as
// the model (masses, springs, stability report). Throws std::invalid_argument naming the
// tool and the count when k is out of range.
MsmModel MakeToolView(const MsmModel& model, int tool);

// The views of every tool of a model, built once: view(k) is the model itself when it has
// one manipulated node, else a copy made by MakeToolView, at an address that stays put
// for the life of this object (solvers key their workspace on it). Holds a pointer to the
// model, which must outlive it. Not copyable (a copy would move the views' addresses).
class ToolViews {
 public:
  // Throws std::invalid_argument when the model has no manipulated node.
  explicit ToolViews(const MsmModel& model);
  ToolViews(const ToolViews&) = delete;
  ToolViews& operator=(const ToolViews&) = delete;
  ToolViews(ToolViews&&) noexcept = default;
  ToolViews& operator=(ToolViews&&) noexcept = default;

  int num_tools() const { return num_tools_; }
  const MsmModel& model() const { return *model_; }
  const MsmModel& view(int tool) const { return copies_.empty() ? *model_ : copies_[static_cast<size_t>(tool)]; }

 private:
  const MsmModel* model_;
  int num_tools_;
  std::vector<MsmModel> copies_;  // one per tool when num_tools_ > 1
};

// The 3F x 3M stack of per-tool gamma fields: block (p, k) = features[p].Gamma(*gammas[k]).
Eigen::MatrixXd StackFeatureGammas(const std::vector<EmbeddedPoint>& features,
                                   const std::vector<const GammaField*>& gammas);

struct StackedPropagation {
  Eigen::MatrixXd gamma_f;    // [-] (3F x 3M), (M2): block (p, k) = d x_(f_p) / d Delta_k over the frame
  Eigen::VectorXd ind_r_f;    // [m] (3F), (M2): the drift of every feature, (22)
  Eigen::VectorXd x_f_start;  // [m] (3F)
  Fault fault;                // of the Delta = 0 prediction (the first tool's; every view makes the same)
};

// One PropagationState per tool view (and, with several tools, one of the model itself for
// the drift alone), each built once with `threads`. ind(): ^ind x of the last frame.
class StackedPropagationState {
 public:
  StackedPropagationState(const ToolViews& views, int threads = 1);
  std::vector<PropagationState> per_tool;  // (M) the state of tool k's view
  // ^ind x at the end of the last PropagateFrameStacked: the model's on every free node
  // (and held tools; a view holds the other tools as fixed nodes, their velocity as it came)
  const MsmState& ind() const { return last_ind_ ? *last_ind_ : per_tool[0].ind; }

 private:
  friend StackedPropagation PropagateFrameStacked(const ToolViews&, const MsmState&, const std::vector<EmbeddedPoint>&,
                                                  const FrameSpec&, PropagationMode, StackedPropagationState&);
  std::vector<PropagationState> drift_;  // empty with one tool: its view is the model
  Eigen::Matrix3Xd hold_;                // (3 x M) zeros: every tool held
  const MsmState* last_ind_ = nullptr;
};

// (M1)-(M3) for every feature and tool: PropagateFrame on each tool's view (kFrame,
// kAccumulated: each view's recursion its own; kDrift: gamma_f = 0 and the drift from one
// advance of the model with every tool held). With one tool and one feature, gamma_f,
// ind_r_f, x_f_start and the fault are PropagateFrame's, bit for bit. Costs M predictions
// (each view advances ^ind x again). Throws std::invalid_argument when `features` is empty
// or the state was built for other views.
StackedPropagation PropagateFrameStacked(const ToolViews& views, const MsmState& start,
                                         const std::vector<EmbeddedPoint>& features, const FrameSpec& frame,
                                         PropagationMode mode, StackedPropagationState& state);

}  // namespace softservo

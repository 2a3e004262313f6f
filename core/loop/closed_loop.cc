#include "core/loop/closed_loop.h"

#include "core/control/multipoint.h"
#include "core/model/propagation_multi.h"
#include "core/model/static_gamma.h"
#include "core/model/static_gamma_multi.h"
#include "core/util/two_threads.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <array>
#include <cstdio>
#include <map>
#include <memory>
#include <stdexcept>

namespace softservo {

ControllerKind ParseControllerKind(const std::string& name) {
  if (const auto kind = ValueNamed(kControllerNames, name)) return *kind;
  throw std::invalid_argument("unknown controller '" + name + "' (expected " + NameList(kControllerNames, " or ") + ")");
}

Eigen::Matrix3Xd Backend::ActTools(const Eigen::Matrix3Xd& velocities, double frame_dt) {
  if (velocities.cols() != 1)
    throw std::invalid_argument("this backend drives one tool; expected 1 tool's command, got " +
                                std::to_string(velocities.cols()));
  Eigen::Matrix3Xd moved(3, 1);
  moved.col(0) = Act(velocities.col(0), frame_dt);
  return moved;
}

double CorrectionForces(const MsmModel& model, const MsmState& state, const Observation& obs,
                        const Eigen::Vector3d& gain, Eigen::Matrix3Xd& force) {
  force.setZero(3, model.num_nodes);
  double sum2 = 0;
  for (size_t k = 0; k < obs.observed_nodes.size(); ++k) {
    const int i = obs.observed_nodes[k];
    const Eigen::Vector3d gap = obs.targets.col(k) - state.x.col(i);
    sum2 += gap.squaredNorm();
    if (model.kind[i] == NodeKind::kFree) force.col(i) = gain.cwiseProduct(gap);
  }
  return obs.observed_nodes.empty() ? 0.0 : std::sqrt(sum2 / obs.observed_nodes.size());
}

namespace {

// ---- Rule 10: the stall watch and its reason ----------------------------------------

// The chosen law's velocity saturation [m/s] (the static law shares PA's).
double LawVMax(const LoopConfig& cfg) {
  switch (cfg.controller) {
    case ControllerKind::kPid: return cfg.pid.v_max;
    case ControllerKind::kJacobian: return cfg.jacobian.v_max;
    case ControllerKind::kPa:
    case ControllerKind::kStatic: return cfg.pa.v_max;
  }
  return cfg.pa.v_max;
}

// Counts the causes a valid frame shows: the tool on its floor; the tool blocked (it made
// less than Stall::blocked of the commanded motion); the law idle (|v| < Stall::idle x
// v_max); the command saturated along gamma_f's weak direction (the right singular
// vector of sigma_min, when sigma_min / sigma_max < Stall::weak_ratio; PA only: the other
// laws record no gamma_f).
void CountStallCauses(const LoopConfig& cfg, const FrameRecord& rec, StallWatch& w) {
  const LoopConfig::Stall& st = cfg.stall;
  const double speed = rec.velocity.norm(), v_max = LawVMax(cfg);
  const double executed = rec.executed_velocity.norm();
  w.at_floor += rec.tool_at_floor;
  w.blocked += executed > 0 && rec.tool_displacement.norm() < st.blocked * executed * cfg.frame_dt;
  w.idle += speed < st.idle * v_max;
  if (v_max <= 0 || speed < st.saturated * v_max || !rec.gamma_f.allFinite()) return;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(rec.gamma_f, Eigen::ComputeFullV);
  const Eigen::Vector3d sigma = svd.singularValues();
  if (!(sigma[0] > 0) || sigma[2] >= st.weak_ratio * sigma[0]) return;
  if (std::abs(svd.matrixV().col(2).dot(rec.velocity)) < st.weak_alignment * speed) return;
  ++w.weak_saturated;
  w.sigma_min = sigma[2];
  w.sigma_max = sigma[0];
}

std::string Percent(int count, int frames) { return std::to_string(frames ? 100 * count / frames : 0) + " %"; }

// Rule 10's reason: the causes that held in at least Stall::cause_fraction of the frames
// without progress, then the numbers of the missing progress.
std::string StallReason(const StallWatch& w, const LoopConfig& cfg) {
  const double share = cfg.stall.cause_fraction * w.frames;
  std::string causes;
  auto add = [&causes](const std::string& cause) { causes += (causes.empty() ? "" : "; ") + cause; };
  if (w.frames > 0 && w.at_floor >= share)
    add("the tool rested on its workspace floor in " + Percent(w.at_floor, w.frames) + " of the frames");
  if (w.frames > 0 && w.blocked >= share)
    add("the tool was held at a limit (made < " + std::to_string(static_cast<int>(100 * cfg.stall.blocked)) +
        " % of the commanded motion) in " + Percent(w.blocked, w.frames) + " of the frames");
  if (w.frames > 0 && w.weak_saturated >= share) {
    char sigma[96];
    std::snprintf(sigma, sizeof sigma, "sigma_min/sigma_max = %.3g/%.3g = %.3g", w.sigma_min, w.sigma_max,
                  w.sigma_min / w.sigma_max);
    add("the command was saturated along gamma_f's weak direction in " + Percent(w.weak_saturated, w.frames) +
        " of the frames (" + sigma + ")");
  }
  if (w.frames > 0 && w.idle >= share)
    add("the law commanded less than " + std::to_string(static_cast<int>(100 * cfg.stall.idle)) +
        " % of its v_max in " + Percent(w.idle, w.frames) + " of the frames");
  if (causes.empty()) causes = "no cause identified (floor, limits, weak direction, idle law)";
  char progress[160];
  std::snprintf(progress, sizeof progress, "no progress for %.1f s: |e| stayed above %.2f mm (%.0f %% of %.2f mm at t = %.2f s)",
                w.time, 1e3 * (1 - cfg.stall.progress) * w.error_ref, 100 * (1 - cfg.stall.progress),
                1e3 * w.error_ref, w.since_t);
  return std::string(progress) + "; " + causes;
}

}  // namespace

void UpdateStallWatch(const LoopConfig& cfg, const FrameRecord& rec, StallWatch& w) {
  const LoopConfig::Stall& st = cfg.stall;
  const double e = Distance(rec);
  const bool progress = w.error_ref < 0 || e < st.near_band * cfg.band || e <= (1 - st.progress) * w.error_ref;
  if (rec.sensing_valid && progress) {
    w = StallWatch{};
    w.since_t = rec.t;
    w.error_ref = e;
    return;
  }
  w.time = rec.t - w.since_t;
  if (!rec.sensing_valid) return;
  ++w.frames;
  CountStallCauses(cfg, rec, w);
}

double LongestNoProgress(const LoopConfig& cfg, const std::vector<FrameRecord>& frames) {
  StallWatch w;
  double longest = 0;
  for (const FrameRecord& rec : frames) {
    UpdateStallWatch(cfg, rec, w);
    longest = std::max(longest, w.time);
  }
  return longest;
}

std::optional<LoopStop> StopRule(const FrameFacts& f, const LoopConfig& cfg) {
  using S = RunStatus;
  if (f.interrupted) return LoopStop{S::kKilled, "interrupted"};
  if (!f.sensing_valid && f.invalid_time > cfg.max_invalid_time)
    return LoopStop{S::kSensingLost,
                    "no valid observation for " + std::to_string(f.invalid_time) + " s: " + f.invalid_reason};
  if (f.prediction_fault) return LoopStop{S::kUnstable, "coarse model prediction: " + f.prediction_fault.Describe()};
  if (f.model_fault) return LoopStop{S::kUnstable, "coarse model: " + f.model_fault.Describe()};
  if (!f.at_frame_end) return std::nullopt;
  if (!f.backend_fault.empty())
    return LoopStop{f.backend_safety_stop ? S::kSafetyStop : S::kUnstable, f.backend_fault};
  if (!f.error.allFinite() || std::isinf(f.distance) || std::isinf(f.worst_error))
    return LoopStop{S::kUnstable, "non-finite error at t = " + std::to_string(f.t)};
  if (f.force_n > cfg.force_limit)
    return LoopStop{S::kForceLimit, "force " + std::to_string(f.force_n) + " N > limit " +
                                        std::to_string(cfg.force_limit) + " N"};
  // several tools: each its own limit (tool 1's above)
  for (size_t k = 0; k < f.more_force_n.size() && k < cfg.more_force_limits.size(); ++k)
    if (f.more_force_n[k] > cfg.more_force_limits[k])
      return LoopStop{S::kForceLimit, "force " + std::to_string(f.more_force_n[k]) + " N on tool " +
                                          std::to_string(k + 2) + " > limit " +
                                          std::to_string(cfg.more_force_limits[k]) + " N"};
  // several points: the worst point's |e_p|
  const double worst = std::isnan(f.worst_error) ? f.error.norm() : f.worst_error;
  if (worst > cfg.divergence_error)
    return LoopStop{S::kDiverged, std::string(std::isnan(f.worst_error) ? "|e|" : "max_p |e_p|") + " = " +
                                      std::to_string(1e3 * worst) + " mm > " +
                                      std::to_string(1e3 * cfg.divergence_error) + " mm"};
  if (cfg.stop_when_converged && f.streak >= cfg.hold + cfg.final_window + LoopConfig::kTimeSlack)
    return LoopStop{S::kConverged, "inside the band for " + std::to_string(f.streak) + " s"};
  if (cfg.stall.time > 0 && f.stall.time >= cfg.stall.time - LoopConfig::kTimeSlack)
    return LoopStop{S::kStalled, StallReason(f.stall, cfg)};
  return std::nullopt;
}

namespace {

// Post-hoc: first frame from which |e| stays below the band for `hold` seconds.
// Frames without a valid observation neither start nor break a streak (as the stop rule's).
double TimeToBand(const std::vector<FrameRecord>& frames, double band, double hold) {
  int streak_start = -1;
  for (size_t i = 0; i < frames.size(); ++i) {
    if (!frames[i].sensing_valid) continue;
    if (Distance(frames[i]) < band) {
      if (streak_start < 0) streak_start = static_cast<int>(i);
      if (frames[i].t - frames[streak_start].t >= hold) return frames[streak_start].t;
    } else {
      streak_start = -1;
    }
  }
  return -1;
}

// Per-stage wall time: the loop's stages by LoopStage, the backend's by its names.
class StageTimer {
 public:
  explicit StageTimer(const Clock& clock) : clock_(clock) {}
  void Start() {
    if (clock_) last_ = clock_();
  }
  void Lap(LoopStage stage) {
    if (!clock_) return;
    const double now = clock_();
    const int i = static_cast<int>(stage);
    sums_[i] += 1e3 * (now - last_);
    lapped_[i] = true;
    if (stage != LoopStage::kSense && stage != LoopStage::kAct) frame_controller_ += 1e3 * (now - last_);
    last_ = now;
  }
  void AddBackendTimes(const Backend& backend) {
    for (const auto& [name, ms] : backend.StageTimes()) {
      backend_sums_[name] += ms;  // truth, render, perception
      if (name == "perception") frame_controller_ += ms;
    }
  }
  // The frame's controller share (LoopResult::controller_frame_ms) into the mean and max.
  void EndFrame() {
    if (!clock_) return;
    controller_.max = std::max(controller_.max, frame_controller_);
    controller_sum_ += frame_controller_;
    ++controller_frames_;
    frame_controller_ = 0;
  }
  LoopResult::FrameTime ControllerFrame() const {
    LoopResult::FrameTime t = controller_;
    t.mean = controller_frames_ ? controller_sum_ / controller_frames_ : 0.0;
    return t;
  }
  // Mean per frame [ms] of every stage timed at least once, ordered by name.
  std::vector<std::pair<std::string, double>> Mean(size_t frames) const {
    std::map<std::string, double> sums = backend_sums_;
    for (int i = 0; i < kNumLoopStages; ++i)
      if (lapped_[i]) sums[LoopStageName(static_cast<LoopStage>(i))] += sums_[i];
    std::vector<std::pair<std::string, double>> out;
    for (const auto& [name, sum] : sums) out.emplace_back(name, frames ? sum / frames : 0.0);
    return out;
  }

 private:
  const Clock& clock_;
  double last_ = 0;
  std::array<double, kNumLoopStages> sums_{};
  std::array<bool, kNumLoopStages> lapped_{};
  std::map<std::string, double> backend_sums_;
  double frame_controller_ = 0, controller_sum_ = 0;
  int controller_frames_ = 0;
  LoopResult::FrameTime controller_;
};

// ---- The coarse model's side of the loop: the only calls into core/model -----------

// Several feature points or tools (docs/multipoint.md#wiring): every tool's view of the
// coarse model, the stacked propagation's and gamma^inf's objects, every feature (point 1
// first) with its target and weight.
struct MultiLink {
  MultiLink(const LoopConfig& cfg, const MsmModel& model, const CoarseSetup& setup)
      : views(model), propagation(views, cfg.threads), solver(views.num_tools()),
        num_features(1 + static_cast<int>(setup.more_features.size())), num_tools(views.num_tools()),
        delta(Eigen::Matrix3Xd::Zero(3, views.num_tools())) {
    features.push_back(setup.feature);
    for (const EmbeddedPoint& f : setup.more_features) features.push_back(f);
    targets = setup.more_targets;
    if (targets.size() != setup.more_features.size())
      throw std::invalid_argument("closed loop: " + std::to_string(setup.more_features.size()) +
                                  " more features but " + std::to_string(targets.size()) + " targets");
    for (const TaskTarget& t : targets) desired.push_back(KnownDesired(t));
    weights = setup.feature_weights.size() > 0 ? setup.feature_weights : Eigen::VectorXd::Ones(num_features);
    omega = NormalisedWeights(weights, num_features).cwiseSqrt();  // (M6): sqrt(w^_p), per point
    if (cfg.controller != ControllerKind::kPa)
      throw std::invalid_argument(std::string("closed loop: \"") + ControllerName(cfg.controller) +
                                  "\" drives one tool from one feature point; several points or tools need \"pa\"");
    const bool uses_static_gamma = cfg.gamma_mode == LoopConfig::GammaMode::kStatic;
    if (uses_static_gamma) solver.Reserve(views, cfg.threads);
  }
  ToolViews views;
  StackedPropagationState propagation;
  StackedStaticGammaSolver solver;
  int num_features, num_tools;
  std::vector<EmbeddedPoint> features;               // (F) point 1 first
  std::vector<TaskTarget> targets;                   // (F - 1) points 2..F's
  std::vector<std::optional<Eigen::Vector3d>> desired;  // (F - 1) their x^des, once known
  Eigen::VectorXd weights, omega;                    // (F) w_p as given; sqrt(w^_p)
  Eigen::Matrix3Xd delta;                            // [m] the advance's tool displacements (3 x M)
  // Omega E and Omega Gamma: every row of point p times sqrt(w^_p)
  Eigen::MatrixXd Weighted(const Eigen::MatrixXd& a) const {
    Eigen::MatrixXd out = a;
    for (int p = 0; p < num_features; ++p) out.middleRows(3 * p, 3) *= omega[p];
    return out;
  }
};

// The coarse model as the loop drives it: its state, the feature on it, and the
// propagation's and the gamma^inf solver's objects kept between frames.
struct CoarseLink {
  CoarseLink(const LoopConfig& cfg, CoarseSetup& setup, int substeps)
      : model(*setup.model), state(std::move(setup.state)), feature(setup.feature),
        target(setup.target), desired(KnownDesired(setup.target)), correspond(std::move(setup.correspond)),
        on_frame_end(std::move(setup.on_frame_end)), propagation(model, cfg.threads),
        fc(Eigen::Matrix3Xd::Zero(3, model.num_nodes)), no_force(Eigen::Matrix3Xd::Zero(3, model.num_nodes)),
        delta(3, 1) {
    frame.substeps = substeps;
    frame.profile = cfg.profile;
    frame.threads = cfg.threads;  // the coarse model's advance and drift (same bits whatever the count)
    // the second threads start here, not in a frame (propagation's: its constructor)
    if (model.manipulated.size() > 1 || !setup.more_features.empty()) {
      multi = std::make_unique<MultiLink>(cfg, model, setup);
      return;
    }
    const bool uses_static_gamma = cfg.controller == ControllerKind::kStatic ||
                                   (cfg.controller == ControllerKind::kPa && cfg.gamma_mode == LoopConfig::GammaMode::kStatic);
    if (uses_static_gamma) solver.Reserve(model, cfg.threads);
  }
  const MsmModel& model;
  MsmState state;
  EmbeddedPoint feature;
  TaskTarget target;                      // CoarseSetup's
  std::optional<Eigen::Vector3d> desired;  // x_f^des: the fixed one, else from the first frame with the marker
  decltype(CoarseSetup::correspond) correspond;
  decltype(CoarseSetup::on_frame_end) on_frame_end;  // CoarseSetup's probe hook
  PropagationState propagation;   // the prediction's and the advance's (incl. the accumulated gamma)
  StaticGammaSolver solver;       // gamma^inf, warm-started from frame to frame
  FrameSpec frame;                // constraint_force: fc or no_force, set by the correct step
  Eigen::Matrix3Xd fc, no_force;  // [N] f_c (IV-B)
  Eigen::Matrix3Xd delta;         // [m] the advance's displacement of the manipulated node (3 x 1)
  std::unique_ptr<MultiLink> multi;  // several points or tools (docs/multipoint.md#wiring); null: one each
};

// Step 3 (III-B): the one-frame Delta_m = 0 prediction: gamma_f and ^ind r_f (the
// paper's one-frame gamma, or the accumulated one), or only the drift ^ind r_f for
// GammaMode::kStatic (the same bits, no tangent; gamma_f left zero).
Propagation Predict(CoarseLink& c, LoopConfig::GammaMode gamma_mode) {
  const PropagationMode mode = gamma_mode == LoopConfig::GammaMode::kStatic        ? PropagationMode::kDrift
                               : gamma_mode == LoopConfig::GammaMode::kAccumulated ? PropagationMode::kAccumulated
                                                                                   : PropagationMode::kFrame;
  return PropagateFrame(c.model, c.state, c.feature, c.frame, mode, c.propagation);
}

// gamma^inf_f at the current state by warm-started CG (the LU oracle of tests/support is
// far too slow for 7103 nodes every frame); keeps the previous solution if CG fails.
Eigen::Matrix3d FeatureStaticGamma(CoarseLink& c, const LoopConfig& cfg) {
  const LoopConfig::StaticGammaCg& cg = cfg.static_gamma_cg;
  SolveStaticGammaCg(c.model, c.state.x, c.solver, cg.tolerance, cg.max_iterations, cfg.threads);
  return c.feature.Gamma(c.solver.gamma);
}

// Step 6: the coarse model over the frame with the tool's real displacement (exact
// steps, packed path, same bits). Returns its fault (none when it advanced).
Fault AdvanceCoarseModel(CoarseLink& c, const Eigen::Vector3d& moved) {
  c.delta.col(0) = moved;
  return AdvanceFrame(c.model, c.state, c.delta, c.frame, c.propagation) ? Fault{} : c.state.fault;
}

// ---- The steps of Fig. 1 ------------------------------------------------------------

// What the loop carries from frame to frame besides the coarse model.
struct LoopState {
  double invalid_time = 0;  // [s] without a valid observation
  double streak = 0;        // [s] |e| inside the band on valid frames
  Eigen::Vector3d tool_position = Eigen::Vector3d::Zero();  // [m] relative to the start
  Eigen::Matrix3d static_gamma_f = Eigen::Matrix3d::Zero();  // PA's held gamma^inf_f (GammaMode::kStatic)
  PidState pid;
  BroydenState broyden;
  StaticLawState static_law;
  StallWatch stall;         // rule 10's
  // (Q3)'s eps: the changes of gamma^inf_f between the last kGammaErrorSolves solves
  std::array<double, kGammaErrorSolves> gamma_changes{};
  int gamma_solves = 0;     // solves whose gamma^inf_f was taken
  double gamma_error = std::numeric_limits<double>::quiet_NaN();
  // command delay of one frame: the last frame's command, executed over this one
  Eigen::Vector3d delayed_velocity = Eigen::Vector3d::Zero();  // [m/s]
  // the backend beside the controller: this frame's observation, sensed during the last
  std::optional<Observation> next_observation;
  // the feature carried on the model (LoopConfig::FeatureModel)
  bool feature_measured = false;  // a frame's feature came from the marker
  bool carried = false;           // a frame without the marker since the last marker frame
  // [m] o = x_f - x_f,model at the last frame whose feature came from the marker
  Eigen::Vector3d model_offset = Eigen::Vector3d::Zero();
  bool handing_back = false;      // the hand-back offset is non-zero
  Eigen::Vector3d handback = Eigen::Vector3d::Zero();  // [m] added to the marker's feature
  // Carry::kStatic: the loop's feature at the last marker frame [m], the tool's motion
  // since [m], and sum gamma^inf_f dx_m over it [m]; without a law that holds gamma^inf_f,
  // the one solved at the carry's first frame
  Eigen::Vector3d carry_base = Eigen::Vector3d::Zero();
  Eigen::Vector3d carry_tool = Eigen::Vector3d::Zero();
  Eigen::Vector3d carry_sum = Eigen::Vector3d::Zero();
  double carry_path = 0;  // [m] sum |dx_m| since the last whole-marker frame
  int marker_area_max = 0;  // [px] the largest marker area seen (FeatureModel::clean_area_ratio)
  bool carry_gamma_solved = false;
  Eigen::Matrix3d carry_gamma = Eigen::Matrix3d::Zero();
  // several points or tools (MultiLink): the held stacked gamma^inf (3F x 3M) and the
  // command in flight (3M) [m/s]
  Eigen::MatrixXd multi_static_gamma;
  Eigen::VectorXd multi_delayed;
};

// The law holds gamma^inf_f frame by frame (PA with gamma = static): the static carry uses it.
bool HoldsStaticGamma(const LoopConfig& cfg) {
  return cfg.controller == ControllerKind::kPa && cfg.gamma_mode == LoopConfig::GammaMode::kStatic;
}

// The feature carried to this frame (LoopConfig::FeatureModel::carry): the static
// prediction x_f,marker + sum gamma^inf_f dx_m, or the model's node plus the offset o.
Eigen::Vector3d CarriedFeature(const LoopConfig& cfg, CoarseLink& c, LoopState& s) {
  if (cfg.feature_model.carry == LoopConfig::FeatureModel::Carry::kModel) {
    return c.feature.Position(c.state.x) + s.model_offset;
  }
  if (!HoldsStaticGamma(cfg) && !s.carry_gamma_solved) {
    s.carry_gamma = FeatureStaticGamma(c, cfg);
    s.carry_gamma_solved = true;
    s.carry_sum = s.carry_gamma * s.carry_tool;
  }
  return s.carry_base + s.carry_sum;
}

// A marker frame with the model's carry on (LoopConfig::FeatureModel): right after a
// trusted carried frame, the offset d = carried - marker starts shortened by
// handback_step; it shrinks by handback_step a frame after that; the loop's feature is
// the marker's plus it. A later carry starts from that feature when the marker is whole
// (FeatureModel::clean_area_ratio), else from the last frame where it was. A run whose
// marker is never hidden leaves the marker's feature untouched (the same bits).
void HandBack(const LoopConfig& cfg, CoarseLink& c, LoopState& s, Observation& obs, FrameRecord& rec) {
  const double step = cfg.feature_model.handback_step;
  const Eigen::Vector3d x_model = c.feature.Position(c.state.x);
  auto shorten = [step](const Eigen::Vector3d& d) {
    const double n = d.norm();
    return n > step ? Eigen::Vector3d(d * (1 - step / n)) : Eigen::Vector3d::Zero();
  };
  if (s.carried) {
    s.handback = shorten(CarriedFeature(cfg, c, s) - obs.feature);
    s.handing_back = true;
    s.carried = false;
  } else if (s.handing_back) {
    s.handback = shorten(s.handback);
  }
  if (s.handing_back) {
    obs.feature += s.handback;
    rec.handback_offset = s.handback.norm();
    s.handing_back = rec.handback_offset > 0;
  }
  s.feature_measured = true;
  s.marker_area_max = std::max(s.marker_area_max, obs.marker_area_px);
  if (obs.marker_area_px < cfg.feature_model.clean_area_ratio * s.marker_area_max) return;  // partly covered
  s.model_offset = obs.feature - x_model;
  s.carry_base = obs.feature;
  s.carry_tool.setZero();
  s.carry_sum.setZero();
  s.carry_path = 0;
  s.carry_gamma_solved = false;
}

// The frame's sensing settled (at sense, or for a frame carried on the model once the
// carry is decided): its validity and error e = x_f - x_f^des (an invalid frame keeps
// the last frame's), the run's sensing clock advanced.
void SettleSensing(const CoarseLink& c, double frame_dt, const std::vector<FrameRecord>& frames, LoopState& s,
                   const Observation& obs, FrameRecord& rec, FrameFacts& facts) {
  rec.sensing_valid = obs.valid;
  if (!obs.valid) rec.sensing_note = obs.invalid_reason;
  if (obs.valid) rec.error = obs.feature - *c.desired;  // (known: a valid frame follows one with the marker)
  else if (!frames.empty()) rec.error = frames.back().error;
  s.invalid_time = obs.valid ? 0.0 : s.invalid_time + frame_dt;
  facts.sensing_valid = obs.valid;
  facts.invalid_time = s.invalid_time;
  if (!obs.valid) facts.invalid_reason = obs.invalid_reason;
}

// Step 1: the backend's observation, recorded (SettleSensing); a frame without the
// marker is settled after the correction (CarryFeature), or invalid with the model's
// carry off. With the backend beside the controller the observation was sensed during
// the last frame. With a task from what is seen, the first frame with the marker sets
// the desired point.
Observation Sense(const LoopConfig& cfg, Backend& backend, StageTimer& timer, CoarseLink& c,
                  const std::vector<FrameRecord>& frames, LoopState& s, FrameRecord& rec, FrameFacts& facts) {
  Observation obs = s.next_observation ? std::move(*s.next_observation) : backend.Sense();
  s.next_observation.reset();
  timer.Lap(LoopStage::kSense);
  timer.AddBackendTimes(backend);
  if (obs.valid && !obs.feature_seen && !cfg.feature_model.enabled) obs.valid = false;
  if (obs.valid && obs.feature_seen && cfg.feature_model.enabled) HandBack(cfg, c, s, obs, rec);
  if (obs.valid && obs.feature_seen && !c.desired) c.desired = DesiredAt(c.target, obs.feature);
  if (c.desired) rec.true_error = obs.truth_feature - *c.desired;
  rec.force_n = obs.force_n;
  rec.tool_at_floor = obs.tool_at_floor;
  rec.stamp_s = obs.stamp_s;
  rec.model_feature = c.feature.Position(c.state.x);
  rec.marker_area_px = obs.marker_area_px;
  rec.marker_expected_area_px = obs.marker_expected_area_px;
  if (obs.valid && !obs.feature_seen) {
    rec.feature_source = FrameRecord::FeatureSource::kModel;
    return obs;
  }
  SettleSensing(c, cfg.frame_dt, frames, s, obs, rec, facts);
  return obs;
}

// The correction's residual around the model's feature: the RMS gap |p_hat - x| over this
// frame's targets within FeatureModel::radius of x_f,model, and how many (rec.feature_*).
void FeatureResidual(const LoopConfig& cfg, const CoarseLink& c, const Observation& obs, FrameRecord& rec) {
  const Eigen::Vector3d x_model = c.feature.Position(c.state.x);
  double sum2 = 0;
  int n = 0;
  for (size_t k = 0; k < obs.observed_nodes.size(); ++k) {
    const Eigen::Vector3d x_i = c.state.x.col(obs.observed_nodes[k]);
    if ((x_i - x_model).norm() > cfg.feature_model.radius) continue;
    sum2 += (obs.targets.col(static_cast<Eigen::Index>(k)) - x_i).squaredNorm();
    ++n;
  }
  rec.feature_nodes = n;
  if (n > 0) rec.feature_residual = std::sqrt(sum2 / n);
}

// A frame without the marker, after its correction: x_f = x_f,model + o when the model is
// on the observed surface near its feature (LoopConfig::FeatureModel), else the frame is
// invalid; then settled. Its f_c stays applied either way: the cloud was seen.
void CarryFeature(const LoopConfig& cfg, CoarseLink& c, const std::vector<FrameRecord>& frames, LoopState& s,
                  Observation& obs, FrameRecord& rec, FrameFacts& facts) {
  const LoopConfig::FeatureModel& fm = cfg.feature_model;
  FeatureResidual(cfg, c, obs, rec);
  const int n = rec.feature_nodes;
  char why[200] = "";
  if (!s.feature_measured) {
    std::snprintf(why, sizeof why, "no marker seen yet, no feature to carry on the model");
  } else if (n < fm.min_nodes) {
    std::snprintf(why, sizeof why, "the model is not observed near its feature (%d nodes within %.1f mm, need >= %d)",
                  n, 1e3 * fm.radius, fm.min_nodes);
  } else if (rec.feature_residual > fm.max_residual) {
    std::snprintf(why, sizeof why,
                  "the model is off the observed surface near its feature (RMS gap %.2f mm over %d nodes > %.2f mm)",
                  1e3 * rec.feature_residual, n, 1e3 * fm.max_residual);
  } else if (fm.max_path > 0 && s.carry_path > fm.max_path) {
    std::snprintf(why, sizeof why, "the tool moved %.1f mm since the marker was last seen (carried up to %.1f mm)",
                  1e3 * s.carry_path, 1e3 * fm.max_path);
  }
  // the hand-back's offset only after a trusted carry (the law acting on it); after
  // untrusted frames the law was idle and the marker is taken as it is, as after any
  // invalid frame
  s.carried = s.feature_measured && why[0] == 0;
  const std::string marker = obs.invalid_reason;
  if (why[0] == 0) {
    obs.feature = CarriedFeature(cfg, c, s);
    rec.sensing_note = "feature on the model: " + marker;
  } else {
    obs.valid = false;
    obs.invalid_reason = marker + "; " + why;
  }
  SettleSensing(c, cfg.frame_dt, frames, s, obs, rec, facts);
}

// Step 2 (IV-B): correspondences from a camera cloud (when the observation has no
// targets), then f_c = K (p_hat_s - x_s) on the observed nodes, held over the frame.
// An invalid frame (obs.valid false) corrects nothing: f_c = 0; a frame without the
// marker (valid, feature_seen false) corrects as any other.
void Correct(const LoopConfig& cfg, CoarseLink& c, StageTimer& timer, Observation& obs, FrameRecord& rec) {
  c.frame.constraint_force = &c.no_force;
  if (!obs.valid) return;
  if (cfg.correction && c.correspond && obs.observed_nodes.empty() && obs.cloud.cols() > 0) {
    std::string why;
    if (!c.correspond(c.state.x, obs, cfg.threads, &why)) {
      obs.observed_nodes.clear();
      obs.targets.resize(3, 0);
      rec.sensing_note = "no correction: " + why;
    }
  }
  rec.observed_nodes = static_cast<int>(obs.observed_nodes.size());
  if (cfg.correction) {
    rec.model_drift = CorrectionForces(c.model, c.state, obs, cfg.correction_gain, c.fc);
    c.frame.constraint_force = &c.fc;
  }
  timer.Lap(LoopStage::kCorrection);
}

// The outcome of the gamma^inf solve that ended this frame, into its record.
void RecordStaticGamma(const StaticGammaSolver& solver, FrameRecord& rec) {
  rec.static_gamma_ok = solver.last_ok ? 1 : 0;
  rec.static_gamma_iterations = solver.last_iterations;
  rec.static_gamma_lambda_min = solver.last_lambda_min;
  rec.static_gamma_compressed = solver.last_compressed;
  rec.static_gamma_min_stretch = solver.last_min_stretch;
}

bool SpreadsStaticGamma(const LoopConfig& cfg) {
  return cfg.controller == ControllerKind::kPa && cfg.gamma_mode == LoopConfig::GammaMode::kStatic &&
         cfg.static_gamma_cg.iterations_per_frame > 0;
}

// A new gamma^inf_f taken: (Q3)'s eps is the largest change between consecutive solves
// over the last kGammaErrorSolves (the age of the one in use is about one solve: its
// error against the state it is used at is about one such change).
void TakeStaticGamma(const Eigen::Matrix3d& gamma_f, LoopState& s) {
  if (s.gamma_solves > 0) {
    const double change = Eigen::JacobiSVD<Eigen::Matrix3d>(gamma_f - s.static_gamma_f).singularValues()[0];
    s.gamma_changes[(s.gamma_solves - 1) % kGammaErrorSolves] = change;
    const int n = std::min(s.gamma_solves, kGammaErrorSolves);
    s.gamma_error = *std::max_element(s.gamma_changes.begin(), s.gamma_changes.begin() + n);
  }
  ++s.gamma_solves;
  s.static_gamma_f = gamma_f;
}

// PA's held gamma^inf_f. Whole: solved at frame b from x_b every static_gamma_every frames.
// Spread (iterations_per_frame > 0): a solve begins at frame b from x_b when b is a
// multiple of static_gamma_every and none is in flight, runs iterations_per_frame CG
// iterations a frame and is used from the frame it ends on - a frame fixed by the
// iteration counts, whatever the threads; frame 0's was solved whole before the loop
// (RunClosedLoop, the same x_0).
void UpdateStaticGamma(const LoopConfig& cfg, int b, CoarseLink& c, LoopState& s, FrameRecord& rec) {
  const LoopConfig::StaticGammaCg& cg = cfg.static_gamma_cg;
  const bool due = b % std::max(1, cfg.static_gamma_every) == 0;
  if (!SpreadsStaticGamma(cfg)) {
    if (!due) return;
    TakeStaticGamma(FeatureStaticGamma(c, cfg), s);
    RecordStaticGamma(c.solver, rec);
    return;
  }
  if (b == 0) {
    RecordStaticGamma(c.solver, rec);
    return;
  }
  if (due && !c.solver.solving())
    BeginStaticGammaCg(c.model, c.state.x, c.solver, cg.tolerance, cg.max_iterations, cfg.threads);
  if (c.solver.solving() && ContinueStaticGammaCg(c.model, c.solver, cg.iterations_per_frame)) {
    TakeStaticGamma(c.feature.Gamma(c.solver.gamma), s);
    RecordStaticGamma(c.solver, rec);
  }
}

// Step 3: only the PA law uses gamma_f and ^ind r_f; with GammaMode::kStatic gamma_f is
// gamma^inf_f, solved every static_gamma_every frames and held in between.
Propagation Propagate(const LoopConfig& cfg, int b, CoarseLink& c, LoopState& s, const Observation& obs,
                      StageTimer& timer, FrameRecord& rec) {
  Propagation p;
  p.x_f_start = c.feature.Position(c.state.x);
  if (cfg.controller == ControllerKind::kPa) {
    const bool static_gamma = cfg.gamma_mode == LoopConfig::GammaMode::kStatic;
    // with gamma = static the prediction is the drift ^ind r_f alone, which only the
    // paper's law with its drift term uses ((Q1): the quasi-static law has none); not
    // computed otherwise (~2.3 ms a frame at 7103 nodes; the record's ind_r_f stays 0, and
    // a model fault is found by the frame's advance instead of by the prediction)
    const bool drift_used = cfg.pa.law == PaLaw::kPaper && cfg.pa.feedforward;
    if (!static_gamma || drift_used) {
      p = Predict(c, cfg.gamma_mode);
      timer.Lap(LoopStage::kPropagation);
    }
    if (static_gamma) {
      UpdateStaticGamma(cfg, b, c, s, rec);
      p.gamma_f = s.static_gamma_f;
      rec.gamma_error = s.gamma_error;
      timer.Lap(LoopStage::kStaticGamma);
    }
  }
  rec.gamma_f = p.gamma_f;
  rec.ind_r_f = p.ind_r_f;
  rec.model_feature_error = (p.x_f_start - obs.feature).norm();
  return p;
}

// [m/s] the command still being executed over this frame: the last frame's with a
// command delay of one frame, none without one.
Eigen::Vector3d InFlightVelocity(const LoopConfig& cfg, const LoopState& s) {
  return cfg.command_delay_frames == 1 ? s.delayed_velocity : Eigen::Vector3d::Zero();
}

// Step 4: the chosen law's velocity of the manipulated point [m/s].
Eigen::Vector3d Control(const LoopConfig& cfg, int b, CoarseLink& c, LoopState& s, const Propagation& p,
                        const Observation& obs, FrameRecord& rec) {
  switch (cfg.controller) {
    case ControllerKind::kPa: {
      PaInputs in;
      in.gamma_f = p.gamma_f;
      in.ind_r_f = p.ind_r_f;
      in.error = rec.error;
      in.frame_dt = cfg.frame_dt;
      in.gamma_error = std::isfinite(s.gamma_error) ? s.gamma_error : 0.0;
      in.in_flight = InFlightVelocity(cfg, s);
      const PaCommand command = ComputePaCommand(in, cfg.pa);
      rec.gamma_rank = command.rank;
      rec.gamma_sigma = command.sigma;
      rec.inverse_gain = command.gain;
      rec.weak_direction = command.weak;
      rec.command_feedback = command.feedback;
      rec.command_feedforward = command.feedforward;
      rec.command_lambda = command.lambda;
      rec.command_saturated = command.saturated;
      return command.velocity;
    }
    case ControllerKind::kPid:
      return ComputePidVelocity(cfg.pid, s.pid, rec.error, cfg.frame_dt);
    case ControllerKind::kJacobian:
      return ComputeBroydenVelocity(cfg.jacobian, s.broyden, obs.feature, s.tool_position, rec.error);
    case ControllerKind::kStatic:
      return StaticLawVelocity(cfg.static_law, cfg.pa, cfg.band, s.static_law, obs.feature, rec.error,
                               cfg.frame_dt, b == 0, [&c, &cfg] { return FeatureStaticGamma(c, cfg); },
                               Eigen::Vector3d(cfg.frame_dt * InFlightVelocity(cfg, s)));
  }
  return Eigen::Vector3d::Zero();
}

// Step 5's record: the command computed this frame, the one executed over it (the same
// without a command delay) and what the tool really did, counted (the tool's position,
// the static law's remaining move).
void Acted(const LoopConfig& cfg, const Eigen::Vector3d& commanded, const Eigen::Vector3d& executed,
           const Eigen::Vector3d& moved, LoopState& s, FrameRecord& rec) {
  rec.velocity = commanded;
  rec.executed_velocity = executed;
  rec.tool_displacement = moved;
  s.tool_position += moved;
  if (cfg.controller == ControllerKind::kStatic) StaticLawMoved(s.static_law, moved);
  // the static carry's prediction of the feature's motion (CarriedFeature)
  s.carry_tool += moved;
  s.carry_path += moved.norm();
  if (HoldsStaticGamma(cfg)) s.carry_sum += s.static_gamma_f * moved;
  else if (s.carry_gamma_solved) s.carry_sum += s.carry_gamma * moved;
}

struct LoopRun {  // what one frame needs besides the config and its index
  CoarseLink& coarse;
  LoopState& state;
  Backend& backend;
  StageTimer& timer;
  const FrameCallback& on_frame;
  std::vector<FrameRecord>& frames;
  WorkerPair* beside = nullptr;  // the second thread of the controller's stages (RunsBeside)
};

// Steps 2-4 on a valid frame: correct, the feature carried on the model when the marker
// is hidden (CarryFeature), propagate, then (unless a stop rule already holds) the law's
// command; zero on an invalid or stopping frame.
Eigen::Vector3d Decide(const LoopConfig& cfg, int b, LoopRun& run, Observation& obs, FrameRecord& rec,
                       FrameFacts& facts) {
  CoarseLink& c = run.coarse;
  Correct(cfg, c, run.timer, obs, rec);
  // on a marker frame the carry's trust measure is recorded only (its margin), nothing reads it
  if (obs.valid && !obs.feature_seen) CarryFeature(cfg, c, run.frames, run.state, obs, rec, facts);
  else if (obs.valid && cfg.feature_model.enabled) FeatureResidual(cfg, c, obs, rec);
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  if (obs.valid) {
    const Propagation p = Propagate(cfg, b, c, run.state, obs, run.timer, rec);
    facts.prediction_fault = p.fault;
    if (!StopRule(facts, cfg)) velocity = Control(cfg, b, c, run.state, p, obs, rec);
    if (cfg.command_perturbation != 0) velocity *= 1 + cfg.command_perturbation;
    run.timer.Lap(LoopStage::kControl);
  }
  return velocity;
}

// Steps 2-5 with a command delay of one frame: the backend executes the last frame's
// command while the controller computes this frame's. Beside (two threads): the backend
// acts, then senses the next frame, on this thread; the controller's stages run on the
// second (the backend's own threads stay on this one, e.g. a renderer's context). The
// halves share nothing, so the bits are those of the stages one after the other.
Eigen::Vector3d DecideAndActDelayed(const LoopConfig& cfg, int b, LoopRun& run, Observation& obs, FrameRecord& rec,
                                    FrameFacts& facts) {
  LoopState& s = run.state;
  const Eigen::Vector3d executed = s.delayed_velocity;
  Eigen::Vector3d commanded = Eigen::Vector3d::Zero(), moved = Eigen::Vector3d::Zero();
  if (run.beside) {
    run.beside->Run([&](int half) {
      if (half == 1) {
        commanded = Decide(cfg, b, run, obs, rec, facts);
        return;
      }
      moved = run.backend.Act(executed, cfg.frame_dt);
      s.next_observation = run.backend.Sense();
    });
  } else {
    commanded = Decide(cfg, b, run, obs, rec, facts);
    moved = run.backend.Act(executed, cfg.frame_dt);
  }
  run.timer.Lap(LoopStage::kAct);
  Acted(cfg, commanded, executed, moved, s, rec);
  s.delayed_velocity = commanded;
  return moved;
}

// The frame's end: its last facts (the backend's fault, e, |F|, the band streak), its
// record kept and shown to the callback, then all the stop rules.
std::optional<LoopStop> EndFrame(const LoopConfig& cfg, const Observation& obs, LoopRun& run, const FrameRecord& rec,
                                 FrameFacts& facts) {
  facts.at_frame_end = true;
  facts.backend_fault = run.backend.Fault();
  facts.backend_safety_stop = run.backend.SafetyStopped();
  facts.error = rec.error;
  facts.force_n = obs.force_n;
  facts.distance = rec.distance;
  facts.worst_error = rec.worst_error;
  facts.more_force_n = rec.more_force_n;
  // A frame without a valid observation (dropped, the marker unseen) says nothing of the
  // band: it neither extends nor breaks the streak; /loop/max_invalid_s bounds how long
  // that lasts (docs/scenario.md). Resetting it made a 10 % frame drop rate hide every
  // convergence until the time limit (docs/findings.md#robustness).
  if (obs.valid) run.state.streak = Distance(rec) < cfg.band ? run.state.streak + cfg.frame_dt : 0.0;
  facts.streak = run.state.streak;
  UpdateStallWatch(cfg, rec, run.state.stall);
  facts.stall = run.state.stall;
  run.frames.push_back(rec);
  if (run.coarse.on_frame_end) run.coarse.on_frame_end(run.coarse.state);
  facts.interrupted = run.on_frame && !run.on_frame(run.frames.back());
  return StopRule(facts, cfg);
}

// One frame of Fig. 1, then the stop rules. An invalid frame corrects, predicts and
// commands nothing (zero velocity); a stopping frame commands zero and leaves the
// coarse model where it is.
std::optional<LoopStop> RunFrame(const LoopConfig& cfg, int b, LoopRun& run) {
  CoarseLink& c = run.coarse;
  FrameRecord rec;
  rec.t = b * cfg.frame_dt;
  FrameFacts facts;
  facts.t = rec.t;
  run.timer.Start();
  Observation obs = Sense(cfg, run.backend, run.timer, c, run.frames, run.state, rec, facts);
  Eigen::Vector3d moved;
  if (cfg.command_delay_frames == 0) {
    const Eigen::Vector3d velocity = Decide(cfg, b, run, obs, rec, facts);
    moved = run.backend.Act(velocity, cfg.frame_dt);
    run.timer.Lap(LoopStage::kAct);
    Acted(cfg, velocity, velocity, moved, run.state, rec);
  } else {
    moved = DecideAndActDelayed(cfg, b, run, obs, rec, facts);
  }
  if (!StopRule(facts, cfg)) facts.model_fault = AdvanceCoarseModel(c, moved);
  run.timer.Lap(LoopStage::kModel);
  run.timer.EndFrame();
  return EndFrame(cfg, obs, run, rec, facts);
}


// ---- Several feature points or tools: Fig. 1 on the stacked gamma ------------------
// (docs/multipoint.md#wiring). The same steps as RunFrame with 3F errors and 3M commands:
// Sense (point 1 as RunFrame, points 2..F beside it), Correct, the stacked propagation
// (PropagateFrameStacked) or the held stacked gamma^inf, the stacked law
// (ComputeMultiPaCommand), Backend::ActTools, the advance with every tool's displacement.
// The controller's stages and the backend's run one after the other.

// Points 2..F's errors after Sense: each x^des known (fixed, or from its first valid
// observation), e_p = x_(f_p) - x_(f_p)^des; an invalid frame keeps the last frame's.
void SenseMore(MultiLink& m, const std::vector<FrameRecord>& frames, const Observation& obs, FrameRecord& rec) {
  const int more = m.num_features - 1;
  rec.more_error.setZero(3, more);
  rec.more_true_error.setConstant(3, more, std::numeric_limits<double>::quiet_NaN());
  rec.more_force_n = obs.more_force_n;
  if (!obs.valid || obs.more_features.cols() != more) {
    if (!frames.empty()) {
      rec.more_error = frames.back().more_error;
      rec.distance = frames.back().distance;
      rec.worst_error = frames.back().worst_error;
    }
    return;
  }
  for (int p = 0; p < more; ++p) {
    if (!m.desired[p]) m.desired[p] = DesiredAt(m.targets[p], obs.more_features.col(p));
    rec.more_error.col(p) = obs.more_features.col(p) - *m.desired[p];
    if (obs.more_truth_features.cols() == more) rec.more_true_error.col(p) = obs.more_truth_features.col(p) - *m.desired[p];
  }
}

// E (3F): point 1's error, then points 2..F's.
Eigen::VectorXd StackedError(const MultiLink& m, const FrameRecord& rec) {
  Eigen::VectorXd e(3 * m.num_features);
  e.head<3>() = rec.error;
  for (int p = 1; p < m.num_features; ++p) e.segment<3>(3 * p) = rec.more_error.col(p - 1);
  return e;
}

// The stop rules' distance of a valid frame: the worst point's |e_p| when F <= M (every
// target reachable to first order); with F > M the part of the weighted error the tools
// can still remove with this frame's gamma, |Omega (E - r)| with r the least-squares
// residual (M13) (Omega r is orthogonal to it: |Omega E|^2 = |Omega r|^2 + |Omega (E - r)|^2),
// so that `converged` means the law is within the band of its own optimum.
void SetDistance(const LoopConfig& cfg, const MultiLink& m, const Eigen::MatrixXd& gamma, FrameRecord& rec) {
  const Eigen::VectorXd e = StackedError(m, rec);
  double worst = 0;
  for (int p = 0; p < m.num_features; ++p) worst = std::max(worst, e.segment<3>(3 * p).norm());
  rec.worst_error = worst;
  if (m.num_features <= m.num_tools || !gamma.allFinite() || gamma.cwiseAbs().maxCoeff() == 0) {
    rec.distance = m.num_features <= m.num_tools ? worst : m.Weighted(e).norm();
    return;
  }
  const Eigen::VectorXd r = WeightedLeastSquaresResidual(gamma, e, m.weights, cfg.pa.rank_tol);
  rec.distance = m.Weighted(e - r).norm();
}

void RecordStaticGammaMulti(const StackedStaticGammaSolver& solver, FrameRecord& rec) {
  RecordStaticGamma(solver.per_tool[0], rec);  // (tool 1's iterations and state)
  rec.static_gamma_ok = solver.last_ok() ? 1 : 0;
}

// A new stacked gamma^inf taken; (Q3)'s eps is |Omega (Gamma_new - Gamma_old)|_2, the
// largest over the last kGammaErrorSolves solves (as TakeStaticGamma).
void TakeStaticGammaMulti(const MultiLink& m, const Eigen::MatrixXd& gamma, LoopState& s) {
  if (s.gamma_solves > 0) {
    const double change = Eigen::JacobiSVD<Eigen::MatrixXd>(m.Weighted(gamma - s.multi_static_gamma)).singularValues()[0];
    s.gamma_changes[(s.gamma_solves - 1) % kGammaErrorSolves] = change;
    const int n = std::min(s.gamma_solves, kGammaErrorSolves);
    s.gamma_error = *std::max_element(s.gamma_changes.begin(), s.gamma_changes.begin() + n);
  }
  ++s.gamma_solves;
  s.multi_static_gamma = gamma;
}

// UpdateStaticGamma on the stacked solver: whole, or spread over frames (one tool per
// call, ContinueStaticGammaCgStacked), taken on the frame it ends.
void UpdateStaticGammaMulti(const LoopConfig& cfg, int b, CoarseLink& c, LoopState& s, FrameRecord& rec) {
  MultiLink& m = *c.multi;
  const LoopConfig::StaticGammaCg& cg = cfg.static_gamma_cg;
  const bool due = b % std::max(1, cfg.static_gamma_every) == 0;
  if (!SpreadsStaticGamma(cfg)) {
    if (!due) return;
    SolveStaticGammaCgStacked(m.views, c.state.x, m.solver, cg.tolerance, cg.max_iterations, cfg.threads);
    TakeStaticGammaMulti(m, StackedStaticGamma(m.features, m.solver), s);
    RecordStaticGammaMulti(m.solver, rec);
    return;
  }
  if (b == 0) {
    RecordStaticGammaMulti(m.solver, rec);
    return;
  }
  if (due && !m.solver.solving())
    BeginStaticGammaCgStacked(m.views, c.state.x, m.solver, cg.tolerance, cg.max_iterations, cfg.threads);
  if (m.solver.solving() && ContinueStaticGammaCgStacked(m.views, m.solver, cg.iterations_per_frame)) {
    TakeStaticGammaMulti(m, StackedStaticGamma(m.features, m.solver), s);
    RecordStaticGammaMulti(m.solver, rec);
  }
}

// Step 3 stacked: Gamma (3F x 3M: the one-frame, accumulated or held gamma^inf) and the
// drift (3F; empty when the law does not use it), as Propagate.
StackedPropagation PropagateMulti(const LoopConfig& cfg, int b, CoarseLink& c, LoopState& s, StageTimer& timer,
                                  FrameRecord& rec) {
  MultiLink& m = *c.multi;
  StackedPropagation p;
  const bool static_gamma = cfg.gamma_mode == LoopConfig::GammaMode::kStatic;
  const bool drift_used = cfg.pa.law == PaLaw::kPaper && cfg.pa.feedforward;
  if (!static_gamma || drift_used) {
    const PropagationMode mode = static_gamma                                             ? PropagationMode::kDrift
                                 : cfg.gamma_mode == LoopConfig::GammaMode::kAccumulated ? PropagationMode::kAccumulated
                                                                                          : PropagationMode::kFrame;
    p = PropagateFrameStacked(m.views, c.state, m.features, c.frame, mode, m.propagation);
    timer.Lap(LoopStage::kPropagation);
  }
  if (!drift_used) p.ind_r_f.resize(0);
  if (static_gamma) {
    UpdateStaticGammaMulti(cfg, b, c, s, rec);
    p.gamma_f = s.multi_static_gamma;
    rec.gamma_error = s.gamma_error;
    timer.Lap(LoopStage::kStaticGamma);
  }
  rec.gamma_f = p.gamma_f.topLeftCorner<3, 3>();
  if (p.ind_r_f.size() > 0) rec.ind_r_f = p.ind_r_f.head<3>();
  return p;
}

// The first three of a vector (zeros beyond its end): point 1's / tool 1's columns.
Eigen::Vector3d Head3(const Eigen::VectorXd& v) {
  Eigen::Vector3d out = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3 && i < v.size(); ++i) out[i] = v[i];
  return out;
}

// Step 4 stacked: (M8)-(M10), (M12), every tool's command (3M) [m/s].
Eigen::VectorXd ControlMulti(const LoopConfig& cfg, const MultiLink& m, const LoopState& s,
                             const StackedPropagation& p, FrameRecord& rec) {
  MultiPaInputs in;
  in.gamma = p.gamma_f;
  in.ind_r = p.ind_r_f;
  in.error = StackedError(m, rec);
  in.weights = m.weights;
  in.frame_dt = cfg.frame_dt;
  in.gamma_error = std::isfinite(s.gamma_error) ? s.gamma_error : 0.0;
  if (cfg.command_delay_frames == 1) in.in_flight = s.multi_delayed;
  if (cfg.tool_v_max.size() == m.num_tools) in.v_max = cfg.tool_v_max;
  const MultiPaCommand command = ComputeMultiPaCommand(in, cfg.pa);
  rec.gamma_rank = command.rank;
  rec.gamma_sigma = Head3(command.sigma);
  rec.inverse_gain = Head3(command.gain);
  rec.weak_direction = Head3(command.weak);
  rec.command_feedback = Head3(command.feedback);
  rec.command_feedforward = Head3(command.feedforward);
  rec.command_lambda = command.lambda;
  rec.command_saturated = command.saturated;
  rec.command_scale = command.scale;
  return command.velocity;
}

// (3M) -> (3 x M): tool k's velocity is column k.
Eigen::Matrix3Xd PerTool(const Eigen::VectorXd& v, int num_tools) {
  return Eigen::Map<const Eigen::Matrix3Xd>(v.data(), 3, num_tools);
}

std::optional<LoopStop> RunFrameMulti(const LoopConfig& cfg, int b, LoopRun& run) {
  CoarseLink& c = run.coarse;
  MultiLink& m = *c.multi;
  LoopState& s = run.state;
  FrameRecord rec;
  rec.t = b * cfg.frame_dt;
  FrameFacts facts;
  facts.t = rec.t;
  run.timer.Start();
  Observation obs = Sense(cfg, run.backend, run.timer, c, run.frames, s, rec, facts);
  SenseMore(m, run.frames, obs, rec);
  Correct(cfg, c, run.timer, obs, rec);
  if (obs.valid && cfg.feature_model.enabled) FeatureResidual(cfg, c, obs, rec);
  const int n_cmd = 3 * m.num_tools;
  if (s.multi_delayed.size() != n_cmd) s.multi_delayed = Eigen::VectorXd::Zero(n_cmd);
  Eigen::VectorXd commanded = Eigen::VectorXd::Zero(n_cmd);
  if (obs.valid) {
    const StackedPropagation p = PropagateMulti(cfg, b, c, s, run.timer, rec);
    rec.model_feature_error = (c.feature.Position(c.state.x) - obs.feature).norm();
    SetDistance(cfg, m, p.gamma_f, rec);
    facts.prediction_fault = p.fault;
    if (!StopRule(facts, cfg)) commanded = ControlMulti(cfg, m, s, p, rec);
    if (cfg.command_perturbation != 0) commanded *= 1 + cfg.command_perturbation;
    run.timer.Lap(LoopStage::kControl);
  }
  const Eigen::VectorXd executed = cfg.command_delay_frames == 1 ? s.multi_delayed : commanded;
  const Eigen::Matrix3Xd moved = run.backend.ActTools(PerTool(executed, m.num_tools), cfg.frame_dt);
  run.timer.Lap(LoopStage::kAct);
  rec.velocity = commanded.head<3>();
  rec.executed_velocity = executed.head<3>();
  rec.tool_displacement = moved.col(0);
  rec.more_velocity = PerTool(commanded, m.num_tools).rightCols(m.num_tools - 1);
  rec.more_tool_displacement = moved.rightCols(m.num_tools - 1);
  s.tool_position += moved.col(0);
  s.multi_delayed = commanded;
  if (!StopRule(facts, cfg)) {
    m.delta = moved;
    facts.model_fault = AdvanceFrame(c.model, c.state, m.delta, c.frame, c.propagation) ? Fault{} : c.state.fault;
  }
  run.timer.Lap(LoopStage::kModel);
  run.timer.EndFrame();
  return EndFrame(cfg, obs, run, rec, facts);
}

// frame_dt / model dt substeps per frame, which must be a positive integer.
int SubstepsPerFrame(const LoopConfig& cfg, const MsmModel& model) {
  if (model.manipulated.empty())
    throw std::invalid_argument("closed loop: the coarse model needs a manipulated node");
  const double model_frame = cfg.frame_dt / model.dt;
  const int substeps = static_cast<int>(std::lround(model_frame));
  if (substeps < 1 || std::abs(model_frame - substeps) > LoopConfig::kTimeSlack)
    throw std::invalid_argument("closed loop: frame_dt / model dt = " + std::to_string(model_frame) +
                                " must be a positive integer");
  return substeps;
}

// Several points or tools: each point's final |e_p| and true |e_p| (means over the final
// window), each tool's max |F|.
void SummarizeMulti(const LoopConfig& cfg, int window, LoopResult& result) {
  (void)cfg;
  const int n = static_cast<int>(result.frames.size());
  if (n == 0 || (result.frames[0].more_error.cols() == 0 && result.frames[0].more_velocity.cols() == 0 &&
                 result.frames[0].more_force_n.empty()))
    return;
  const int more = static_cast<int>(result.frames[0].more_error.cols());
  result.point_final_error.assign(1 + more, 0.0);
  result.point_final_true_error.assign(1 + more, 0.0);
  int count = 0;
  for (int i = std::max(0, n - window); i < n; ++i, ++count) {
    const FrameRecord& f = result.frames[i];
    result.point_final_error[0] += f.error.norm();
    result.point_final_true_error[0] += f.true_error.norm();
    for (int p = 0; p < more && p < f.more_error.cols(); ++p) {
      result.point_final_error[p + 1] += f.more_error.col(p).norm();
      result.point_final_true_error[p + 1] += f.more_true_error.col(p).norm();
    }
  }
  for (int p = 0; p <= more; ++p) {
    result.point_final_error[p] /= count;
    result.point_final_true_error[p] /= count;
  }
  const size_t tools = 1 + result.frames[0].more_velocity.cols();
  result.tool_max_force_n.assign(tools, 0.0);
  for (const FrameRecord& f : result.frames) {
    result.tool_max_force_n[0] = std::max(result.tool_max_force_n[0], f.force_n);
    for (size_t k = 0; k < f.more_force_n.size() && k + 1 < tools; ++k)
      result.tool_max_force_n[k + 1] = std::max(result.tool_max_force_n[k + 1], f.more_force_n[k]);
  }
  result.stop_rule = static_cast<int>(result.point_final_error.size()) > static_cast<int>(tools) ? "weighted residual"
                                                                                                 : "worst point";
}

// The run's numbers from its frames; a run that ran to the time limit is converged when
// it reached the band and ended inside it, else timeout.
void Summarize(const LoopConfig& cfg, const std::optional<LoopStop>& stop, LoopResult& result) {
  const int window = std::max(1, static_cast<int>(std::lround(cfg.final_window / cfg.frame_dt)));
  const int n = static_cast<int>(result.frames.size());
  double sum = 0;
  int count = 0;
  double true_sum = 0;
  for (int i = std::max(0, n - window); i < n; ++i, ++count) {
    const FrameRecord& f = result.frames[i];
    sum += Distance(f);
    double true_error = f.true_error.norm();  // (several points: the worst point's)
    for (int p = 0; p < f.more_true_error.cols(); ++p) true_error = std::max(true_error, f.more_true_error.col(p).norm());
    true_sum += true_error;
  }
  result.final_error = count ? sum / count : 0.0;
  result.final_true_error = count ? true_sum / count : std::numeric_limits<double>::quiet_NaN();
  result.time_to_band = TimeToBand(result.frames, cfg.band, cfg.hold);
  for (const FrameRecord& rec : result.frames) result.max_force_n = std::max(result.max_force_n, rec.force_n);
  SummarizeMulti(cfg, window, result);
  result.longest_no_progress = LongestNoProgress(cfg, result.frames);
  if (stop) {
    result.status = stop->status;
    result.reason = stop->reason;
  } else {
    const bool ok = result.time_to_band >= 0 && result.final_error <= cfg.band;
    result.status = ok ? RunStatus::kConverged : RunStatus::kTimeout;
    result.reason = ok ? "inside the band at the time limit" : "time limit reached outside the band";
  }
}

}  // namespace

CommandStats ComputeCommandStats(const std::vector<FrameRecord>& frames, double window_s) {
  CommandStats st;
  if (frames.empty()) return st;
  const double from = frames.back().t - window_s;
  double ff_weak = 0, all_weak = 0, prev = 0;
  int saturated = 0;
  for (const FrameRecord& f : frames) {
    if (f.t < from - LoopConfig::kTimeSlack || !f.sensing_valid) continue;
    ++st.frames;
    saturated += f.command_saturated;
    const double v = f.velocity.dot(f.weak_direction);
    if (std::abs(v) > 1e-6) {
      if (prev != 0 && (v > 0) != (prev > 0)) ++st.weak_sign_flips;
      prev = v;
    }
    const double fb = std::abs(f.command_feedback.dot(f.weak_direction));
    const double ff = std::abs(f.command_feedforward.dot(f.weak_direction));
    ff_weak += ff;
    all_weak += fb + ff;
  }
  st.saturated_fraction = st.frames > 0 ? static_cast<double>(saturated) / st.frames : 0.0;
  st.feedforward_weak_share = all_weak > 0 ? ff_weak / all_weak : 0.0;
  return st;
}

LoopResult RunClosedLoop(const LoopConfig& config, CoarseSetup setup, Backend& backend, const Clock& clock,
                         const FrameCallback& on_frame) {
  if (config.command_delay_frames < 0 || config.command_delay_frames > 1)
    throw std::invalid_argument("closed loop: command_delay_frames = " + std::to_string(config.command_delay_frames) +
                                " must be 0 or 1");
  // the backend beside the controller: each side's stages on one thread
  const bool multi = setup.model->manipulated.size() > 1 || !setup.more_features.empty();
  const bool beside =
      !multi && config.command_delay_frames == 1 && config.threads >= 2 && backend.RunsBesideController();
  LoopConfig cfg = config;
  if (beside) cfg.threads = 1;
  const int substeps = SubstepsPerFrame(cfg, *setup.model);
  backend.SetThreads(cfg.threads);
  CoarseLink coarse(cfg, setup, substeps);
  LoopState state;
  StageTimer timer(clock);
  LoopResult result;
  std::optional<WorkerPair> pair;
  if (beside) pair.emplace().Start();  // the second thread starts here, not in a frame
  LoopRun run{coarse, state, backend, timer, on_frame, result.frames, pair ? &*pair : nullptr};
  if (coarse.multi) {
    MultiLink& m = *coarse.multi;
    if (SpreadsStaticGamma(cfg)) {  // frame 0's, before it
      SolveStaticGammaCgStacked(m.views, coarse.state.x, m.solver, cfg.static_gamma_cg.tolerance,
                                cfg.static_gamma_cg.max_iterations, cfg.threads);
      TakeStaticGammaMulti(m, StackedStaticGamma(m.features, m.solver), state);
    }
  } else if (SpreadsStaticGamma(cfg)) {
    TakeStaticGamma(FeatureStaticGamma(coarse, cfg), state);  // frame 0's, before it
  }
  const int max_frames = static_cast<int>(std::ceil(cfg.duration / cfg.frame_dt - LoopConfig::kTimeSlack));
  std::optional<LoopStop> stop;
  for (int b = 0; b < max_frames && !stop; ++b) stop = coarse.multi ? RunFrameMulti(cfg, b, run) : RunFrame(cfg, b, run);
  Summarize(cfg, stop, result);
  result.profile_ms = timer.Mean(result.frames.size());
  result.controller_frame_ms = timer.ControllerFrame();
  result.final_coarse_x = coarse.state.x;
  if (coarse.desired) result.desired = *coarse.desired;
  if (coarse.multi) {
    const MultiLink& m = *coarse.multi;
    result.more_desired.setConstant(3, m.num_features - 1, std::numeric_limits<double>::quiet_NaN());
    for (int p = 0; p + 1 < m.num_features; ++p)
      if (m.desired[p]) result.more_desired.col(p) = *m.desired[p];
  }
  return result;
}

}  // namespace softservo

#include "core/loop/closed_loop.h"

#include "core/model/static_gamma.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

namespace softservo {

ControllerKind ParseControllerKind(const std::string& name) {
  if (name == "pa") return ControllerKind::kPa;
  if (name == "static") return ControllerKind::kStatic;
  if (name == "pid") return ControllerKind::kPid;
  if (name == "jacobian") return ControllerKind::kJacobian;
  throw std::invalid_argument("unknown controller '" + name + "' (expected pa, static, pid or jacobian)");
}

const char* ControllerName(ControllerKind kind) {
  switch (kind) {
    case ControllerKind::kPa: return "pa";
    case ControllerKind::kStatic: return "static";
    case ControllerKind::kPid: return "pid";
    case ControllerKind::kJacobian: return "jacobian";
    case ControllerKind::kNone: return "none";
  }
  return "?";
}

const char* RunStatusName(RunStatus status) {
  switch (status) {
    case RunStatus::kConverged: return "converged";
    case RunStatus::kTimeout: return "timeout";
    case RunStatus::kDiverged: return "diverged";
    case RunStatus::kForceLimit: return "force_limit";
    case RunStatus::kUnstable: return "unstable";
    case RunStatus::kSensingLost: return "sensing_lost";
    case RunStatus::kError: return "error";
  }
  return "?";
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

// Post-hoc: first frame from which |e| stays below the band for `hold` seconds.
double TimeToBand(const std::vector<FrameRecord>& frames, double band, double hold) {
  int streak_start = -1;
  for (size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].error.norm() < band) {
      if (streak_start < 0) streak_start = static_cast<int>(i);
      if (frames[i].t - frames[streak_start].t >= hold) return frames[streak_start].t;
    } else {
      streak_start = -1;
    }
  }
  return -1;
}

class StageTimer {
 public:
  explicit StageTimer(const Clock& clock) : clock_(clock) {}
  void Start() {
    if (clock_) last_ = clock_();
  }
  void Lap(const std::string& stage) {
    if (!clock_) return;
    const double now = clock_();
    sums_[stage] += 1e3 * (now - last_);
    last_ = now;
  }
  void Add(const std::string& stage, double ms) { sums_[stage] += ms; }
  std::vector<std::pair<std::string, double>> Mean(size_t frames) const {
    std::vector<std::pair<std::string, double>> out;
    for (const auto& [name, sum] : sums_) out.emplace_back(name, frames ? sum / frames : 0.0);
    return out;
  }

 private:
  const Clock& clock_;
  double last_ = 0;
  std::map<std::string, double> sums_;  // ordered: deterministic output
};

// gamma^inf_f at x by warm-started CG (the LU oracle is far too slow for 7103 nodes
// every frame); keeps the previous solution if CG fails.
Eigen::Matrix3d FeatureStaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x, const EmbeddedPoint& feature,
                                   StaticGammaSolver& solver, int threads) {
  SolveStaticGammaCg(model, x, solver, 1e-4, 1500, /*clamp_on_negative_curvature=*/true, threads);
  return feature.Gamma(solver.gamma);
}

}  // namespace

LoopResult RunClosedLoop(const LoopConfig& cfg, CoarseSetup coarse, Backend& backend, const Clock& clock,
                         const FrameCallback& on_frame) {
  const MsmModel& model = *coarse.model;
  if (model.manipulated.size() != 1)
    throw std::invalid_argument("closed loop: the coarse model needs exactly one manipulated node");
  const double model_frame = cfg.frame_dt / model.dt;
  const int substeps = static_cast<int>(std::lround(model_frame));
  if (substeps < 1 || std::abs(model_frame - substeps) > 1e-9)
    throw std::invalid_argument("closed loop: frame_dt / model dt = " + std::to_string(model_frame) +
                                " must be a positive integer");
  LoopResult result;
  backend.SetThreads(cfg.threads);
  MsmState& state = coarse.state;
  PropagationState prop_scratch(model);
  Eigen::Matrix3Xd fc = Eigen::Matrix3Xd::Zero(3, model.num_nodes);
  const Eigen::Matrix3Xd no_force = Eigen::Matrix3Xd::Zero(3, model.num_nodes);
  PidState pid;
  BroydenState broyden;
  Eigen::Vector3d static_remaining = Eigen::Vector3d::Zero();
  Eigen::Matrix3d static_gamma_f = Eigen::Matrix3d::Zero();
  StaticGammaSolver static_solver;
  bool static_waiting = true;
  int static_still_frames = 0;
  Eigen::Vector3d prev_feature = Eigen::Vector3d::Zero();
  Eigen::Vector3d tool_position = Eigen::Vector3d::Zero();  // relative to start [m]
  double invalid_time = 0;
  double streak = 0;  // [s] time |e| has been inside the band
  StageTimer timer(clock);
  const int max_frames = static_cast<int>(std::ceil(cfg.duration / cfg.frame_dt - 1e-9));
  bool stopped = false;

  for (int b = 0; b < max_frames && !stopped; ++b) {
    FrameRecord rec;
    rec.t = b * cfg.frame_dt;
    timer.Start();
    Observation obs = backend.Sense();
    timer.Lap("sense");
    for (const auto& [name, ms] : backend.StageTimes()) timer.Add(name, ms);  // truth, render, perception
    rec.sensing_valid = obs.valid;
    if (!obs.valid) rec.sensing_note = obs.invalid_reason;
    rec.true_error = obs.truth_feature - coarse.desired;
    rec.force_n = obs.force_n;
    rec.tool_at_floor = obs.tool_at_floor;
    result.max_force_n = std::max(result.max_force_n, obs.force_n);
    FrameSpec frame;
    frame.substeps = substeps;
    frame.profile = cfg.profile;
    frame.threads = cfg.threads;  // the coarse model's advance and drift (same bits whatever the count)
    Eigen::Vector3d velocity = Eigen::Vector3d::Zero();

    if (!obs.valid) {
      // a stale or invalid frame never produces a command: hold still
      invalid_time += cfg.frame_dt;
      rec.error = result.frames.empty() ? Eigen::Vector3d::Zero() : result.frames.back().error;
      frame.constraint_force = &no_force;
      if (invalid_time > cfg.max_invalid_time) {
        result.status = RunStatus::kSensingLost;
        result.reason = "no valid observation for " + std::to_string(invalid_time) + " s: " + obs.invalid_reason;
        stopped = true;
      }
    } else {
      invalid_time = 0;
      rec.error = obs.feature - coarse.desired;
      // 2. correction (IV-B)
      if (cfg.correction && coarse.correspond && obs.observed_nodes.empty() && obs.cloud.cols() > 0) {
        std::string why;
        if (!coarse.correspond(state.x, obs, cfg.threads, &why)) {
          obs.observed_nodes.clear();
          obs.targets.resize(3, 0);
          rec.sensing_note = "no correction: " + why;
        }
      }
      rec.observed_nodes = static_cast<int>(obs.observed_nodes.size());
      if (cfg.correction) {
        rec.model_drift = CorrectionForces(model, state, obs, cfg.correction_gain, fc);
        frame.constraint_force = &fc;
      } else {
        frame.constraint_force = &no_force;
      }
      timer.Lap("correction");
      // 3. propagation (III-B): only the PA law uses gamma_f and ^ind r_f; with the
      // static gamma^inf only the drift ^ind r_f is needed (the same bits, no tangent)
      Propagation p;
      p.x_f_start = coarse.feature.Position(state.x);
      const bool static_gamma = cfg.gamma_mode == LoopConfig::GammaMode::kStatic;
      if (cfg.controller == ControllerKind::kPa) {
        const PropagationMode mode = static_gamma ? PropagationMode::kDrift
                                     : cfg.gamma_mode == LoopConfig::GammaMode::kAccumulated ? PropagationMode::kAccumulated
                                                                                             : PropagationMode::kFrame;
        p = PropagateFrame(model, state, coarse.feature, frame, mode, prop_scratch);
        timer.Lap("propagation");
      }
      if (static_gamma && cfg.controller == ControllerKind::kPa) {
        if (b % std::max(1, cfg.static_gamma_every) == 0) {
          static_gamma_f = FeatureStaticGamma(model, state.x, coarse.feature, static_solver, cfg.threads);
          rec.static_gamma_ok = static_solver.last_ok ? (static_solver.last_clamped ? 2 : 1) : 0;
        }
        p.gamma_f = static_gamma_f;
        timer.Lap("static_gamma");
      }
      rec.gamma_f = p.gamma_f;
      rec.ind_r_f = p.ind_r_f;
      rec.model_feature_error = (p.x_f_start - obs.feature).norm();
      if (p.fault) {
        result.status = RunStatus::kUnstable;
        result.reason = "coarse model prediction: " + p.fault.Describe();
        stopped = true;
      }
      // 4. control (none once the run is stopping: the last command is zero)
      switch (stopped ? ControllerKind::kNone : cfg.controller) {
        case ControllerKind::kNone:
          break;
        case ControllerKind::kPa:
          velocity = ComputePaVelocity(p.gamma_f, p.ind_r_f, rec.error, cfg.frame_dt, cfg.pa, &rec.gamma_rank);
          break;
        case ControllerKind::kPid:
          velocity = ComputePidVelocity(cfg.pid, pid, rec.error, cfg.frame_dt);
          break;
        case ControllerKind::kJacobian:
          velocity = ComputeBroydenVelocity(cfg.jacobian, broyden, obs.feature, tool_position, rec.error);
          break;
        case ControllerKind::kStatic: {
          // law (6), once per equilibrium: move by -(gamma^inf_f)^+ e, then wait
          const double feature_speed = b > 0 ? (obs.feature - prev_feature).norm() / cfg.frame_dt : 0.0;
          if (static_waiting) {
            static_still_frames = feature_speed < cfg.static_settle_speed ? static_still_frames + 1 : 0;
            if (static_still_frames >= 3 && rec.error.norm() >= cfg.band) {
              const Eigen::Matrix3d gamma_inf = FeatureStaticGamma(model, state.x, coarse.feature, static_solver, cfg.threads);
              static_remaining = ComputeStaticDisplacement(gamma_inf, rec.error, cfg.pa.rank_tol);
              static_waiting = false;
            }
          }
          if (!static_waiting) {
            velocity = SaturateNorm(static_remaining / cfg.frame_dt, cfg.pa.v_max);
            if (static_remaining.norm() < 1e-7) {
              static_waiting = true;
              static_still_frames = 0;
            }
          }
          break;
        }
      }
      prev_feature = obs.feature;
      timer.Lap("control");
    }
    rec.velocity = velocity;
    // 5. act, 6. advance the coarse model with what the tool really did
    const Eigen::Vector3d moved = backend.Act(velocity, cfg.frame_dt);
    timer.Lap("act");
    rec.tool_displacement = moved;
    tool_position += moved;
    if (cfg.controller == ControllerKind::kStatic && !static_waiting) static_remaining -= moved;
    Eigen::Matrix3Xd delta(3, 1);
    delta.col(0) = moved;
    if (!stopped && !AdvanceFrame(model, state, delta, frame, prop_scratch)) {  // packed path, same bits
      result.status = RunStatus::kUnstable;
      result.reason = "coarse model: " + state.fault.Describe();
      stopped = true;
    }
    timer.Lap("model");
    if (!stopped && !backend.Fault().empty()) {
      result.status = RunStatus::kUnstable;
      result.reason = backend.Fault();
      stopped = true;
    }
    if (!stopped && !rec.error.allFinite()) {
      result.status = RunStatus::kUnstable;
      result.reason = "non-finite error at t = " + std::to_string(rec.t);
      stopped = true;
    }
    if (!stopped && obs.force_n > cfg.force_limit) {
      result.status = RunStatus::kForceLimit;
      result.reason = "force " + std::to_string(obs.force_n) + " N > limit " + std::to_string(cfg.force_limit) + " N";
      stopped = true;
    }
    if (!stopped && rec.error.norm() > cfg.divergence_error) {
      result.status = RunStatus::kDiverged;
      result.reason = "|e| = " + std::to_string(1e3 * rec.error.norm()) + " mm > " +
                      std::to_string(1e3 * cfg.divergence_error) + " mm";
      stopped = true;
    }
    streak = (obs.valid && rec.error.norm() < cfg.band) ? streak + cfg.frame_dt : 0.0;
    result.frames.push_back(rec);
    if (on_frame && !on_frame(rec)) {
      result.status = RunStatus::kError;
      result.reason = "interrupted";
      stopped = true;
    }
    if (!stopped && cfg.stop_when_converged && streak >= cfg.hold + cfg.final_window + 1e-9) {
      result.status = RunStatus::kConverged;
      result.reason = "inside the band for " + std::to_string(streak) + " s";
      stopped = true;
    }
  }
  // summary
  const int window = std::max(1, static_cast<int>(std::lround(cfg.final_window / cfg.frame_dt)));
  const int n = static_cast<int>(result.frames.size());
  double sum = 0;
  int count = 0;
  for (int i = std::max(0, n - window); i < n; ++i, ++count) sum += result.frames[i].error.norm();
  result.final_error = count ? sum / count : 0.0;
  result.time_to_band = TimeToBand(result.frames, cfg.band, cfg.hold);
  if (!stopped) {
    const bool ok = result.time_to_band >= 0 && result.final_error <= cfg.band;
    result.status = ok ? RunStatus::kConverged : RunStatus::kTimeout;
    result.reason = ok ? "inside the band at the time limit" : "time limit reached outside the band";
  }
  result.profile_ms = timer.Mean(result.frames.size());
  result.final_coarse_x = state.x;
  return result;
}

}  // namespace softservo

// The closed loop of Fig. 1, one camera frame at a time, against a backend.
//
// Frame b (at t = b Delta t):
//   1. sense: the backend returns the measured feature x_f and, for correction, the
//      observed positions p_hat of (some of) the coarse model's surface nodes;
//   2. correct (IV-B): f_c,s = K (p_hat_s - x_s) on observed surface nodes, 0 elsewhere,
//      held constant over the frame;
//   3. propagate (III-B): ^ind x, gamma_f, ^ind r_f over the frame with Delta_m = 0;
//   4. control: velocity of the manipulated point from the chosen law;
//   5. act: the backend executes a velocity for one frame (with its own limits) and
//      reports the displacement its tool really made: this frame's, or with a command
//      delay of one frame (LoopConfig::command_delay_frames) the previous frame's;
//   6. advance the coarse model over the frame with that displacement (exact steps).
// The loop stops on convergence (optional), divergence, force limit, a model fault,
// lost sensing, or the time limit; its result always says which (StopRule below).
// With camera sensing, a frame whose marker is hidden takes x_f from the coarse model
// while the model stays on the observed surface near it (LoopConfig::FeatureModel).
// In closed_loop.cc, RunFrame is this list, one named call per step: Sense, Correct,
// Propagate, Control, Act, AdvanceCoarseModel, then the stop rules.
//
// Pure computation: time comes from an injected clock (for the profile only).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "core/control/controllers.h"
#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/task/target.h"
#include "core/util/enum_names.h"

namespace softservo {

// What a backend sees at the start of a frame. Positions in the control frame [m].
struct Observation {
  bool valid = false;                 // false: no usable measurement this frame
  std::string invalid_reason;         // why (when !valid); when !feature_seen, why the marker was not
  // false (camera sensing): the frame is valid (its cloud usable) but the feature was not
  // measured (the marker hidden or lost); the loop then carries x_f on the coarse model
  // (LoopConfig::FeatureModel) or, with that off, treats the frame as invalid
  bool feature_seen = true;
  Eigen::Vector3d feature = Eigen::Vector3d::Zero();  // measured x_f (when feature_seen)
  int marker_area_px = 0;  // camera sensing: the marker's component [px] (0: none found, or not a camera)
  double marker_expected_area_px = 0;  // camera sensing: a whole marker disc on its fitted plane [px] (0: unknown)
  std::vector<int32_t> observed_nodes;                // coarse surface nodes with a target
  Eigen::Matrix3Xd targets;                           // p_hat (3 x observed_nodes)
  // Camera sensing: the object's points as seen (stick and table removed), control frame
  // [m] (3 x n). When non-empty and no targets are given, CoarseSetup::correspond turns
  // them into observed_nodes/targets against the model's current shape (IV-B).
  Eigen::Matrix3Xd cloud;
  // Simulation only: where the feature really is (control frame) [m]; NaN on the rig.
  Eigen::Vector3d truth_feature = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  double force_n = 0.0;                               // |F| measured at the tool [N]
  // The tool rests on its workspace floor (the table, robot limits): it cannot move in
  // -z this frame (recorded; the controllers do not use it).
  bool tool_at_floor = false;
  // When the frame sensed was acquired [s]: the camera's stamp (RgbdFrame::stamp_s; the
  // simulation time for the oracle); NaN when no frame was sensed (a grab that failed).
  double stamp_s = std::numeric_limits<double>::quiet_NaN();
  // Several points and tools (docs/multipoint.md#wiring; empty with one each): the
  // features 2..F measured (3 x (F-1)) [m] and where they really are (simulation; NaN on
  // a rig), and |F| at tools 2..M [N]. Point 1 and tool 1 are the fields above.
  Eigen::Matrix3Xd more_features;
  Eigen::Matrix3Xd more_truth_features;
  std::vector<double> more_force_n;
};

// A backend: the simulated world (sim/) or the rig (rig/). One virtual call per frame.
class Backend {
 public:
  virtual ~Backend() = default;
  virtual Observation Sense() = 0;
  // Executes the manipulated point's commanded velocity [m/s] for one frame of
  // frame_dt [s]; returns the tool's actual displacement [m] over that frame.
  virtual Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) = 0;
  // Several tools: executes each tool's velocity (3 x M) [m/s] for one frame, each through
  // its own limits; returns each tool's displacement (3 x M) [m]. The default drives one
  // tool (Act) and throws std::invalid_argument for more.
  virtual Eigen::Matrix3Xd ActTools(const Eigen::Matrix3Xd& velocities, double frame_dt);
  // True if Sense and Act touch nothing of the loop's own stages (the coarse model, the
  // correspondence hook) and their results do not depend on when, between frames, they
  // run: with a command delay (LoopConfig::command_delay_frames = 1) and two threads the
  // loop then calls them on its own thread while the controller's stages run on a second
  // one (RunClosedLoop).
  virtual bool RunsBesideController() const { return false; }
  // Non-empty if the backend itself failed (e.g. the truth model went unstable).
  virtual std::string Fault() const { return {}; }
  // True if Fault() is a safety stop (the rig's safety layer, rig/safety.h): the run
  // ends `safety_stop` rather than `unstable`.
  virtual bool SafetyStopped() const { return false; }
  // Per-stage times of the last frame [ms], name -> value (for the profile).
  virtual std::vector<std::pair<std::string, double>> StageTimes() const { return {}; }
  // Threads the backend may use inside Sense / Act (LoopConfig::threads); a simulated
  // world's results must not depend on it.
  virtual void SetThreads(int /*threads*/) {}
};

enum class ControllerKind { kPa, kStatic, kPid, kJacobian };
inline constexpr EnumName<ControllerKind> kControllerNames[] = {{ControllerKind::kPa, "pa"},
                                                                {ControllerKind::kStatic, "static"},
                                                                {ControllerKind::kPid, "pid"},
                                                                {ControllerKind::kJacobian, "jacobian"}};
static_assert(NamesEveryValue(kControllerNames));
// A name of kControllerNames; throws std::invalid_argument naming the choices otherwise.
ControllerKind ParseControllerKind(const std::string& name);
constexpr const char* ControllerName(ControllerKind kind) { return NameOf(kControllerNames, kind); }

struct LoopConfig {
  double frame_dt = 1.0 / 30;       // [s] Delta t
  double duration = 30.0;           // [s] time limit
  ControllerKind controller = ControllerKind::kPa;
  PaGains pa;
  PidGains pid;
  BroydenGains jacobian;
  StaticLawGains static_law;        // its wait/move state machine (rank_tol, v_max: pa's)
  ManipulationProfile profile = ManipulationProfile::kStep;  // of x_m within a frame
  // PA's propagation matrix gamma_f:
  //   kFrame: the paper's, over one frame with gamma = 0 at the frame start (Appendix);
  //   kAccumulated: the same recursion never reset (PropagationMode::kAccumulated);
  //   kStatic: gamma^inf_f of III-A at the current model state (sparse solve, every
  //            static_gamma_every frames), i.e. the paper's assumption that a
  //            displacement propagates to all points within the frame.
  // ^ind r_f always comes from the one-frame Delta_m = 0 prediction.
  enum class GammaMode { kFrame, kAccumulated, kStatic } gamma_mode = GammaMode::kFrame;
  int static_gamma_every = 1;
  // The gamma^inf solve (warm-started block-Jacobi CG) of GammaMode::kStatic and of the
  // static law; a failed solve keeps the previous solution.
  struct StaticGammaCg {
    double tolerance = 1e-4;                 // [-] relative residual
    int max_iterations = 1500;
    // PA with gamma = static: > 0 spreads each solve over frames, this many CG iterations
    // a frame (the worst frame bounded; RunClosedLoop's UpdateStaticGamma); 0 solves it
    // whole in its frame. 20: chosen by measurement (docs/performance.md#gamma-projection)
    int iterations_per_frame = 20;
  } static_gamma_cg;
  // worker threads inside a frame's steps (the static gamma solve, the truth's and the
  // coarse model's advance, the correction's queries); a run's results are
  // bit-identical whatever the count. With command_delay_frames = 1, two threads and a
  // backend that runs beside the controller (Backend::RunsBesideController), the second
  // thread runs the controller's stages while the first runs the backend's, each stage
  // on one thread.
  int threads = 1;
  // Frames between the frame whose observation a command comes from and the frame the
  // backend executes it over: 0, frame b's command moves the tool over frame b (the
  // paper's loop); 1, over frame b + 1 (frame 0 executes zero), so the backend's advance
  // over frame b and its sensing of frame b + 1 need nothing of frame b's controller.
  int command_delay_frames = 0;
  // [-] every command scaled by 1 + this before it is executed (0: none): a chaos probe
  // (docs/findings.md#law-ablation: does a run keep its outcome under a 1e-12 change?)
  double command_perturbation = 0;
  bool correction = true;            // apply f_c from the observations
  Eigen::Vector3d correction_gain = Eigen::Vector3d(30, 10, 30);  // [N/m] K of f_c = K (p - x)
  double band = 1e-3;                // [m] convergence band (and the static law's: no move inside it)
  double hold = 1.0;                 // [s] |e| < band this long = converged
  bool stop_when_converged = true;   // stop after hold + final window once converged
  double final_window = 1.0;         // [s] final error = mean |e| over this window
  double force_limit = 40.0;         // [N] stop (force_limit) above this
  double divergence_error = 0.15;    // [m] stop (diverged) when |e| exceeds this
  double max_invalid_time = 1.0;     // [s] stop (sensing_lost) after this long without data
  // The feature while the marker is hidden (an observation with feature_seen = false:
  // a valid cloud, no marker). The coarse model carries x_f from where the marker last put
  // it, at the last frame whose marker was whole (clean_area_ratio): by its static
  // response (carry = kStatic) or by its feature node, kept on the observed surface by
  // f_c (kModel: x_f = x_f,model + o, o = x_f - x_f,model then). It is trusted while the
  // model is on the observed surface around the feature: at least min_nodes observed
  // nodes (this frame's correction targets) within `radius` of x_f,model, and the RMS of
  // their gaps |p_hat - x| at most max_residual; and while the tool's path since is at
  // most max_path; else the frame is invalid (no command;
  // sensing_lost after max_invalid_time). When the marker is seen again and its
  // feature differs from the carried one by d, the loop's feature is the marker's plus
  // an offset started at d shortened by handback_step and shortened by handback_step a
  // frame after that (0 once |d| <= handback_step): no step of the loop's feature above
  // handback_step beyond the marker's own motion, chosen below the marker's noise floor
  // (docs/findings.md#hidden-marker).
  struct FeatureModel {
    bool enabled = true;            // false: a frame without the marker is invalid
    // how the carried feature moves from where the marker last put it: kStatic by the
    // model's static response, x_f = x_f,marker + sum over the frames since of
    // gamma^inf_f dx_m (III-A: what the law itself predicts the feature to do), kModel
    // with the model's feature node, x_f = x_f,model + o (the dynamic coarse model)
    enum class Carry { kStatic, kModel } carry = Carry::kStatic;
    double radius = 0.015;          // [m] the feature's neighbourhood on the model
    int min_nodes = 5;              // observed nodes needed in it
    // [m] RMS |p_hat - x| over them, above: not trusted. Above the largest gap of the
    // model the law runs on while the marker is seen (9.5 mm on L-F/L-N at default sizes,
    // 7.1 mm on reduced models: the coarse model lags the object by several mm on the
    // approach, docs/findings.md#hidden-marker): only a model off the surface beyond that
    // is refused, not the one every marker frame commands from
    double max_residual = 0.012;
    double handback_step = 1e-4;    // [m] per frame, the hand-back offset's decrease
    // [m] the tool's path since the last marker frame beyond which the carried feature is
    // not trusted (frames invalid: no command, so the tool stops and the path with it);
    // the carry's error grows with that path (docs/findings.md#hidden-marker); 0: no limit
    double max_path = 0.004;
    // the carry starts from the last marker frame whose marker is whole: its area at
    // least clean_area_ratio x the largest seen in the run (a marker partly covered by
    // the stick keeps a biased centroid, docs/findings.md#hidden-marker); frames without
    // an area (Observation::marker_area_px = 0: not a camera) count as whole
    double clean_area_ratio = 0.9;
  } feature_model;
  // Stall (no progress): |e| has stayed above near_band x band and has not fallen below
  // (1 - progress) times its value at the last progress for `time` seconds -> stalled,
  // with the causes that held over that time (StallWatch). time = 0 turns the rule off.
  struct Stall {
    double time = 10.0;            // [s] T
    double progress = 0.1;         // [-] relative decrease of |e| that counts as progress
    double near_band = 2.0;        // [-] |e| below this x band counts as progress (near the band)
    double cause_fraction = 0.5;   // [-] a cause is named when it held in this share of the frames
    double saturated = 0.999;      // [-] |v| >= this x the law's v_max: the command is saturated
    double weak_ratio = 0.1;       // [-] sigma_min / sigma_max of gamma_f below this: a weak direction
    double weak_alignment = 0.9;   // [-] |cos(v, weak right singular vector)| above this: along it
    double blocked = 0.5;          // [-] the tool made less than this share of the commanded motion
    double idle = 0.05;            // [-] |v| below this x the law's v_max: the law asks for ~nothing
  } stall;
  // rounding slack of time comparisons: frame_dt / model dt must be within it of an
  // integer, the frame count is ceil(duration / frame_dt - it), and the
  // convergence stop needs streak >= hold + final_window + it
  static constexpr double kTimeSlack = 1e-9;
  // Several tools (docs/multipoint.md#wiring; empty with one): the force limits of tools
  // 2..M [N] (tool 1's is force_limit), and every tool's speed limit of the stacked law's
  // common saturation (M12) [m/s] (M; empty: pa.v_max for each)
  std::vector<double> more_force_limits;
  Eigen::VectorXd tool_v_max;
};
// /controller/gamma's values
inline constexpr EnumName<LoopConfig::GammaMode> kGammaModeNames[] = {{LoopConfig::GammaMode::kFrame, "frame"},
                                                                      {LoopConfig::GammaMode::kAccumulated, "accumulated"},
                                                                      {LoopConfig::GammaMode::kStatic, "static"}};
static_assert(NamesEveryValue(kGammaModeNames));
// /loop/feature_model/carry's values
inline constexpr EnumName<LoopConfig::FeatureModel::Carry> kFeatureModelCarryNames[] = {
    {LoopConfig::FeatureModel::Carry::kStatic, "static"}, {LoopConfig::FeatureModel::Carry::kModel, "model"}};
static_assert(NamesEveryValue(kFeatureModelCarryNames));

// The coarse model the controller uses, and where the task lives on it.
struct CoarseSetup {
  const MsmModel* model = nullptr;
  MsmState state;                 // initial state (settled)
  EmbeddedPoint feature;          // the feature point on the coarse model
  // x_f^des (core/task/target.h): a fixed point, or from what is seen (a rig): the first
  // valid observation's feature - e(0); the frames before that one have no error.
  TaskTarget target;
  // Several feature points (docs/multipoint.md#wiring; empty: one): points 2..F on the
  // coarse model, their targets, and every point's weight w_p (F; empty: all 1). Several
  // tools: the model's manipulated nodes (MsmModel::manipulated, tool k = its k-th).
  std::vector<EmbeddedPoint> more_features;
  std::vector<TaskTarget> more_targets;
  Eigen::VectorXd feature_weights;
  // Camera sensing (IV-B): fills obs.observed_nodes / obs.targets from obs.cloud at the
  // model's positions x (rigid ICP of the visible model surface, then two-way nearest
  // neighbours). Returns false with a reason when no correspondence can be made (the
  // frame then corrects nothing). `threads`: the loop's (LoopConfig::threads), which the
  // hook may use; its result must not depend on them. Empty: observations carry their
  // targets (oracle).
  std::function<bool(const Eigen::Matrix3Xd& x, Observation& obs, int threads, std::string* why)> correspond;
  // Optional, for a probe (softservo probe): sees the coarse model's state at each
  // frame's end, after its advance and before the frame callback (the state the next
  // frame starts from). It must not change anything the loop uses.
  std::function<void(const MsmState& state)> on_frame_end;
};

struct FrameRecord {
  double t = 0;                        // [s] at frame start (frame index x frame_dt)
  double stamp_s = std::numeric_limits<double>::quiet_NaN();  // [s] Observation::stamp_s
  Eigen::Vector3d error = Eigen::Vector3d::Zero();  // e = x_f - x_f^des [m]
  double force_n = 0;
  // [m/s] commanded this frame (executed over it, or over the next one with a command delay)
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  Eigen::Vector3d executed_velocity = Eigen::Vector3d::Zero();  // [m/s] the command executed over this frame
  Eigen::Vector3d tool_displacement = Eigen::Vector3d::Zero();  // [m] actually made over this frame
  double model_drift = 0;              // [m] RMS |p_hat - x_s| over observed nodes
  double model_feature_error = 0;      // [m] |coarse x_f - measured x_f|
  Eigen::Matrix3d gamma_f = Eigen::Matrix3d::Zero();
  Eigen::Vector3d ind_r_f = Eigen::Vector3d::Zero();  // [m]
  int gamma_rank = 0;
  int static_gamma_ok = -1;  // gamma^inf solve ended this frame: 1 ok, 0 failed (previous kept), -1 none
  // of the solve that ended this frame (NaN when none): its iterations, lambda_min, the
  // compressed springs and the smallest |d| / l0 at its state (StaticGammaSolver::last_*)
  double static_gamma_iterations = std::numeric_limits<double>::quiet_NaN();
  double static_gamma_lambda_min = std::numeric_limits<double>::quiet_NaN();
  double static_gamma_compressed = std::numeric_limits<double>::quiet_NaN();
  double static_gamma_min_stretch = std::numeric_limits<double>::quiet_NaN();
  bool sensing_valid = true;
  std::string sensing_note;  // why the frame was invalid, or why it corrected nothing
  // where x_f came from (LoopConfig::FeatureModel): the marker (its measurement, plus
  // the hand-back offset while it decays) or the coarse model (the marker hidden)
  enum class FeatureSource { kMarker, kModel } feature_source = FeatureSource::kMarker;
  // [m] on a valid frame with FeatureModel::enabled, after its correspondences: the RMS gap
  // |p_hat - x| over the observed nodes within FeatureModel::radius of the model's feature
  // (the carry's trust measure on a frame without the marker; on a marker frame the same
  // measure, the margin of max_residual); NaN when no node near it was observed
  double feature_residual = std::numeric_limits<double>::quiet_NaN();
  int feature_nodes = 0;     // ... and how many nodes that was
  // [m] |loop's feature - marker's| on a marker frame (the hand-back offset still applied)
  double handback_offset = 0;
  int observed_nodes = 0;    // surface nodes with a correction target this frame
  // [m] the coarse model's feature node x_f,model at the frame's start (before its correction)
  Eigen::Vector3d model_feature = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  int marker_area_px = 0;    // Observation::marker_area_px
  double marker_expected_area_px = 0;  // Observation::marker_expected_area_px
  bool tool_at_floor = false;  // the tool rested on its workspace floor when commanded
  // simulation only: x_f(true) - x_f^des [m], NaN on the rig (measurement error = error - true_error)
  Eigen::Vector3d true_error = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  // PA's command and its parts (PaCommand; zero for the other controllers and on frames
  // that command nothing): gamma_f's singular values (descending), the inverse's gain
  // along each, the weak direction (right singular vector of sigma_3), the feedback and
  // drift (feedforward) parts before saturation [m/s], the damping used and whether the
  // command saturated
  Eigen::Vector3d gamma_sigma = Eigen::Vector3d::Zero();
  Eigen::Vector3d inverse_gain = Eigen::Vector3d::Zero();
  Eigen::Vector3d weak_direction = Eigen::Vector3d::Zero();
  Eigen::Vector3d command_feedback = Eigen::Vector3d::Zero();
  Eigen::Vector3d command_feedforward = Eigen::Vector3d::Zero();
  double command_lambda = 0;
  bool command_saturated = false;
  // [-] the estimated error of the gamma_f in use (LoopState's, (Q3) of PaInputs): the
  // largest change of gamma^inf_f between consecutive solves over the last
  // kGammaErrorSolves solves; NaN when not estimated (not PA with gamma = static)
  double gamma_error = std::numeric_limits<double>::quiet_NaN();
  // Several points and tools (docs/multipoint.md#wiring; empty with one each): points
  // 2..F's errors and true errors (3 x (F-1)) [m], tools 2..M's commands [m/s], executed
  // displacements [m] (3 x (M-1)) and |F| [N]; `distance` [m], what the stop rules and the
  // summary take for |e| (Distance: the worst point's |e_p| with F <= M, with F > M the weighted
  // error the tools can still remove, |Omega (E - r)| (M13); NaN with one point: |e|); the
  // stacked command's common saturation factor (M12)
  Eigen::Matrix3Xd more_error, more_true_error, more_velocity, more_tool_displacement;
  std::vector<double> more_force_n;
  double distance = std::numeric_limits<double>::quiet_NaN();
  double worst_error = std::numeric_limits<double>::quiet_NaN();  // [m] max_p |e_p| (NaN: one point)
  double command_scale = std::numeric_limits<double>::quiet_NaN();
};

// The distance the stop rules, the band and the summary use for a frame: |e| with one
// point, else FrameRecord::distance.
inline double Distance(const FrameRecord& rec) { return std::isnan(rec.distance) ? rec.error.norm() : rec.distance; }

// Solves over which FrameRecord::gamma_error takes its largest change.
inline constexpr int kGammaErrorSolves = 4;

// What PA's command did over the last `window_s` seconds of valid frames
// (summary.json's `command`): the share of frames that saturated, the sign changes of
// the command along the weak direction (|v . weak| above 1e-6 m/s on both frames), and
// the drift term's share of the command along it, sum |ff . weak| / sum (|fb . weak| +
// |ff . weak|) (0 when both are 0).
struct CommandStats {
  int frames = 0;
  double saturated_fraction = 0;
  int weak_sign_flips = 0;
  double feedforward_weak_share = 0;
};
CommandStats ComputeCommandStats(const std::vector<FrameRecord>& frames, double window_s);

// kRefused: never by the loop; `run --require-feasible` and `rig` write it for a task the
// plan predicts infeasible, refused before any motion (tools/plan_command.h, PlanGate).
enum class RunStatus { kConverged, kTimeout, kDiverged, kForceLimit, kUnstable, kSensingLost, kError, kStalled, kSafetyStop, kKilled, kRefused };
// the `status` of summary.json
inline constexpr EnumName<RunStatus> kRunStatusNames[] = {
    {RunStatus::kConverged, "converged"},   {RunStatus::kTimeout, "timeout"},
    {RunStatus::kDiverged, "diverged"},     {RunStatus::kForceLimit, "force_limit"},
    {RunStatus::kUnstable, "unstable"},     {RunStatus::kSensingLost, "sensing_lost"},
    {RunStatus::kError, "error"},           {RunStatus::kStalled, "stalled"},
    {RunStatus::kSafetyStop, "safety_stop"}, {RunStatus::kKilled, "killed"},
    {RunStatus::kRefused, "refused"}};
static_assert(NamesEveryValue(kRunStatusNames));
constexpr const char* RunStatusName(RunStatus status) { return NameOf(kRunStatusNames, status); }
// the `feature_source` column of timeseries.csv
inline constexpr EnumName<FrameRecord::FeatureSource> kFeatureSourceNames[] = {
    {FrameRecord::FeatureSource::kMarker, "marker"}, {FrameRecord::FeatureSource::kModel, "model"}};
static_assert(NamesEveryValue(kFeatureSourceNames));
constexpr const char* FeatureSourceName(FrameRecord::FeatureSource source) { return NameOf(kFeatureSourceNames, source); }

// The loop's own stages, in frame order; LoopStageName gives the keys of
// LoopResult::profile_ms (and of summary.json's profile_ms). A backend adds its own
// (Backend::StageTimes: "truth", "render", "perception").
enum class LoopStage { kSense, kCorrection, kPropagation, kStaticGamma, kControl, kAct, kModel };
inline constexpr EnumName<LoopStage> kLoopStageNames[] = {
    {LoopStage::kSense, "sense"},     {LoopStage::kCorrection, "correction"}, {LoopStage::kPropagation, "propagation"},
    {LoopStage::kStaticGamma, "static_gamma"}, {LoopStage::kControl, "control"}, {LoopStage::kAct, "act"},
    {LoopStage::kModel, "model"}};
static_assert(NamesEveryValue(kLoopStageNames));
inline constexpr int kNumLoopStages = static_cast<int>(std::size(kLoopStageNames));
constexpr const char* LoopStageName(LoopStage stage) { return NameOf(kLoopStageNames, stage); }

struct LoopResult {
  RunStatus status = RunStatus::kError;
  std::string reason;                  // human-readable detail
  std::vector<FrameRecord> frames;
  double final_error = 0;              // [m] mean |e| over the final window
  // [m] the same over the true error (FrameRecord::true_error); NaN on the rig
  double final_true_error = std::numeric_limits<double>::quiet_NaN();
  double time_to_band = -1;            // [s] first time |e| < band and stays for hold; -1 none
  double max_force_n = 0;
  double longest_no_progress = 0;      // [s] LongestNoProgress over the frames
  std::vector<std::pair<std::string, double>> profile_ms;  // mean per frame [ms], by name
  // [ms] wall time of the controller's share of a frame (what a rig runs: perception,
  // correction, propagation, static_gamma, control, model; not the truth nor the render)
  struct FrameTime {
    double mean = 0, max = 0;
  } controller_frame_ms;
  Eigen::Matrix3Xd final_coarse_x;     // [m] the coarse model's positions at the end
  Eigen::Vector3d desired = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());  // [m] x_f^des
                                       // used (NaN: a target from the first observation, none made)
  // Several points and tools (empty with one each): each point's mean |e_p| and true
  // |e_p| over the final window [m] (F), points 2..F's desired points [m], each tool's
  // max |F| [N] (M); the stop rule's name ("worst point" or "weighted residual")
  std::vector<double> point_final_error, point_final_true_error, tool_max_force_n;
  Eigen::Matrix3Xd more_desired;
  std::string stop_rule;
};

// The stall rule's watch (LoopConfig::Stall): since the last progress of |e| (or the last
// frame inside the band), how long, and in how many of the frames each cause held.
struct StallWatch {
  double since_t = 0;           // [s] time of the last progress
  double error_ref = -1;        // [m] |e| then (-1: not started)
  double time = 0;              // [s] without progress, up to this frame's start
  int frames = 0;               // valid frames since then
  int at_floor = 0;             // the tool rested on its workspace floor
  int blocked = 0;              // the tool made less than Stall::blocked of the commanded motion
  int weak_saturated = 0;       // the command saturated along gamma_f's weak direction
  int idle = 0;                 // the law commanded less than Stall::idle x its v_max
  double sigma_min = 0, sigma_max = 0;  // gamma_f's extreme singular values, last such frame
};

// What a frame established, for the stop rules, gathered in frame order: sensing at
// sense, the prediction's fault after propagate, the advance's after advance, the rest
// (at_frame_end) once the frame is recorded. A fact not yet established keeps its
// default (no reason to stop), so the rules can be asked mid-frame.
struct FrameFacts {
  double t = 0;                        // [s] the frame's start
  bool sensing_valid = true;           // Observation::valid
  double invalid_time = 0;             // [s] without a valid observation, this frame included
  std::string invalid_reason;          // Observation::invalid_reason
  Fault prediction_fault;              // of the coarse model's Delta_m = 0 prediction (PA)
  Fault model_fault;                   // of the coarse model's advance over the frame
  bool at_frame_end = false;           // the facts below are set (else rules 5-9 are not asked)
  std::string backend_fault;           // Backend::Fault()
  bool backend_safety_stop = false;    // Backend::SafetyStopped()
  Eigen::Vector3d error = Eigen::Vector3d::Zero();  // e [m]
  double force_n = 0;                  // [N]
  double streak = 0;                   // [s] |e| inside the band on valid frames, in a row
  bool interrupted = false;            // the frame callback returned false
  StallWatch stall;                    // the stall rule's watch, this frame included
  // Several points and tools: the band's distance and the worst |e_p| [m] (NaN: one point,
  // |e|), |F| at tools 2..M [N]
  double distance = std::numeric_limits<double>::quiet_NaN();
  double worst_error = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> more_force_n;
};
struct LoopStop {
  RunStatus status = RunStatus::kError;
  std::string reason;
};

// The stop rules, the first that holds wins:
//   1. interrupted (the frame callback)          -> killed
//   2. sensing lost: invalid for > max_invalid_time -> sensing_lost
//   3. the coarse model's prediction faulted      -> unstable
//   4. the coarse model's advance faulted         -> unstable
//   5. the backend reports a fault                -> unstable (safety_stop if it is one)
//   6. the error is not finite                    -> unstable
//   7. |F| > force_limit                          -> force_limit
//   8. |e| > divergence_error                     -> diverged
//   9. stop_when_converged and the streak covers hold + final_window -> converged
//  10. no progress of |e| for Stall::time outside the band -> stalled (reason: the causes)
// The loop asks after propagate (2, 3: a stopping frame commands zero), before advance
// (2, 3: a stopping frame leaves the coarse model where it is) and at the frame's end,
// after the frame callback (all). A run that reaches the time limit without a stop is
// converged or timeout (RunClosedLoop's summary).
std::optional<LoopStop> StopRule(const FrameFacts& facts, const LoopConfig& config);

// Rule 10's watch after one more frame (valid or not).
void UpdateStallWatch(const LoopConfig& config, const FrameRecord& frame, StallWatch& watch);

// The longest time the frames went without progress of |e| as rule 10 sees it
// (UpdateStallWatch replayed from the first frame; the largest StallWatch::time): a run's
// margin to the rule is Stall::time / this. 0 without frames.
double LongestNoProgress(const LoopConfig& config, const std::vector<FrameRecord>& frames);

using Clock = std::function<double()>;  // seconds, monotonic; may be empty
using FrameCallback = std::function<bool(const FrameRecord&)>;  // return false to stop

LoopResult RunClosedLoop(const LoopConfig& config, CoarseSetup coarse, Backend& backend,
                         const Clock& clock = {}, const FrameCallback& on_frame = {});

// Correction forces f_c = K (p_hat - x) on the observed nodes, zero elsewhere (IV-B).
// Returns the RMS |p_hat - x| [m] over the observed nodes.
double CorrectionForces(const MsmModel& model, const MsmState& state, const Observation& obs,
                        const Eigen::Vector3d& gain, Eigen::Matrix3Xd& force);

}  // namespace softservo

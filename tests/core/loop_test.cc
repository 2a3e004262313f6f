// The closed loop (core/loop/closed_loop.h) against a scripted backend: a fake Backend
// whose observations, displacements and faults the test sets frame by frame, on a tiny
// real coarse model (a spring lattice, no mocks of core/model).
#include "core/loop/closed_loop.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <limits>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "core/model/propagation.h"
#include "core/model/static_gamma.h"
#include "tests/support/lattice.h"

namespace softservo {
namespace {

constexpr double kFrameDt = 1.0 / 30;

// What the backend does in one frame; unset frames repeat ScriptedBackend::fallback.
struct ScriptedFrame {
  Observation obs;
  bool ideal_robot = true;                                 // moved = velocity * frame_dt
  Eigen::Vector3d moved = Eigen::Vector3d::Zero();         // else this [m]
  std::string fault = {};                                  // Fault() after this frame's Act
};

class ScriptedBackend final : public Backend {
 public:
  std::vector<ScriptedFrame> script;
  ScriptedFrame fallback;
  std::vector<std::string>* log = nullptr;  // events in order, shared with the hooks
  std::vector<Eigen::Vector3d> commands;    // velocities given to Act [m/s]
  int threads = 0;
  std::vector<int> thread_counts;  // the process's threads at each Sense (a frame's start)
  bool beside = false;             // RunsBesideController
  std::vector<std::thread::id> calling_threads;  // of each Sense and Act

  bool RunsBesideController() const override { return beside; }
  Observation Sense() override {
    Log("sense");
    calling_threads.push_back(std::this_thread::get_id());
    const std::filesystem::directory_iterator tasks("/proc/self/task");
    thread_counts.push_back(static_cast<int>(std::distance(begin(tasks), end(tasks))));
    return Current().obs;
  }
  Eigen::Vector3d Act(const Eigen::Vector3d& velocity, double frame_dt) override {
    Log("act");
    calling_threads.push_back(std::this_thread::get_id());
    commands.push_back(velocity);
    const ScriptedFrame& f = Current();
    ++acted_;
    return f.ideal_robot ? Eigen::Vector3d(velocity * frame_dt) : f.moved;
  }
  std::string Fault() const override { return acted_ > 0 ? At(acted_ - 1).fault : std::string(); }
  std::vector<std::pair<std::string, double>> StageTimes() const override { return {{"truth", 2.0}}; }
  void SetThreads(int t) override { threads = t; }

 private:
  const ScriptedFrame& At(int b) const { return b < static_cast<int>(script.size()) ? script[b] : fallback; }
  const ScriptedFrame& Current() const { return At(acted_); }
  void Log(const char* event) {
    if (log) log->push_back(event);
  }
  int acted_ = 0;
};

// A 4 x 3 x 3 lattice of 1 cm, fixed at z = 0, manipulated at a top corner, the feature
// on the top face; the paper's K, D and 600 Hz (20 substeps per frame of 1/30 s).
struct TinyModel {
  TinyModel() {
    const auto l = testing::MakeLattice(4, 3, 3, 0.01);
    MsmParams params;
    params.table = false;
    model = BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, params, NodesBelow(l.nodes, 2, 1e-9),
                                     {l.Index(3, 2, 2)});
    setup.model = &model;
    setup.state = MakeRestState(model);
    setup.feature = EmbeddedPoint{{l.Index(1, 1, 2), l.Index(2, 1, 2), l.Index(1, 2, 2)}, {0.5, 0.3, 0.2}};
    feature_at_rest = setup.feature.Position(setup.state.x);
    setup.target = FixedDesired{feature_at_rest};
    top_node = l.Index(1, 1, 2);
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 4; ++i) top_nodes.push_back(l.Index(i, j, 2));
  }
  MsmModel model;
  CoarseSetup setup;
  Eigen::Vector3d feature_at_rest;
  int top_node = 0;
  std::vector<int32_t> top_nodes;  // the top face, ascending
};

Observation Seen(const Eigen::Vector3d& feature) {
  Observation obs;
  obs.valid = true;
  obs.feature = feature;
  return obs;
}

Observation Unseen(const std::string& why) {
  Observation obs;
  obs.valid = false;
  obs.invalid_reason = why;
  return obs;
}

LoopConfig Config(ControllerKind controller, double duration = 1.0) {
  LoopConfig cfg;
  cfg.frame_dt = kFrameDt;
  cfg.duration = duration;
  cfg.controller = controller;
  return cfg;
}

const Eigen::Vector3d kOff(0.005, 0, 0);  // [m] an error outside the 1 mm band

// ---- each stop status ---------------------------------------------------------------

TEST(ClosedLoop, ConvergedOnceTheStreakCoversHoldAndFinalWindow) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest);  // e = 0 every frame
  LoopConfig cfg = Config(ControllerKind::kPid);
  cfg.hold = 0.1;
  cfg.final_window = 0.1;
  cfg.threads = 2;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kConverged);
  EXPECT_EQ(r.reason.rfind("inside the band for", 0), 0u) << r.reason;
  EXPECT_EQ(r.frames.size(), 7u);  // 6 frames make 0.2 s to rounding, 0.2 + kTimeSlack needs 7
  EXPECT_EQ(r.time_to_band, 0.0);
  EXPECT_EQ(r.final_error, 0.0);
  EXPECT_EQ(backend.threads, 2);  // the loop passes its threads on
}

// Dropped frames inside the band hold the streak: every third frame unseen, the run still
// converges once the valid frames cover hold + final window (a reset on each drop would run
// to the time limit); and leading unseen frames do not start time to band.
TEST(ClosedLoop, DroppedFramesNeitherBreakNorExtendTheStreak) {
  TinyModel m;
  ScriptedBackend backend;
  for (int b = 0; b < 30; ++b)
    backend.script.push_back(ScriptedFrame{b % 3 == 1 ? Unseen("dropped") : Seen(m.feature_at_rest)});
  LoopConfig cfg = Config(ControllerKind::kPid);
  cfg.hold = 0.1;
  cfg.final_window = 0.1;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kConverged);
  EXPECT_EQ(r.reason.rfind("inside the band for", 0), 0u) << r.reason;
  // 7 valid frames as in ConvergedOnceTheStreakCoversHoldAndFinalWindow: frames 0, 2, 3, 5, 6, 8, 9
  EXPECT_EQ(r.frames.size(), 10u);
  // unseen first, then outside the band, then inside: time to band is the first inside frame's
  ScriptedBackend late;
  for (int b = 0; b < 3; ++b) late.script.push_back(ScriptedFrame{Unseen("warming up")});
  for (int b = 0; b < 3; ++b) late.script.push_back(ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  late.fallback.obs = Seen(m.feature_at_rest);
  LoopConfig lc = Config(ControllerKind::kPid);
  lc.hold = 0.05;
  const LoopResult t = RunClosedLoop(lc, m.setup, late);
  EXPECT_EQ(t.status, RunStatus::kConverged);
  EXPECT_NEAR(t.time_to_band, 6 * kFrameDt, 1e-12);
}

TEST(ClosedLoop, TimeoutOrConvergedAtTheTimeLimit) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  const LoopResult out = RunClosedLoop(Config(ControllerKind::kPid, 0.5), m.setup, backend);
  EXPECT_EQ(out.status, RunStatus::kTimeout);
  EXPECT_EQ(out.reason, "time limit reached outside the band");
  EXPECT_EQ(out.frames.size(), 15u);  // ceil(0.5 s * 30 - slack)
  EXPECT_NEAR(out.final_error, 0.005, 1e-15);
  EXPECT_EQ(out.time_to_band, -1);

  ScriptedBackend inside;
  inside.fallback.obs = Seen(m.feature_at_rest);
  LoopConfig cfg = Config(ControllerKind::kPid, 0.5);
  cfg.stop_when_converged = false;
  cfg.hold = 0.2;
  const LoopResult in = RunClosedLoop(cfg, m.setup, inside);
  EXPECT_EQ(in.status, RunStatus::kConverged);
  EXPECT_EQ(in.reason, "inside the band at the time limit");
  EXPECT_EQ(in.frames.size(), 15u);
}

TEST(ClosedLoop, DivergedAboveTheDivergenceError) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Seen(m.feature_at_rest + Eigen::Vector3d(0, 0.2, 0));
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kDiverged);
  EXPECT_EQ(r.frames.size(), 3u);
  EXPECT_NE(r.reason.find("mm > 150"), std::string::npos) << r.reason;
}

TEST(ClosedLoop, ForceLimit) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(3, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  backend.fallback.obs.force_n = 41;
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kForceLimit);
  EXPECT_EQ(r.frames.size(), 4u);
  EXPECT_EQ(r.max_force_n, 41);
  EXPECT_NE(r.reason.find("> limit 40"), std::string::npos) << r.reason;
}

TEST(ClosedLoop, UnstableWhenTheBackendFaults) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  backend.script.assign(3, backend.fallback);
  backend.script[2].fault = "truth model: non-finite";
  // the same frame also exceeds the force limit: the backend's fault comes first
  backend.script[2].obs.force_n = 100;
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kUnstable);
  EXPECT_EQ(r.reason, "truth model: non-finite");
  EXPECT_EQ(r.frames.size(), 3u);
}

TEST(ClosedLoop, UnstableOnANonFiniteError) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Seen(Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()));
  backend.fallback.ideal_robot = false;  // a NaN command would make the coarse model's advance fault first
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kUnstable);
  EXPECT_EQ(r.reason.rfind("non-finite error at t = ", 0), 0u) << r.reason;
  EXPECT_EQ(r.frames.size(), 3u);
}

TEST(ClosedLoop, UnstableWhenTheCoarseModelsAdvanceFaults) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  backend.fallback.ideal_robot = false;
  backend.fallback.moved = Eigen::Vector3d(5, 0, 0);  // 5 m in a frame: past divergence_radius
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kUnstable);
  EXPECT_EQ(r.reason.rfind("coarse model: ", 0), 0u) << r.reason;
  EXPECT_EQ(r.frames.size(), 1u);
}

// A correction target 100 m away pulls a node with 3 kN: the Delta_m = 0 prediction
// diverges. The frame then commands zero and the coarse model is not advanced.
TEST(ClosedLoop, UnstableWhenTheCoarseModelsPredictionFaults) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  backend.fallback.obs.observed_nodes = {m.top_node};
  backend.fallback.obs.targets = m.setup.state.x.col(m.top_node) + Eigen::Vector3d(0, 0, 100.0);
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPa), m.setup, backend);
  ASSERT_EQ(r.status, RunStatus::kUnstable) << r.reason;
  EXPECT_EQ(r.reason.rfind("coarse model prediction: ", 0), 0u) << r.reason;
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_FALSE(backend.commands[1].isZero());
  EXPECT_TRUE(backend.commands[2].isZero());
  EXPECT_EQ(r.frames[2].gamma_rank, 0);  // the law was not asked
  // the two good frames advanced the coarse model; the faulted one left it
  ScriptedBackend two;
  two.script = backend.script;
  two.fallback = two.script[0];
  LoopConfig cfg = Config(ControllerKind::kPa, 2 * kFrameDt);
  const LoopResult first_two = RunClosedLoop(cfg, m.setup, two);
  ASSERT_EQ(first_two.frames.size(), 2u);
  EXPECT_EQ(r.final_coarse_x, first_two.final_coarse_x);
}

TEST(ClosedLoop, SensingLostAfterMaxInvalidTime) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Unseen("marker not found");
  LoopConfig cfg = Config(ControllerKind::kPid);
  cfg.max_invalid_time = 0.12;  // 4 invalid frames
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  EXPECT_EQ(r.status, RunStatus::kSensingLost);
  EXPECT_NE(r.reason.find("marker not found"), std::string::npos) << r.reason;
  ASSERT_EQ(r.frames.size(), 6u);
  for (int b = 2; b < 6; ++b) {
    EXPECT_TRUE(backend.commands[b].isZero()) << b;
    EXPECT_FALSE(r.frames[b].sensing_valid);
    EXPECT_EQ(r.frames[b].sensing_note, "marker not found");
  }
}

// ---- the feature carried on the model while the marker is hidden -------------------

// A camera frame whose marker is hidden: valid, no feature, the top face observed at its
// rest positions + `gap` (the correction's targets).
Observation Hidden(const TinyModel& m, const Eigen::Vector3d& gap = Eigen::Vector3d::Zero()) {
  Observation obs;
  obs.valid = true;
  obs.feature_seen = false;
  obs.invalid_reason = "marker not found";
  obs.observed_nodes = m.top_nodes;
  obs.targets.resize(3, static_cast<Eigen::Index>(m.top_nodes.size()));
  for (size_t k = 0; k < m.top_nodes.size(); ++k)
    obs.targets.col(static_cast<Eigen::Index>(k)) = m.setup.state.x.col(m.top_nodes[k]) + gap;
  return obs;
}

// The coarse feature at each frame's start (from the end-of-frame hook; frame 0's: rest).
void ModelFeatureAtFrameStarts(TinyModel& m, std::vector<Eigen::Vector3d>& out) {
  out = {m.setup.feature.Position(m.setup.state.x)};
  const EmbeddedPoint feature = m.setup.feature;
  m.setup.on_frame_end = [feature, &out](const MsmState& state) { out.push_back(feature.Position(state.x)); };
}

// Frames 0-2 see the marker (5 mm off the model's feature), 3-9 do not: with
// Carry::kModel those take x_f = x_f,model + (marker - x_f,model at frame 2), flagged
// `model`, and command; the robot moves, so the model's feature moves and the carried
// one with it.
TEST(ClosedLoop, CarriesTheFeatureOnTheModelWhileTheMarkerIsHidden) {
  TinyModel m;
  std::vector<Eigen::Vector3d> model_x;
  ModelFeatureAtFrameStarts(m, model_x);
  ScriptedBackend backend;
  backend.script.assign(3, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Hidden(m);
  LoopConfig cfg = Config(ControllerKind::kPid, 10 * kFrameDt);
  cfg.feature_model.min_nodes = 3;
  cfg.feature_model.carry = LoopConfig::FeatureModel::Carry::kModel;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  ASSERT_EQ(r.frames.size(), 10u) << r.reason;
  const Eigen::Vector3d offset = (m.feature_at_rest + kOff) - model_x[2];
  for (int b = 0; b < 10; ++b) {
    const FrameRecord& f = r.frames[b];
    EXPECT_TRUE(f.sensing_valid) << b;
    if (b < 3) {
      EXPECT_EQ(f.feature_source, FrameRecord::FeatureSource::kMarker) << b;
      EXPECT_TRUE(std::isnan(f.feature_residual)) << b;  // no node observed on these frames
      continue;
    }
    EXPECT_EQ(f.feature_source, FrameRecord::FeatureSource::kModel) << b;
    EXPECT_EQ(f.error, model_x[b] + offset - m.feature_at_rest) << b;
    EXPECT_EQ(f.sensing_note, "feature on the model: marker not found") << b;
    EXPECT_GE(f.feature_nodes, 3) << b;
    EXPECT_LT(f.feature_residual, 1e-3) << b;
    EXPECT_FALSE(backend.commands[b].isZero()) << b;
  }
  EXPECT_GT((model_x[9] - model_x[3]).norm(), 1e-5);  // the model's feature moved meanwhile
  // with the carry off the same frames are invalid and command nothing
  TinyModel off;
  ScriptedBackend backend_off;
  backend_off.script.assign(3, ScriptedFrame{Seen(off.feature_at_rest + kOff)});
  backend_off.fallback.obs = Hidden(off);
  cfg.feature_model.enabled = false;
  const LoopResult o = RunClosedLoop(cfg, off.setup, backend_off);
  ASSERT_EQ(o.frames.size(), 10u);
  for (int b = 3; b < 10; ++b) {
    EXPECT_FALSE(o.frames[b].sensing_valid) << b;
    EXPECT_EQ(o.frames[b].sensing_note, "marker not found") << b;
    EXPECT_TRUE(backend_off.commands[b].isZero()) << b;
  }
}

// Carry::kStatic (the default): the carried feature is the marker's at the last marker
// frame plus sum gamma^inf_f dx_m over the frames since, with PA (gamma = static) the
// gamma^inf_f the law holds on each frame (its record's gamma_f) and with the PID one
// gamma^inf_f solved at the carry's first frame (a fresh tight solve's within the loop's CG
// tolerance); the robot moves, and the carried feature with it.
TEST(ClosedLoop, CarriesTheFeatureByTheStaticResponseWhileTheMarkerIsHidden) {
  for (const ControllerKind law : {ControllerKind::kPa, ControllerKind::kPid}) {
    TinyModel m;
    MsmState at_carry;  // the coarse model at frame 3's start (the carry's first frame)
    int ended = 0;
    m.setup.on_frame_end = [&](const MsmState& state) {
      if (++ended == 3) at_carry = state;
    };
    const Eigen::Vector3d first = m.feature_at_rest + kOff;
    ScriptedBackend backend;
    backend.script.assign(3, ScriptedFrame{Seen(first)});
    backend.fallback.obs = Hidden(m);
    LoopConfig cfg = Config(law, 10 * kFrameDt);
    cfg.gamma_mode = LoopConfig::GammaMode::kStatic;
    cfg.feature_model.min_nodes = 3;
    cfg.feature_model.max_path = 0;  // no path limit (its own test below)
    ASSERT_EQ(cfg.feature_model.carry, LoopConfig::FeatureModel::Carry::kStatic);
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
    ASSERT_EQ(r.frames.size(), 10u) << r.reason;
    StaticGammaSolver fresh;  // no warm start: gamma^inf at the carry's first state, tightly
    ASSERT_TRUE(SolveStaticGammaCg(m.model, at_carry.x, fresh, 1e-12, 100000, 1));
    const Eigen::Matrix3d gamma_lu = m.setup.feature.Gamma(fresh.gamma);
    Eigen::Vector3d tool = Eigen::Vector3d::Zero(), predicted = first;
    for (int b = 3; b < 10; ++b) {
      const FrameRecord& f = r.frames[b];
      const FrameRecord& prev = r.frames[b - 1];
      tool += prev.tool_displacement;
      if (law == ControllerKind::kPa) predicted += prev.gamma_f * prev.tool_displacement;
      EXPECT_EQ(f.feature_source, FrameRecord::FeatureSource::kModel) << b;
      EXPECT_TRUE(f.sensing_valid) << b;
      EXPECT_FALSE(backend.commands[b].isZero()) << b;
      const Eigen::Vector3d carried = f.error + m.feature_at_rest;
      if (law == ControllerKind::kPa) {
        EXPECT_LT((carried - predicted).norm(), 1e-15) << b;
      } else {
        EXPECT_LT((carried - (first + gamma_lu * tool)).norm(), 1e-4 * (gamma_lu * tool).norm() + 1e-12) << b;
      }
    }
    EXPECT_GT(tool.norm(), 1e-4);  // the tool moved while the marker was hidden
    EXPECT_GT((r.frames[9].error - r.frames[3].error).norm(), 1e-5);
  }
}

// Beyond max_path of tool path since the last marker frame the carry is not trusted: that
// frame and the later ones are invalid (no command), the reason saying so; the frames
// before carry and command. The PID moves this tool ~0.11 mm a frame from a 5 mm error,
// so a 0.5 mm limit is passed within the run (at frame 7), after four carried frames.
TEST(ClosedLoop, TheCarryEndsBeyondItsToolPath) {
  TinyModel m;
  ScriptedBackend backend;
  backend.script.assign(3, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
  backend.fallback.obs = Hidden(m);
  LoopConfig cfg = Config(ControllerKind::kPid, 12 * kFrameDt);
  cfg.feature_model.min_nodes = 3;
  cfg.feature_model.max_path = 0.0005;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  ASSERT_EQ(r.frames.size(), 12u) << r.reason;
  double path = 0;
  int ended = -1;
  for (int b = 3; b < 12; ++b) {
    path += r.frames[b - 1].tool_displacement.norm();
    const bool within = path <= cfg.feature_model.max_path;
    EXPECT_EQ(r.frames[b].sensing_valid, within) << b << " path " << path;
    EXPECT_EQ(backend.commands[b].isZero(), !within) << b;
    if (!within && ended < 0) ended = b;
  }
  ASSERT_GT(ended, 3);  // the limit passed within the run, some frames carried first
  EXPECT_LT(ended, 11);  // and some frames after it held
  EXPECT_NE(r.frames[ended].sensing_note.find("since the marker was last seen (carried up to 0.5 mm)"), std::string::npos)
      << r.frames[ended].sensing_note;
}

// The model is not trusted when the surface near its feature is observed too far from it
// (RMS gap > max_residual, here set to 3 mm; the residual is measured whether f_c is
// applied or not, and recorded on marker frames too), when too few nodes near it are
// observed, or before any marker was seen: invalid frames, sensing_lost after
// max_invalid_time, the reason saying which.
TEST(ClosedLoop, SensingLostWhenTheModelIsOffTheObservedSurface) {
  {
    TinyModel m;
    ScriptedBackend backend;
    backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
    backend.fallback.obs = Hidden(m, Eigen::Vector3d(0, 0, 0.004));  // 4 mm off > 3 mm
    LoopConfig cfg = Config(ControllerKind::kPid);
    cfg.feature_model.min_nodes = 3;
    cfg.feature_model.max_residual = 0.003;
    // f_c would pull this light lattice onto its targets within a frame: without it the
    // model stays off them, as a model would whose correction cannot follow the object
    cfg.correction = false;
    cfg.max_invalid_time = 0.12;  // 4 invalid frames
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
    EXPECT_EQ(r.status, RunStatus::kSensingLost);
    EXPECT_NE(r.reason.find("marker not found; the model is off the observed surface near its feature (RMS gap "),
              std::string::npos) << r.reason;
    ASSERT_EQ(r.frames.size(), 6u);
    for (int b = 2; b < 6; ++b) {
      EXPECT_FALSE(r.frames[b].sensing_valid) << b;
      EXPECT_EQ(r.frames[b].feature_source, FrameRecord::FeatureSource::kModel) << b;
      EXPECT_GT(r.frames[b].feature_residual, 0.003) << b;
      EXPECT_TRUE(backend.commands[b].isZero()) << b;
    }
    // 2 mm off is within the bound: carried; the marker frames before, observed as far
    // off, record the same residual
    TinyModel near;
    ScriptedBackend ok;
    Observation seen = Hidden(near, Eigen::Vector3d(0, 0, 0.002));
    seen.feature_seen = true;
    seen.feature = near.feature_at_rest + kOff;
    seen.invalid_reason.clear();
    ok.script.assign(2, ScriptedFrame{seen});
    ok.fallback.obs = Hidden(near, Eigen::Vector3d(0, 0, 0.002));
    LoopConfig short_run = cfg;
    short_run.duration = 6 * kFrameDt;
    const LoopResult carried = RunClosedLoop(short_run, near.setup, ok);
    ASSERT_EQ(carried.frames.size(), 6u) << carried.reason;
    for (int b = 0; b < 6; ++b) {
      EXPECT_TRUE(carried.frames[b].sensing_valid) << b;
      EXPECT_EQ(carried.frames[b].feature_source,
                b < 2 ? FrameRecord::FeatureSource::kMarker : FrameRecord::FeatureSource::kModel) << b;
      EXPECT_GE(carried.frames[b].feature_nodes, 3) << b;
      EXPECT_NEAR(carried.frames[b].feature_residual, 0.002, 5e-4) << b;
    }
  }
  {
    TinyModel m;
    ScriptedBackend backend;
    backend.script.assign(2, ScriptedFrame{Seen(m.feature_at_rest + kOff)});
    backend.fallback.obs = Hidden(m);
    // only two far corners of the top face observed, none within 15 mm of the feature
    Observation& obs = backend.fallback.obs;
    obs.observed_nodes = {m.top_nodes.front(), m.top_nodes.back()};
    obs.targets = Eigen::Matrix3Xd(3, 2);
    obs.targets << m.setup.state.x.col(obs.observed_nodes[0]), m.setup.state.x.col(obs.observed_nodes[1]);
    LoopConfig cfg = Config(ControllerKind::kPid);
    cfg.feature_model.min_nodes = 3;
    cfg.max_invalid_time = 0.12;
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
    EXPECT_EQ(r.status, RunStatus::kSensingLost);
    EXPECT_NE(r.reason.find("the model is not observed near its feature"), std::string::npos) << r.reason;
  }
  {
    TinyModel m;
    ScriptedBackend backend;
    backend.fallback.obs = Hidden(m);
    LoopConfig cfg = Config(ControllerKind::kPid);
    cfg.feature_model.min_nodes = 3;
    cfg.max_invalid_time = 0.12;
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
    EXPECT_EQ(r.status, RunStatus::kSensingLost);
    EXPECT_NE(r.reason.find("no marker seen yet"), std::string::npos) << r.reason;
  }
}

// The marker seen again ~1 mm from the carried feature: the loop's feature is the
// marker's + an offset that starts at the disagreement shortened by handback_step and
// shrinks by handback_step a frame, so the loop's feature steps by handback_step from the
// carried one at the hand-back, and it is the marker's once the offset is gone.
TEST(ClosedLoop, HandsBackToTheMarkerWithoutAJump) {
  TinyModel m;
  std::vector<Eigen::Vector3d> model_x;
  ModelFeatureAtFrameStarts(m, model_x);
  const Eigen::Vector3d first = m.feature_at_rest + kOff;
  const Eigen::Vector3d marker = first + Eigen::Vector3d(0, 0.001, 0);  // seen again from frame 5
  ScriptedBackend backend;
  backend.script.assign(2, ScriptedFrame{Seen(first)});
  for (int b = 2; b < 5; ++b) backend.script.push_back(ScriptedFrame{Hidden(m)});
  backend.fallback.obs = Seen(marker);
  LoopConfig cfg = Config(ControllerKind::kPid, 30 * kFrameDt);
  cfg.feature_model.min_nodes = 3;
  cfg.feature_model.handback_step = 1e-4;
  cfg.feature_model.carry = LoopConfig::FeatureModel::Carry::kModel;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  ASSERT_EQ(r.frames.size(), 30u) << r.reason;
  const Eigen::Vector3d offset = first - model_x[1];
  auto feature = [&](int b) { return Eigen::Vector3d(r.frames[b].error + m.feature_at_rest); };
  EXPECT_EQ(r.frames[4].feature_source, FrameRecord::FeatureSource::kModel);
  EXPECT_EQ(r.frames[5].feature_source, FrameRecord::FeatureSource::kMarker);
  const Eigen::Vector3d carried_5 = model_x[5] + offset;
  const double d = (carried_5 - marker).norm();
  ASSERT_GT(d, 0.0008);
  EXPECT_NEAR((feature(5) - carried_5).norm(), 1e-4, 1e-12);  // one step from the carried one
  EXPECT_NEAR(r.frames[5].handback_offset, d - 1e-4, 1e-12);
  int gone = -1;
  for (int b = 6; b < 30; ++b) {
    const double expected = std::max(0.0, d - (b - 4) * 1e-4);
    EXPECT_NEAR(r.frames[b].handback_offset, expected, 1e-12) << b;
    EXPECT_NEAR((feature(b) - marker).norm(), expected, 1e-12) << b;
    EXPECT_LE((feature(b) - feature(b - 1)).norm(), 1e-4 + 1e-12) << b;  // the marker is still
    if (expected == 0 && gone < 0) gone = b;
  }
  ASSERT_GT(gone, 0);
  EXPECT_EQ(r.frames[gone].error, marker - m.feature_at_rest);  // the marker's own, exactly
}

TEST(ClosedLoop, KilledWhenTheCallbackStopsItEvenOnAStoppingFrame) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  int calls = 0;
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPid), m.setup, backend, {},
                                     [&](const FrameRecord&) { return ++calls < 3; });
  EXPECT_EQ(r.status, RunStatus::kKilled);
  EXPECT_EQ(r.reason, "interrupted");
  EXPECT_EQ(r.frames.size(), 3u);
  // the callback sees every frame, a stopping one too, and its stop comes first
  ScriptedBackend diverging;
  diverging.fallback.obs = Seen(m.feature_at_rest + Eigen::Vector3d(0.2, 0, 0));
  calls = 0;
  const LoopResult d = RunClosedLoop(Config(ControllerKind::kPid), m.setup, diverging, {},
                                     [&](const FrameRecord&) { return ++calls > 1; });
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(d.status, RunStatus::kKilled);
}

TEST(StopRule, OrderOfTheRules) {
  LoopConfig cfg;
  FrameFacts f;
  EXPECT_FALSE(StopRule(f, cfg));
  f.at_frame_end = true;
  f.streak = 10;  // converged, unless anything above it holds
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kConverged);
  f.error = Eigen::Vector3d(1, 0, 0);
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kDiverged);
  f.force_n = 1e3;
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kForceLimit);
  f.error.x() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(StopRule(f, cfg)->reason.rfind("non-finite", 0), 0u);
  f.backend_fault = "backend";
  EXPECT_EQ(StopRule(f, cfg)->reason, "backend");
  f.model_fault.kind = FaultKind::kDivergence;
  EXPECT_EQ(StopRule(f, cfg)->reason.rfind("coarse model: ", 0), 0u);
  f.prediction_fault.kind = FaultKind::kNonFinite;
  EXPECT_EQ(StopRule(f, cfg)->reason.rfind("coarse model prediction: ", 0), 0u);
  f.sensing_valid = false;
  f.invalid_time = 2;
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kSensingLost);
  f.interrupted = true;
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kKilled);
  // mid-frame (before the frame's end) only the rules known by then are asked
  FrameFacts mid;
  mid.error = Eigen::Vector3d(1, 0, 0);
  mid.force_n = 1e3;
  mid.backend_fault = "backend";
  EXPECT_FALSE(StopRule(mid, cfg));
  mid.prediction_fault.kind = FaultKind::kNonFinite;
  EXPECT_EQ(StopRule(mid, cfg)->status, RunStatus::kUnstable);
}

// ---- rule 10: stalled ----------------------------------------------------------------

const Eigen::Vector3d kFar(0.02, 0, 0);  // [m] 20 mm: outside near_band x band

// The tool rests on its floor and does not move whatever the command: no progress for
// stall.time, then stalled with both causes named.
TEST(ClosedLoop, StalledWhenTheToolIsHeldAtTheFloor) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kFar);
  backend.fallback.obs.tool_at_floor = true;
  backend.fallback.ideal_robot = false;  // moved = 0
  LoopConfig cfg = Config(ControllerKind::kPid, 2.0);
  cfg.stall.time = 0.5;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  ASSERT_EQ(r.status, RunStatus::kStalled) << r.reason;
  EXPECT_EQ(r.frames.size(), 16u);  // frame 0 is the reference, frame 15 starts 0.5 s later
  EXPECT_NE(r.reason.find("no progress for 0.5 s: |e| stayed above 18.00 mm (90 % of 20.00 mm at t = 0.00 s)"),
            std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find("the tool rested on its workspace floor in 100 % of the frames"), std::string::npos)
      << r.reason;
  EXPECT_NE(r.reason.find("the tool was held at a limit (made < 50 % of the commanded motion) in 100 %"),
            std::string::npos) << r.reason;
  EXPECT_EQ(r.reason.find("weak direction in"), std::string::npos) << "PID records no gamma_f: " << r.reason;
  EXPECT_EQ(std::string(RunStatusName(r.status)), "stalled");
  EXPECT_NEAR(r.longest_no_progress, 0.5, 1e-12);  // what the rule stopped at
  // 0 turns the rule off: the same run goes to the time limit
  cfg.stall.time = 0;
  EXPECT_EQ(RunClosedLoop(cfg, m.setup, backend).status, RunStatus::kTimeout);
}

// A command saturated along gamma_f's weak direction: counted, with sigma_min/sigma_max.
TEST(StallWatch, CountsACommandSaturatedAlongTheWeakDirection) {
  LoopConfig cfg;
  cfg.stall.time = 1.0;
  StallWatch w;
  FrameRecord rec;
  rec.error = kFar;
  rec.gamma_f = Eigen::Vector3d(0.5, 0.4, 0.002).asDiagonal();  // weak along z
  UpdateStallWatch(cfg, rec, w);  // the reference frame
  EXPECT_EQ(w.frames, 0);
  for (int b = 1; b <= 30; ++b) {
    rec.t = b * kFrameDt;
    const bool along_z = b % 3 != 0;  // 20 of 30 frames along z, 10 along x
    rec.velocity = along_z ? Eigen::Vector3d(0, 0.003, -cfg.pa.v_max) : Eigen::Vector3d(cfg.pa.v_max, 0, 0);
    rec.tool_displacement = rec.velocity * kFrameDt;  // the tool follows: not blocked
    UpdateStallWatch(cfg, rec, w);
  }
  EXPECT_EQ(w.frames, 30);
  EXPECT_EQ(w.weak_saturated, 20);
  EXPECT_EQ(w.at_floor, 0);
  EXPECT_EQ(w.blocked, 0);
  EXPECT_NEAR(w.time, 1.0, 1e-12);
  FrameFacts f;
  f.at_frame_end = true;
  f.error = kFar;
  f.stall = w;
  const auto stop = StopRule(f, cfg);
  ASSERT_TRUE(stop);
  EXPECT_EQ(stop->status, RunStatus::kStalled);
  EXPECT_NE(stop->reason.find("the command was saturated along gamma_f's weak direction in 66 % of the frames "
                              "(sigma_min/sigma_max = 0.002/0.5 = 0.004)"),
            std::string::npos) << stop->reason;
  EXPECT_EQ(stop->reason.find("floor"), std::string::npos) << stop->reason;
  // below saturation, or a well-conditioned gamma_f: not counted
  StallWatch v = w;
  rec.velocity = Eigen::Vector3d(0, 0, -0.9 * cfg.pa.v_max);
  UpdateStallWatch(cfg, rec, v);
  EXPECT_EQ(v.weak_saturated, w.weak_saturated);
  rec.velocity.z() = -cfg.pa.v_max;
  rec.gamma_f = Eigen::Vector3d(0.5, 0.4, 0.2).asDiagonal();
  UpdateStallWatch(cfg, rec, v);
  EXPECT_EQ(v.weak_saturated, w.weak_saturated);
  EXPECT_EQ(v.frames, w.frames + 2);
}

// Progress resets the watch: a 10 % decrease, an error near the band, a valid frame
// after invalid ones; invalid frames let time pass but are not counted.
TEST(StallWatch, ProgressResetsIt) {
  LoopConfig cfg;
  StallWatch w;
  FrameRecord rec;
  rec.error = kFar;
  UpdateStallWatch(cfg, rec, w);
  rec.t = 1.0;
  rec.error = 0.91 * kFar;  // 9 %: no progress
  UpdateStallWatch(cfg, rec, w);
  EXPECT_EQ(w.since_t, 0.0);
  EXPECT_EQ(w.time, 1.0);
  rec.t = 2.0;
  rec.sensing_valid = false;
  rec.error = 0.5 * kFar;  // an invalid frame's error does not count as progress
  UpdateStallWatch(cfg, rec, w);
  EXPECT_EQ(w.time, 2.0);
  EXPECT_EQ(w.frames, 1);
  rec.t = 3.0;
  rec.sensing_valid = true;
  rec.error = 0.9 * kFar;  // 10 %: progress
  UpdateStallWatch(cfg, rec, w);
  EXPECT_EQ(w.since_t, 3.0);
  EXPECT_EQ(w.time, 0.0);
  EXPECT_EQ(w.frames, 0);
  EXPECT_NEAR(w.error_ref, 0.018, 1e-15);
  // near the band (|e| < near_band x band = 2 mm) every frame is progress: never stalled
  for (int b = 4; b < 100; ++b) {
    rec.t = b;
    rec.error = Eigen::Vector3d(0.0019, 0, 0);
    UpdateStallWatch(cfg, rec, w);
    EXPECT_EQ(w.time, 0.0);
  }
}

// The longest stretch without progress, the watch replayed: 1.5 s (t = 0 to 1.5), reset by
// the 10 % decrease at t = 2, then 0.7 s; an invalid frame lets time pass.
TEST(StallWatch, LongestNoProgressIsTheWatchsLargestTime) {
  LoopConfig cfg;
  std::vector<FrameRecord> frames;
  auto add = [&](double t, double scale, bool valid = true) {
    FrameRecord rec;
    rec.t = t;
    rec.error = scale * kFar;
    rec.sensing_valid = valid;
    frames.push_back(rec);
  };
  add(0.0, 1.0);
  add(0.5, 0.95);
  add(1.0, 0.95, false);
  add(1.5, 0.92);
  add(2.0, 0.8);  // 20 % below the reference: progress
  add(2.5, 0.79);
  add(2.7, 0.78);
  EXPECT_DOUBLE_EQ(LongestNoProgress(cfg, frames), 1.5);
  frames.resize(4);
  EXPECT_DOUBLE_EQ(LongestNoProgress(cfg, frames), 1.5);
  frames.resize(1);
  EXPECT_DOUBLE_EQ(LongestNoProgress(cfg, frames), 0.0);
  EXPECT_DOUBLE_EQ(LongestNoProgress(cfg, {}), 0.0);
}

// Rule 10 comes last: any other stop, convergence included, wins over it.
// Several points and tools (docs/multipoint.md#wiring): each tool's own force limit, the
// worst point's |e_p| for divergence, the band's distance as FrameRecord::distance says.
TEST(StopRule, SeveralToolsAndPointsEachAgainstTheirOwnLimit) {
  LoopConfig cfg;
  cfg.more_force_limits = {5.0, 8.0};
  FrameFacts f;
  f.at_frame_end = true;
  f.force_n = 1;                  // tool 1 within its 40 N
  f.more_force_n = {4.0, 9.0};    // tool 3 above its 8 N
  auto stop = StopRule(f, cfg);
  ASSERT_TRUE(stop);
  EXPECT_EQ(stop->status, RunStatus::kForceLimit);
  EXPECT_NE(stop->reason.find("on tool 3 > limit 8"), std::string::npos) << stop->reason;
  f.more_force_n = {4.0, 7.0};
  EXPECT_FALSE(StopRule(f, cfg));
  // point 1 near, another point beyond /loop/divergence_mm: diverged on the worst one
  f.error = Eigen::Vector3d(0.001, 0, 0);
  f.worst_error = 0.2;
  stop = StopRule(f, cfg);
  ASSERT_TRUE(stop);
  EXPECT_EQ(stop->status, RunStatus::kDiverged);
  EXPECT_EQ(stop->reason.rfind("max_p |e_p| = 200", 0), 0u) << stop->reason;
  // the distance: |e| with one point, the record's with several
  FrameRecord rec;
  rec.error = Eigen::Vector3d(3, 4, 0);
  EXPECT_EQ(Distance(rec), 5.0);
  rec.distance = 0.25;
  EXPECT_EQ(Distance(rec), 0.25);
}

TEST(StopRule, StalledComesLast) {
  LoopConfig cfg;
  FrameFacts f;
  f.stall.time = cfg.stall.time;
  f.stall.error_ref = 0.02;
  EXPECT_FALSE(StopRule(f, cfg)) << "asked before the frame's end";
  f.at_frame_end = true;
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kStalled);
  EXPECT_NE(StopRule(f, cfg)->reason.find("no cause identified"), std::string::npos);
  f.streak = 10;
  EXPECT_EQ(StopRule(f, cfg)->status, RunStatus::kConverged);
  f.stall.time = cfg.stall.time - 0.01;
  f.streak = 0;
  EXPECT_FALSE(StopRule(f, cfg));
}

// ---- what the loop does within a frame ----------------------------------------------

TEST(ClosedLoop, InvalidFramesSendNoCommand) {
  TinyModel m;
  ScriptedBackend backend;
  for (int b = 0; b < 12; ++b)
    backend.script.push_back(ScriptedFrame{b % 3 == 1 ? Unseen("stale") : Seen(m.feature_at_rest + kOff)});
  for (auto controller : {ControllerKind::kPa, ControllerKind::kPid, ControllerKind::kJacobian}) {
    ScriptedBackend run = backend;
    const LoopResult r = RunClosedLoop(Config(controller, 12 * kFrameDt), m.setup, run);
    ASSERT_EQ(r.frames.size(), 12u) << ControllerName(controller);
    for (int b = 0; b < 12; ++b) {
      const bool valid = b % 3 != 1;
      EXPECT_EQ(run.commands[b].isZero(), !valid) << ControllerName(controller) << " frame " << b;
      EXPECT_EQ(r.frames[b].velocity, run.commands[b]);
      EXPECT_EQ(r.frames[b].sensing_valid, valid);
      if (valid) {
        EXPECT_LT((r.frames[b].error - kOff).norm(), 1e-15);
      } else {
        EXPECT_EQ(r.frames[b].error, r.frames[b - 1].error);  // an invalid frame keeps the last error
      }
    }
  }
}

// A task from what is seen (the rig's): the first valid observation sets the desired
// point x_f^des = x_f - e(0), so that frame's error is e(0) itself; the frames before it
// have no error and send nothing; later ones are measured from that same point. A
// mirrored rule (x_f + e(0)) gives -e(0) at the first valid frame.
TEST(ClosedLoop, TheFirstValidObservationSetsTheDesiredPoint) {
  TinyModel m;
  const Eigen::Vector3d e0(0.003, -0.002, 0.001);
  m.setup.target = DesiredFromFirstObservation{e0};
  const Eigen::Vector3d first = m.feature_at_rest + Eigen::Vector3d(0.0004, 0.0002, -0.0001);
  const Eigen::Vector3d later = first + Eigen::Vector3d(-0.0005, 0.0001, 0.0003);
  ScriptedBackend backend;
  backend.script = {ScriptedFrame{Unseen("no marker")}, ScriptedFrame{Unseen("no marker")}, ScriptedFrame{Seen(first)},
                    ScriptedFrame{Seen(later)}};
  backend.fallback = ScriptedFrame{Seen(later)};
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPa, 5 * kFrameDt), m.setup, backend);
  ASSERT_EQ(r.frames.size(), 5u);
  EXPECT_EQ(r.desired, first - e0);
  for (int b = 0; b < 2; ++b) {
    EXPECT_TRUE(r.frames[b].error.isZero()) << "frame " << b << ": " << r.frames[b].error.transpose();
    EXPECT_TRUE(backend.commands[b].isZero()) << "frame " << b;
  }
  EXPECT_LT((r.frames[2].error - e0).norm(), 1e-15) << r.frames[2].error.transpose();
  EXPECT_LT((r.frames[3].error - (later - (first - e0))).norm(), 1e-15) << r.frames[3].error.transpose();
  EXPECT_FALSE(backend.commands[2].isZero());
}

// A fixed desired point is the target whatever is seen first: the first valid frame's
// error is measured from it (a rule that took the first observation for a fixed target
// would give e = 0 there), and the result reports it; the true error (simulation) is
// measured from it from frame 0. With a target from the first observation, the frames
// before that one have no desired point: their true error is NaN.
TEST(ClosedLoop, AFixedDesiredPointIgnoresTheFirstObservation) {
  TinyModel m;
  const Eigen::Vector3d desired = m.feature_at_rest + Eigen::Vector3d(-0.002, 0.001, 0.0005);
  const Eigen::Vector3d first = m.feature_at_rest + Eigen::Vector3d(0.0004, 0.0002, -0.0001);
  const Eigen::Vector3d truth = first + Eigen::Vector3d(0.0001, 0, 0);
  Observation hidden = Unseen("no marker"), seen = Seen(first);
  hidden.truth_feature = seen.truth_feature = truth;
  ScriptedBackend backend;
  backend.script = {ScriptedFrame{hidden}, ScriptedFrame{seen}};
  backend.fallback = ScriptedFrame{seen};
  m.setup.target = FixedDesired{desired};
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPa, 3 * kFrameDt), m.setup, backend);
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_EQ(r.desired, desired);
  EXPECT_EQ(r.frames[1].error, first - desired);
  EXPECT_EQ(r.frames[0].true_error, truth - desired);

  const Eigen::Vector3d e0(0.003, -0.002, 0.001);
  m.setup.target = DesiredFromFirstObservation{e0};
  ScriptedBackend seeing;
  seeing.script = backend.script;
  seeing.fallback = backend.fallback;
  const LoopResult s = RunClosedLoop(Config(ControllerKind::kPa, 3 * kFrameDt), m.setup, seeing);
  ASSERT_EQ(s.frames.size(), 3u);
  EXPECT_TRUE(s.frames[0].true_error.array().isNaN().all()) << s.frames[0].true_error.transpose();
  EXPECT_EQ(s.frames[1].true_error, truth - (first - e0));
}

// Per frame: sense, then correct (the correspond hook, on the model before this frame's
// advance), then propagate (its drift uses this frame's correction), then act, then
// advance. The profile has one key per stage timed, with the backend's merged in.
TEST(ClosedLoop, OrderOfSenseCorrectPropagateActAdvance) {
  TinyModel m;
  std::vector<std::string> log;
  std::vector<Eigen::Matrix3Xd> hook_x;
  ScriptedBackend backend;
  backend.log = &log;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  backend.fallback.obs.cloud = Eigen::Matrix3Xd::Zero(3, 1);  // the hook makes the targets
  const int node = m.top_node;
  const Eigen::Vector3d target = m.setup.state.x.col(node) + Eigen::Vector3d(0, 0, 0.002);
  m.setup.correspond = [&](const Eigen::Matrix3Xd& x, Observation& obs, int, std::string*) {
    log.push_back("correct");
    hook_x.push_back(x);
    obs.observed_nodes = {node};
    obs.targets = target;
    return true;
  };
  double now = 0;
  const Clock clock = [&] { return now += 1e-3; };
  const LoopResult r = RunClosedLoop(Config(ControllerKind::kPa, 3 * kFrameDt), m.setup, backend, clock);
  ASSERT_EQ(r.frames.size(), 3u);
  const std::vector<std::string> frame = {"sense", "correct", "act"};
  std::vector<std::string> expected;
  for (int b = 0; b < 3; ++b) expected.insert(expected.end(), frame.begin(), frame.end());
  EXPECT_EQ(log, expected);
  // correct sees the model before the frame's advance: the rest state, then moved states
  EXPECT_EQ(hook_x[0], m.setup.state.x);
  EXPECT_NE(hook_x[1], hook_x[0]);
  EXPECT_NE(r.final_coarse_x, hook_x[2]);
  // the prediction of frame 0 (from rest) drifts only through this frame's f_c
  EXPECT_GT(r.frames[0].ind_r_f.norm(), 0);
  EXPECT_EQ(r.frames[0].observed_nodes, 1);
  EXPECT_NEAR(r.frames[0].model_drift, 0.002, 1e-15);
  std::set<std::string> keys;
  for (const auto& [name, ms] : r.profile_ms) keys.insert(name);
  EXPECT_EQ(keys, (std::set<std::string>{"sense", "correction", "propagation", "control", "act", "model", "truth"}));
  EXPECT_DOUBLE_EQ(r.profile_ms.back().second, 2.0);  // "truth": the backend's, mean per frame
  for (const auto& [name, ms] : r.profile_ms) {
    if (name == "truth") continue;
    EXPECT_NEAR(ms, 1.0, 1e-9) << name;  // one clock tick each
  }
}

// A command delay of one frame: frame b's command is executed over frame b + 1 (frame 0
// executes zero); each record keeps the command it computed and the one executed over it.
// One thread: sense, the controller's stages, then act, frame after frame.
TEST(ClosedLoop, CommandDelayExecutesTheLastFramesCommand) {
  TinyModel m;
  std::vector<std::string> log;
  ScriptedBackend backend;
  backend.log = &log;
  for (int b = 0; b < 8; ++b)
    backend.script.push_back(ScriptedFrame{b == 4 ? Unseen("stale") : Seen(m.feature_at_rest + (1 + 0.1 * b) * kOff)});
  m.setup.correspond = [&](const Eigen::Matrix3Xd&, Observation&, int, std::string*) { return true; };
  for (auto controller : {ControllerKind::kPa, ControllerKind::kPid, ControllerKind::kJacobian}) {
    SCOPED_TRACE(ControllerName(controller));
    ScriptedBackend run = backend;
    log.clear();
    LoopConfig cfg = Config(controller, 8 * kFrameDt);
    cfg.command_delay_frames = 1;
    const LoopResult r = RunClosedLoop(cfg, m.setup, run);
    ASSERT_EQ(r.frames.size(), 8u);
    ASSERT_EQ(run.commands.size(), 8u);
    EXPECT_TRUE(run.commands[0].isZero());
    for (int b = 0; b < 8; ++b) {
      if (b > 0) {
        EXPECT_EQ(run.commands[b], r.frames[b - 1].velocity) << "frame " << b;
      }
      EXPECT_EQ(r.frames[b].executed_velocity, run.commands[b]) << "frame " << b;
      EXPECT_EQ(r.frames[b].tool_displacement, run.commands[b] * kFrameDt) << "frame " << b;
      EXPECT_EQ(r.frames[b].velocity.isZero(), b == 4) << "frame " << b;  // the invalid frame commands zero
    }
    std::vector<std::string> expected;
    for (int b = 0; b < 8; ++b) expected.insert(expected.end(), {"sense", "act"});
    EXPECT_EQ(log, expected);
  }
  LoopConfig bad = Config(ControllerKind::kPid);
  bad.command_delay_frames = 2;
  ScriptedBackend run = backend;
  EXPECT_THROW(
      {
        try {
          RunClosedLoop(bad, m.setup, run);
        } catch (const std::invalid_argument& e) {
          EXPECT_STREQ(e.what(), "closed loop: command_delay_frames = 2 must be 0 or 1");
          throw;
        }
      },
      std::invalid_argument);
}

// With a command delay, two threads and a backend that runs beside the controller, the
// backend acts and then senses the next frame on the caller's thread while the
// controller's stages run on the loop's second thread: the same frames as one thread,
// one sense more (the frame after the last), every stage inside on one thread.
TEST(ClosedLoop, TheBackendBesideTheControllerGivesTheSameFrames) {
  for (auto controller : {ControllerKind::kPa, ControllerKind::kPid, ControllerKind::kStatic}) {
    SCOPED_TRACE(ControllerName(controller));
    TinyModel m;
    std::thread::id hook_thread;
    m.setup.correspond = [&](const Eigen::Matrix3Xd&, Observation&, int threads, std::string*) {
      hook_thread = std::this_thread::get_id();
      EXPECT_EQ(threads, 1);
      return true;
    };
    ScriptedBackend backend;
    for (int b = 0; b < 10; ++b) backend.script.push_back(ScriptedFrame{Seen(m.feature_at_rest + (1 - 0.05 * b) * kOff)});
    backend.script[6].obs.cloud = Eigen::Matrix3Xd::Zero(3, 1);  // the hook runs on frame 6
    LoopConfig cfg = Config(controller, 10 * kFrameDt);
    cfg.gamma_mode = LoopConfig::GammaMode::kStatic;
    cfg.command_delay_frames = 1;
    ScriptedBackend one = backend, two = backend;
    two.beside = true;
    const LoopResult r1 = RunClosedLoop(cfg, m.setup, one);
    cfg.threads = 2;
    const LoopResult r2 = RunClosedLoop(cfg, m.setup, two);
    EXPECT_EQ(two.threads, 1);  // the backend's own stages on one thread
    EXPECT_NE(hook_thread, std::this_thread::get_id());
    for (const std::thread::id& id : two.calling_threads) EXPECT_EQ(id, std::this_thread::get_id());
    ASSERT_EQ(r2.frames.size(), r1.frames.size());
    for (size_t b = 0; b < r1.frames.size(); ++b) {
      EXPECT_EQ(r2.frames[b].velocity, r1.frames[b].velocity) << "frame " << b;
      EXPECT_EQ(r2.frames[b].gamma_f, r1.frames[b].gamma_f) << "frame " << b;
      EXPECT_EQ(r2.frames[b].error, r1.frames[b].error) << "frame " << b;
    }
    EXPECT_EQ(r2.final_coarse_x, r1.final_coarse_x);
    EXPECT_EQ(two.commands, one.commands);
    EXPECT_EQ(two.thread_counts.size(), one.thread_counts.size() + 1);
  }
}

TEST(ClosedLoop, StageNamesAreTheProfileKeys) {
  const std::vector<std::string> names = {"sense", "correction", "propagation", "static_gamma",
                                          "control", "act", "model"};
  for (int i = 0; i < kNumLoopStages; ++i) EXPECT_EQ(LoopStageName(static_cast<LoopStage>(i)), names[i]);
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  LoopConfig cfg = Config(ControllerKind::kPa, 2 * kFrameDt);
  cfg.gamma_mode = LoopConfig::GammaMode::kStatic;
  double now = 0;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend, [&] { return now += 1e-3; });
  std::vector<std::string> keys;
  for (const auto& [name, ms] : r.profile_ms) keys.push_back(name);
  EXPECT_EQ(keys, (std::vector<std::string>{"act", "control", "correction", "model", "propagation", "sense",
                                            "static_gamma", "truth"}));  // by name
  EXPECT_EQ(r.frames[0].static_gamma_ok, 1);
  EXPECT_EQ(r.frames[0].gamma_rank, 3);
}

// ---- the static law (6): its wait / move state machine ------------------------------

TEST(StaticLaw, WaitsForStillFramesMovesOnceThenWaitsAgain) {
  StaticLawGains gains;
  PaGains pa;
  pa.v_max = 0.03;  // [m/s] 1 mm per frame
  StaticLawState s;
  int solves = 0;
  const auto gamma_inf = [&] {
    ++solves;
    return Eigen::Matrix3d(0.5 * Eigen::Matrix3d::Identity());
  };
  const Eigen::Vector3d x_f(0.1, 0.2, 0.3), e(0.0025, 0, 0);  // the move: -e / 0.5 = -5 mm
  const auto step = [&](bool first) {
    const Eigen::Vector3d v = StaticLawVelocity(gains, pa, 1e-3, s, x_f, e, kFrameDt, first, gamma_inf);
    StaticLawMoved(s, v * kFrameDt);  // an ideal robot
    return v;
  };
  EXPECT_TRUE(step(true).isZero());  // still frames 1 and 2 of 3
  EXPECT_TRUE(step(false).isZero());
  EXPECT_EQ(solves, 0);
  double moved = 0;
  for (int b = 0; b < 5; ++b) {  // 5 frames of 1 mm
    const Eigen::Vector3d v = step(false);
    EXPECT_NEAR(v.norm(), 0.03, 1e-12) << b;
    EXPECT_LT(v.x(), 0);
    moved += v.norm() * kFrameDt;
  }
  EXPECT_EQ(solves, 1);  // gamma^inf asked once per equilibrium
  EXPECT_NEAR(moved, 0.005, 1e-12);
  EXPECT_LT(step(false).norm(), 1e-9);  // arrived: back to waiting
  EXPECT_TRUE(s.waiting);
  EXPECT_EQ(s.still_frames, 0);
  EXPECT_TRUE(step(false).isZero());
  EXPECT_TRUE(step(false).isZero());
  EXPECT_GT(step(false).norm(), 0);  // the third still frame: the next move
  EXPECT_EQ(solves, 2);
}

TEST(StaticLaw, AMovingFeatureOrAnErrorInsideTheBandHoldsStill) {
  StaticLawGains gains;
  PaGains pa;
  StaticLawState s;
  int solves = 0;
  const auto gamma_inf = [&] {
    ++solves;
    return Eigen::Matrix3d(Eigen::Matrix3d::Identity());
  };
  const Eigen::Vector3d e(0.005, 0, 0);
  Eigen::Vector3d x_f(0, 0, 0);
  for (int b = 0; b < 20; ++b) {  // 2e-4 m/s > settle_speed: never still beyond the first frame
    x_f.x() += 2e-4 * kFrameDt;
    EXPECT_TRUE(StaticLawVelocity(gains, pa, 1e-3, s, x_f, e, kFrameDt, b == 0, gamma_inf).isZero());
    EXPECT_LE(s.still_frames, 1);
  }
  for (int b = 0; b < 10; ++b)  // still, but |e| < band
    EXPECT_TRUE(StaticLawVelocity(gains, pa, 1e-3, s, x_f, Eigen::Vector3d(5e-4, 0, 0), kFrameDt, false,
                                  gamma_inf).isZero());
  EXPECT_EQ(solves, 0);
  EXPECT_EQ(s.still_frames, 10);
  // StaticLawMoved only counts while moving
  StaticLawMoved(s, Eigen::Vector3d(1, 1, 1));
  EXPECT_TRUE(s.remaining.isZero());
}

// Through the loop: the static controller asks the coarse model's gamma^inf on the third
// still frame and then moves against the error, the tool's real displacement counted.
TEST(ClosedLoop, StaticLawThroughTheLoop) {
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + Eigen::Vector3d(0.002, 0, 0));
  LoopConfig cfg = Config(ControllerKind::kStatic, 10 * kFrameDt);
  cfg.correction = false;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend);
  ASSERT_EQ(r.frames.size(), 10u);
  EXPECT_TRUE(backend.commands[0].isZero());
  EXPECT_TRUE(backend.commands[1].isZero());
  EXPECT_LT(backend.commands[2].x(), 0);  // against e_x > 0
  EXPECT_EQ(r.frames[2].static_gamma_ok, -1);  // the law's solve is not a PA gamma^inf frame
  EXPECT_EQ(r.profile_ms.size(), 1u);           // no clock: only the backend's stage
}

// ---- the gamma modes through the loop ------------------------------------------------

// GammaMode::kAccumulated: Predict runs PropagateFrame(kAccumulated) and the accumulated
// gamma is carried across the frame's AdvanceFrame on the same PropagationState. The
// loop's records equal that sequence run by hand, bit for bit, and differ from kFrame's.
TEST(ClosedLoop, AccumulatedGammaIsThePropagationCarriedAcrossTheAdvance) {
  constexpr int kFrames = 5;
  auto run = [](LoopConfig::GammaMode mode, TinyModel& m, ScriptedBackend& backend) {
    backend.fallback.obs = Seen(m.feature_at_rest + kOff);
    LoopConfig cfg = Config(ControllerKind::kPa, kFrames * kFrameDt);
    cfg.gamma_mode = mode;
    cfg.correction = false;
    double now = 0;
    return RunClosedLoop(cfg, m.setup, backend, [&] { return now += 1e-3; });
  };
  TinyModel m, m_frame;
  const MsmState rest = m.setup.state;
  ScriptedBackend backend, backend_frame;
  const LoopResult acc = run(LoopConfig::GammaMode::kAccumulated, m, backend);
  const LoopResult one = run(LoopConfig::GammaMode::kFrame, m_frame, backend_frame);
  ASSERT_EQ(acc.frames.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(one.frames.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(backend.commands.size(), static_cast<size_t>(kFrames));
  // by hand: the loop's frame spec (no correction: f_c = 0), one state for both steps
  const Eigen::Matrix3Xd no_force = Eigen::Matrix3Xd::Zero(3, m.model.num_nodes);
  FrameSpec frame;
  frame.substeps = static_cast<int>(std::lround(kFrameDt / m.model.dt));
  frame.profile = LoopConfig().profile;
  frame.threads = LoopConfig().threads;
  frame.constraint_force = &no_force;
  MsmState state = rest;
  PropagationState prop(m.model);
  Eigen::Matrix3Xd delta(3, 1);
  for (int b = 0; b < kFrames; ++b) {
    SCOPED_TRACE(::testing::Message() << "frame " << b);
    const Propagation p = PropagateFrame(m.model, state, m.setup.feature, frame, PropagationMode::kAccumulated, prop);
    EXPECT_EQ(acc.frames[b].gamma_f, p.gamma_f);
    EXPECT_EQ(acc.frames[b].ind_r_f, p.ind_r_f);
    EXPECT_TRUE(prop.gamma_accumulated);
    delta.col(0) = Eigen::Vector3d(backend.commands[b] * kFrameDt);  // the ideal robot's move
    ASSERT_TRUE(AdvanceFrame(m.model, state, delta, frame, prop));
    if (b >= 1) {
      EXPECT_NE(acc.frames[b].gamma_f, one.frames[b].gamma_f) << "kAccumulated is not kFrame";
    }
  }
  EXPECT_EQ(acc.final_coarse_x, state.x);
  EXPECT_EQ(acc.frames[0].gamma_f, one.frames[0].gamma_f);  // both start from gamma = 0
}

// PA with gamma^inf_f re-solved every `every` frames, for `frames` frames.
LoopConfig StaticGammaConfig(int frames, int every) {
  LoopConfig cfg = Config(ControllerKind::kPa, frames * kFrameDt);
  cfg.gamma_mode = LoopConfig::GammaMode::kStatic;
  cfg.static_gamma_every = every;
  return cfg;
}

// GammaMode::kStatic with static_gamma_every = k: gamma^inf_f is solved on frames 0, k,
// 2k, ... and held in between (no solve recorded there).
TEST(ClosedLoop, StaticGammaIsSolvedEveryKFramesAndHeldBetween) {
  constexpr int kEvery = 3, kFrames = 7;
  TinyModel m;
  ScriptedBackend backend;
  backend.fallback.obs = Seen(m.feature_at_rest + kOff);
  LoopConfig cfg = StaticGammaConfig(kFrames, kEvery);
  cfg.static_gamma_cg.iterations_per_frame = 0;  // whole solves
  double now = 0;
  const LoopResult r = RunClosedLoop(cfg, m.setup, backend, [&] { return now += 1e-3; });
  ASSERT_EQ(r.frames.size(), static_cast<size_t>(kFrames));
  for (int b = 0; b < kFrames; ++b) {
    SCOPED_TRACE(::testing::Message() << "frame " << b);
    if (b % kEvery == 0) {
      EXPECT_GE(r.frames[b].static_gamma_ok, 1) << "solved";
      EXPECT_GT(r.frames[b].gamma_f.norm(), 0);
    } else {
      EXPECT_EQ(r.frames[b].static_gamma_ok, -1) << "held";
      EXPECT_EQ(r.frames[b].gamma_f, r.frames[b - b % kEvery].gamma_f) << "the last solve's gamma_f";
    }
  }
  EXPECT_NE(r.frames[kEvery].gamma_f, r.frames[0].gamma_f) << "re-solved at the moved state";
}

// Spread solves (iterations_per_frame > 0): frame 0's gamma^inf_f is solved before the
// loop; a solve begins on a multiple of static_gamma_every with none in flight, ends on a
// later frame fixed by its iterations (recorded there), and its gamma^inf_f is held until
// the next ends; 1 and 2 threads give the same frames.
TEST(ClosedLoop, SpreadStaticGammaEndsOnAFixedFrameWhateverTheThreads) {
  constexpr int kEvery = 2, kFrames = 30;
  std::vector<FrameRecord> runs[2];
  for (int threads : {1, 2}) {
    TinyModel m;
    ScriptedBackend backend;
    backend.fallback.obs = Seen(m.feature_at_rest + kOff);
    LoopConfig cfg = StaticGammaConfig(kFrames, kEvery);
    cfg.static_gamma_cg.iterations_per_frame = 3;
    cfg.static_gamma_cg.tolerance = 1e-10;
    cfg.threads = threads;
    double now = 0;
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend, [&] { return now += 1e-3; });
    ASSERT_EQ(r.frames.size(), static_cast<size_t>(kFrames));
    EXPECT_GE(r.frames[0].static_gamma_ok, 1) << "frame 0's, solved before the loop";
    int ended = 0;
    for (int b = 1; b < kFrames; ++b) {
      if (r.frames[b].static_gamma_ok >= 1) ++ended;
      else EXPECT_EQ(r.frames[b].gamma_f, r.frames[b - 1].gamma_f) << "held, frame " << b;
    }
    EXPECT_GE(ended, 1);
    EXPECT_LT(ended, (kFrames - 1) / kEvery) << "the solves took more than one frame";
    EXPECT_GT(r.controller_frame_ms.max, 0);
    EXPECT_GE(r.controller_frame_ms.max, r.controller_frame_ms.mean);
    runs[threads - 1] = r.frames;
  }
  for (int b = 0; b < kFrames; ++b) {
    EXPECT_EQ(runs[0][b].gamma_f, runs[1][b].gamma_f) << b;
    EXPECT_EQ(runs[0][b].static_gamma_ok, runs[1][b].static_gamma_ok) << b;
    EXPECT_EQ(runs[0][b].velocity, runs[1][b].velocity) << b;
  }
}

// threads = 2: the loop starts the coarse model's second threads (the advance's and the
// gamma^inf solver's) before its first frame, so no frame starts one.
TEST(ClosedLoop, NoThreadStartedInsideAFrame) {
  for (auto controller : {ControllerKind::kPa, ControllerKind::kStatic}) {
    SCOPED_TRACE(::testing::Message() << "controller " << int(controller));
    TinyModel m;
    ScriptedBackend backend;
    backend.fallback.obs = Seen(m.feature_at_rest + kOff);
    LoopConfig cfg = Config(controller, 4 * kFrameDt);
    cfg.gamma_mode = LoopConfig::GammaMode::kStatic;
    cfg.threads = 2;
    double now = 0;
    const LoopResult r = RunClosedLoop(cfg, m.setup, backend, [&] { return now += 1e-3; });
    ASSERT_EQ(backend.thread_counts.size(), 4u);
    for (int count : backend.thread_counts) EXPECT_EQ(count, backend.thread_counts[0]);
    EXPECT_EQ(r.frames.size(), 4u);
  }
}

}  // namespace
}  // namespace softservo

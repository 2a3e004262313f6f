#include "tools/probe_command.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include "core/control/controllers.h"
#include "sim/camera_world.h"
#include "sim/truth_probe.h"
#include "io/atomic_file.h"
#include "io/eigen_json.h"
#include "io/output_folder.h"
#include "tools/run_command.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;

nlohmann::json EigJson(const Eigen::Vector3cd& mu) {  // [[re, im], ...]
  nlohmann::json out = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) out.push_back({mu[i].real(), mu[i].imag()});
  return out;
}
nlohmann::json ComparisonJson(const sim::ResponseComparison& c) {
  return {{"sigma", io::JsonArray(c.sigma_gamma)},
          {"error_norm", c.error_norm},
          {"kappa", c.kappa},
          {"m", io::JsonRows(c.m)},
          {"eig_m", EigJson(c.eig_m)}};
}

// The state a listed frame starts from (t = b Delta t): the truth's and the coarse
// model's, as the frame's sensing and control step see them.
struct Snapshot {
  int frame = 0;
  MsmState truth;
  Eigen::Matrix3Xd coarse_x;
};

// What the probe computes at one frame, from its snapshot and the frame's record.
struct FrameProbe {
  nlohmann::json json;
  std::string line;  // the table's row
};

std::string EigText(const Eigen::Vector3cd& mu) {
  std::string s;
  for (int i = 0; i < 3; ++i) {
    char b[48];
    if (std::abs(mu[i].imag()) > 1e-9 * std::max(1.0, std::abs(mu[i])))
      std::snprintf(b, sizeof b, "%s%.3g%+.3gi", i ? " " : "", mu[i].real(), mu[i].imag());
    else
      std::snprintf(b, sizeof b, "%s%.3g", i ? " " : "", mu[i].real());
    s += b;
  }
  return s;
}

// Per control axis: the node of the largest settled second difference (TruthResponse::jump)
// and where it is: its height, its distance to the tool and to the feature.
nlohmann::json JumpJson(const SimulatedRun& exp, const Snapshot& snap, const sim::TruthResponse& truth) {
  nlohmann::json out = nlohmann::json::array();
  const Eigen::Vector3d tool = snap.truth.x.col(exp.truth.model->manipulated[0]);
  const Eigen::Vector3d feature = exp.truth.feature.Position(snap.truth.x);
  for (int j = 0; j < 3; ++j) {
    const Eigen::Vector3d at = truth.jump_position.col(j);
    out.push_back({{"node", truth.jump_node[j]},
                   {"size_mm", 1e3 * truth.jump[j]},
                   {"z_mm", 1e3 * at.z()},
                   {"to_tool_mm", 1e3 * (at - tool).norm()},
                   {"to_feature_mm", 1e3 * (at - feature).norm()}});
  }
  return out;
}

FrameProbe ProbeFrame(const Scenario& scenario, const SimulatedRun& exp, const Eigen::Matrix3d& R_cw,
                      const Snapshot& snap, const FrameRecord& rec, const sim::TruthResponseOptions& topt) {
  const double rank_tol = scenario.loop.pa.rank_tol;
  const sim::TruthResponse truth =
      sim::SettledTruthResponse(*exp.truth.model, snap.truth, exp.truth.feature, R_cw, topt);
  const sim::WholeStaticGamma whole =
      sim::SolveWholeStaticGamma(*exp.coarse.model, snap.coarse_x, exp.coarse.setup.feature, 1e-10, 20000, topt.threads);
  const sim::ResponseComparison inf =
      sim::CompareResponses(truth.jacobian, whole.gamma_f, PseudoInverse(whole.gamma_f, rank_tol));
  const Eigen::Matrix3d& g_loop = rec.gamma_f;
  const double s_loop = Eigen::JacobiSVD<Eigen::Matrix3d>(g_loop).singularValues()[0];
  const sim::ResponseComparison loop = sim::CompareResponses(truth.jacobian, g_loop, PseudoInverse(g_loop, rank_tol));
  // the inverse the law applied that frame (its damping recorded; PaCommand)
  const sim::ResponseComparison law = sim::CompareResponses(
      truth.jacobian, g_loop, DampedPseudoInverse(g_loop, rank_tol, s_loop > 0 ? rec.command_lambda / s_loop : 0.0));
  // ||J_fwd - J_bwd|| / ||J||: O(h) where the settled response is smooth; of order 1 where
  // the +-h copies settle to different equilibria or contact sets (a jump, not a slope)
  const double spread = Eigen::JacobiSVD<Eigen::Matrix3d>(truth.jacobian_forward - truth.jacobian_backward)
                            .singularValues()[0] /
                        std::max(inf.sigma_truth[0], 1e-300);
  FrameProbe p;
  p.json = {{"frame", snap.frame},
            {"t_s", rec.t},
            {"error_mm", io::JsonArray(rec.error, 1e3)},
            {"error_norm_mm", 1e3 * rec.error.norm()},
            {"true_error_mm", io::JsonArray(rec.true_error, 1e3)},
            {"force_n", rec.force_n},
            {"truth",
             {{"ok", truth.ok},
              {"why", truth.why},
              {"feature_mm", io::JsonArray(truth.feature, 1e3)},
              {"J", io::JsonRows(truth.jacobian)},
              {"J_forward", io::JsonRows(truth.jacobian_forward)},
              {"J_backward", io::JsonRows(truth.jacobian_backward)},
              {"sigma", io::JsonArray(inf.sigma_truth)},
              {"one_sided_spread", spread},
              {"drift_mm", io::JsonArray(truth.drift, 1e3)},
              {"drift_norm_mm", 1e3 * truth.drift.norm()},
              {"max_settle_s", truth.max_settle_s},
              {"second_difference", JumpJson(exp, snap, truth)}}},
            {"gamma_inf",
             {{"ok", whole.ok}, {"cg_iterations", whole.iterations}, {"cg_residual", whole.residual},
              {"gamma_f", io::JsonRows(whole.gamma_f)}, {"vs_truth", ComparisonJson(inf)}}},
            {"gamma_loop",
             {{"gamma_f", io::JsonRows(g_loop)},
              {"gamma_error", std::isfinite(rec.gamma_error) ? nlohmann::json(rec.gamma_error) : nlohmann::json()},
              {"vs_truth", ComparisonJson(loop)},
              {"law_lambda", rec.command_lambda},
              {"law_vs_truth", ComparisonJson(law)}}}};
  char line[512];
  std::snprintf(line, sizeof line, "%6d %7.2f %8.3f %9.2e %9.3g  %-30s %-30s %8.4f %7.3f%s", snap.frame, rec.t,
                1e3 * rec.error.norm(), inf.sigma_gamma[2] / inf.sigma_gamma[0], inf.kappa, EigText(inf.eig_m).c_str(),
                EigText(law.eig_m).c_str(), 1e3 * truth.drift.norm(), spread, truth.ok && whole.ok ? "" : "  (!)");
  p.line = line;
  return p;
}

// The rotation of the world into the control frame (the frame e is in): the camera's
// calibrated view under camera sensing, the identity otherwise (oracle: e = x_f - x_f^des
// in the world; /task/error_frame = camera-down only turns e(0), not the frame).
Eigen::Matrix3d ControlFromWorld(const SimulatedRun& exp) {
  if (const auto* cam = dynamic_cast<const sim::SimCamera*>(exp.world->camera())) return cam->world_to_control().linear();
  return Eigen::Matrix3d::Identity();
}

// The run with its probes: snapshots at the listed frames' starts (the coarse state from
// the loop's on_frame_end hook, the truth from the world), each probed once its frame's
// record is there; the loop is ended after the last listed frame.
struct ProbeRun {
  std::vector<nlohmann::json> probes;
  std::vector<int> reached;
  LoopResult result;
  bool stopped_by_probe = false;
};

ProbeRun RunWithProbes(const ProbeOptions& opt, const Scenario& scenario, SimulatedRun& exp,
                       const std::vector<int>& frames, const sim::TruthResponseOptions& topt) {
  const Eigen::Matrix3d R_cw = ControlFromWorld(exp);
  ProbeRun run;
  std::deque<Snapshot> pending;
  size_t next_snapshot = 0;  // into frames
  int ended = 0;             // frames ended so far
  auto snapshot_if_listed = [&](int b, const Eigen::Matrix3Xd& coarse_x) {
    if (next_snapshot < frames.size() && frames[next_snapshot] == b) {
      pending.push_back({b, exp.world->truth_state(), coarse_x});
      ++next_snapshot;
    }
  };
  snapshot_if_listed(0, exp.coarse.setup.state.x);
  exp.coarse.setup.on_frame_end = [&](const MsmState& coarse) { snapshot_if_listed(ended + 1, coarse.x); };
  auto on_frame = [&](const FrameRecord& rec) {
    const int b = ended++;
    if (pending.empty() || pending.front().frame != b) return true;
    if (!opt.quiet) std::cerr << "[" << scenario.name << "] probing frame " << b << " (t = " << rec.t << " s)\n";
    FrameProbe p = ProbeFrame(scenario, exp, R_cw, pending.front(), rec, topt);
    pending.pop_front();
    run.probes.push_back(std::move(p.json));
    run.reached.push_back(b);
    std::printf("%s\n", p.line.c_str());
    std::fflush(stdout);
    if (run.reached.size() == frames.size()) run.stopped_by_probe = true;
    return !run.stopped_by_probe;
  };
  std::printf("%6s %7s %8s %9s %9s  %-30s %-30s %8s %7s\n", "frame", "t_s", "|e|_mm", "s3/s1", "kappa",
              "eig(J_t gamma_inf^+)", "eig(J_t law_inverse)", "drift_mm", "spread");
  run.result = RunSimulatedLoop(scenario, exp, *exp.world, opt.quiet, on_frame);
  return run;
}

int Probe(const ProbeOptions& opt, Scenario& scenario, const std::vector<int>& frames, const fs::path& out,
          const nlohmann::json& resolved) {
  scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
  const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << "] " << line << "\n";
  };
  SimulatedRun exp = BuildSimulatedRun(scenario, cache, log);
  sim::TruthResponseOptions topt;
  topt.step_m = 1e-3 * opt.step_mm;
  topt.settle_speed = 1e-3 * opt.settle_speed_mm_per_s;
  topt.threads = std::min(2, scenario.loop.threads);
  ProbeRun run = RunWithProbes(opt, scenario, exp, frames, topt);
  std::vector<int> missed;
  for (int b : frames)
    if (std::find(run.reached.begin(), run.reached.end(), b) == run.reached.end()) missed.push_back(b);
  const std::string status = run.stopped_by_probe ? "probed" : RunStatusName(run.result.status);
  const nlohmann::json doc = {
      {"scenario", scenario.name},
      {"config", resolved},
      {"when", "each frame b: the state at its start (t = b frame_dt), as its sensing and control step see it; "
               "gamma_loop is the gamma_f its control step used"},
      {"control_frame", "J and gamma map a tool displacement to the feature's, both in the frame the error e is in"},
      {"step_mm", opt.step_mm},
      {"settle_speed_mm_per_s", opt.settle_speed_mm_per_s},
      {"gamma_inf_cg_tolerance", 1e-10},
      {"rank_tol", scenario.loop.pa.rank_tol},
      {"frames_requested", frames},
      {"frames_reached", run.reached},
      {"frames_not_reached", missed},
      {"run",
       {{"status", status},
        {"reason", run.stopped_by_probe ? "stopped after the last listed frame" : run.result.reason},
        {"frames_run", run.result.frames.size()}}},
      {"model", exp.info},
      {"probes", run.probes}};
  io::WriteFileAtomic((out / "probe.json").string(), doc.dump(2) + "\n");
  if (!missed.empty()) {
    std::string list;
    for (int b : missed) list += (list.empty() ? "" : ",") + std::to_string(b);
    std::printf("not reached: frames %s (the run ended %s after %zu frames: %s)\n", list.c_str(),
                RunStatusName(run.result.status), run.result.frames.size(), run.result.reason.c_str());
  }
  return 0;
}

}  // namespace

std::vector<int> ParseProbeFrames(const std::string& frames, const std::string& times, double frame_dt,
                                  int num_frames, std::string* error) {
  auto fail = [&](const std::string& why) {
    *error = why;
    return std::vector<int>{};
  };
  if (frames.empty() == times.empty()) return fail("give exactly one of --frames and --times");
  const std::string option = frames.empty() ? "--times" : "--frames";
  const std::string& text = frames.empty() ? times : frames;
  std::vector<int> out;
  std::stringstream list(text);
  for (std::string item; std::getline(list, item, ',');) {
    size_t used = 0;
    double value = 0;
    try {
      value = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size() || !std::isfinite(value) || value < 0)
      return fail(option + ": expected a comma-separated list of " +
                  (frames.empty() ? "times >= 0 [s]" : "frame indices >= 0") + ", got '" + text + "' ('" + item + "')");
    if (!frames.empty() && value != std::floor(value))
      return fail("--frames: expected integer frame indices, got '" + text + "' ('" + item + "')");
    const double b = frames.empty() ? std::round(value / frame_dt) : value;
    if (b >= num_frames)
      return fail(option + ": '" + item + "' is beyond the run (" + std::to_string(num_frames) +
                  " frames, 0.." + std::to_string(num_frames - 1) + ", of " + std::to_string(frame_dt) + " s)");
    out.push_back(static_cast<int>(b));
  }
  if (out.empty() || text.back() == ',') return fail(option + ": expected a comma-separated list, got '" + text + "'");
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

int ProbeScenario(const ProbeOptions& opt) {
  nlohmann::json resolved;
  std::optional<Scenario> loaded = LoadRunScenario("softservo probe", opt.scenario, opt.overrides, resolved);
  if (!loaded) return 2;
  Scenario& scenario = *loaded;
  const int num_frames =
      static_cast<int>(std::ceil(scenario.loop.duration / scenario.loop.frame_dt - LoopConfig::kTimeSlack));
  std::string error;
  const std::vector<int> frames = ParseProbeFrames(opt.frames, opt.times, scenario.loop.frame_dt, num_frames, &error);
  if (frames.empty()) {
    std::cerr << "softservo probe: " << error << "; nothing written\n";
    return 2;
  }
  if (!(opt.step_mm > 0) || !(opt.settle_speed_mm_per_s > 0)) {
    std::cerr << "softservo probe: --step-mm and --settle-speed-mm-per-s must be > 0, got " << opt.step_mm << " and "
              << opt.settle_speed_mm_per_s << "; nothing written\n";
    return 2;
  }
  const fs::path out(opt.out);
  if (fs::exists(out / "probe.json") && !opt.overwrite) {
    std::cerr << "softservo probe: " << out.string() << " already holds a probe (probe.json); use --overwrite or "
              << "another --out\n";
    return 2;
  }
  const io::OutputFolder folder{"softservo probe", "probe", "use --overwrite or another --out", {"probe.json"}};
  if (const int code = io::PrepareOutputFolder(folder, out, opt.overwrite); code != 0) return code;
  try {
    return Probe(opt, scenario, frames, out, resolved);
  } catch (const std::exception& e) {
    std::cerr << "softservo probe: " << e.what() << "\n";
    return 3;
  }
}

void AddProbeCommand(CLI::App& app) {
  auto opt = std::make_shared<ProbeOptions>();
  CLI::App* cmd = app.add_subcommand(
      "probe", "Run a scenario as `run` does and, at listed frames, measure the truth's settled response beside "
               "gamma^inf (probe.json)");
  cmd->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--out,-o", opt->out, "Output folder (probe.json)")->required();
  cmd->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  cmd->add_option("--frames", opt->frames, "Frames to probe, e.g. 300,400 (the state at each one's start)");
  cmd->add_option("--times", opt->times, "Times to probe [s], e.g. 10,13.3 (the nearest frames)");
  cmd->add_option("--step-mm", opt->step_mm, "Tool displacement h of the differences [mm] (default 0.5)");
  cmd->add_option("--settle-speed-mm-per-s", opt->settle_speed_mm_per_s,
                  "Settled: every truth node slower than this [mm/s] (default 1e-5)");
  cmd->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  cmd->add_flag("--overwrite", opt->overwrite, "Replace a probe already in --out");
  cmd->add_flag("--quiet,-q", opt->quiet, "No progress output");
  cmd->add_option("--threads", opt->threads, "Worker threads (0 = the CPUs this process may use)")
      ->check(CLI::Range(0, 256));
  cmd->callback([opt] {
    const int code = ProbeScenario(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

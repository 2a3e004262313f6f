#include "tools/replay_command.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/loop/camera_sensing.h"
#include "rig/session.h"
#include "io/digest.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/output_folder.h"
#include "io/run_output.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/signals.h"
#include "tools/version.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;

struct ReplayOptions {
  std::string session, out, cache_dir;
  std::vector<std::string> overrides;  // --set on the session's scenario
  int threads = 0;
  bool overwrite = false, quiet = false;
};

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Per frame: the recorded and the replayed command [m/s] and the norm of their
// difference; returns the largest difference (+inf when the replay ran a different
// number of frames: a frame one of them never commanded).
double CommandsCsv(const rig::SessionReader& reader, const std::vector<Eigen::Vector3d>& replayed, std::string& csv) {
  std::ostringstream out;
  out.precision(17);
  out << "frame,t_s,recorded_vx_mps,recorded_vy_mps,recorded_vz_mps,replayed_vx_mps,replayed_vy_mps,replayed_vz_mps,"
         "diff_mps\n";
  const int recorded = reader.info().frames, n = std::max<int>(recorded, static_cast<int>(replayed.size()));
  double max_diff = 0;
  for (int k = 0; k < n; ++k) {
    const bool have_rec = k < recorded, have_rep = k < static_cast<int>(replayed.size());
    const rig::SessionFrameMeta m = have_rec ? reader.Meta(k) : rig::SessionFrameMeta{};
    const Eigen::Vector3d r = have_rep ? replayed[k] : Eigen::Vector3d::Zero();
    const double diff = (have_rec && have_rep) ? (m.velocity - r).norm() : std::numeric_limits<double>::infinity();
    max_diff = std::max(max_diff, diff);
    out << k << "," << k * reader.info().frame_dt << "," << m.velocity.x() << "," << m.velocity.y() << ","
        << m.velocity.z() << "," << r.x() << "," << r.y() << "," << r.z() << "," << diff << "\n";
  }
  csv = out.str();
  return max_diff;
}

// The replayed loop: the session's scenario for the models and the loop, the recorded
// camera pose, desired point and intrinsics for the sensing and the correction.
int Replay(const ReplayOptions& opt, const rig::SessionReader& reader) {
  const double t0 = Now();
  Scenario scenario;
  nlohmann::json resolved;
  try {
    scenario = LoadScenario(reader.ConfigPath(), opt.overrides, &resolved, [](io::LoadedJson& loaded) {
      // the camera pose comes from session.json (a copy of the calibration is calibration.json)
      nlohmann::json& config = loaded.doc;
      if (config.contains("camera") && config["camera"].is_object()) config["camera"].erase("calibration_file");
    });
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo replay: the session's scenario (its config.json" << (opt.overrides.empty() ? "" : " with --set")
              << ") is not valid:\n" << e.what() << "\n";
    return 2;
  }
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[replay] " << line << "\n";
  };
  scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
  // the coarse model only (no truth): the frames come from the session; its manipulated
  // node as the recording chose it (a rig's: nearest the arm's start tip)
  const rig::SessionInfo& info = reader.info();
  CoarseTaskSpec spec = ScenarioTask(scenario);
  if (info.source == "rig" && info.frames > 0) spec.manipulated_point = reader.Meta(0).tool_tip;
  // the desired point the recording used (a rig's: set at its first sight)
  spec.target = FixedDesired{info.desired};
  auto no_truth = []() -> const SettledTruth& {
    throw std::runtime_error("/coarse/source = scan: the scan is not in the cache (replay builds no truth); run "
                             "softservo scan on the scenario first");
  };
  const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
  CoarseTask task = BuildCoarseTask(spec, CoarseMesh(scenario, cache, no_truth, log));
  CoarseSetup setup = task.setup;
  setup.correspond = MakeCameraCorrection(task.mesh, info.X_bc_est, info.intrinsics, CorrectionParams{});
  rig::ReplayBackend backend(reader, task.spec.perception);
  log("replaying " + std::to_string(info.frames) + " frames of " + reader.dir());
  const double loop_start = Now();
  signals::ClearStopAction();  // from here a stop signal ends the loop after its frame (killed)
  LoopResult result = RunClosedLoop(scenario.loop, setup, backend, Now,
                                    [](const FrameRecord&) { return signals::StopSignal() == 0; });
  const double loop_wall = Now() - loop_start;
  const int sig = signals::StopSignal();
  if (sig != 0) result.reason = std::string("interrupted by ") + signals::StopSignalName(sig);
  std::string csv;
  const double max_diff = CommandsCsv(reader, backend.commands(), csv);
  nlohmann::json summary = io::SummaryJson(result, loop_wall, result.frames.size() * scenario.loop.frame_dt,
                                           scenario.seed, io::Sha256Hex(resolved.dump()), SoftservoVersion());
  summary["scenario"] = scenario.name;
  summary["controller"] = ControllerName(scenario.loop.controller);
  summary["setup_wall_s"] = loop_start - t0;
  summary["replay"] = {{"session", reader.dir()}, {"source", info.source}, {"frames_recorded", info.frames},
                       {"frames_replayed", result.frames.size()}};
  summary["max_command_diff_mps"] = max_diff;
  io::WriteFileAtomic((fs::path(opt.out) / "commands.csv").string(), csv);
  io::WriteFileAtomic((fs::path(opt.out) / "timeseries.csv").string(), io::TimeseriesCsv(result));
  io::WriteFileAtomic((fs::path(opt.out) / "summary.json").string(), summary.dump(2) + "\n");
  if (!opt.quiet)
    std::printf("replay: %zu of %d frames, %s, max |command difference| %.17g m/s -> %s\n", result.frames.size(),
                info.frames, RunStatusName(result.status), max_diff, opt.out.c_str());
  return sig != 0 ? 128 + sig : 0;
}

int RunReplay(const ReplayOptions& opt) {
  std::unique_ptr<rig::SessionReader> reader;
  try {
    reader = std::make_unique<rig::SessionReader>(opt.session);
    reader->Validate();
  } catch (const rig::SessionError& e) {
    std::cerr << "softservo replay: bad session (nothing written): " << e.what() << "\n";
    return 2;
  }
  const io::OutputFolder folder{"softservo replay", "result", "use --overwrite", {"commands.csv", "timeseries.csv"}};
  if (const int code = io::PrepareOutputFolder(folder, opt.out, opt.overwrite); code != 0) return code;
  const double t0 = Now();
  signals::SetStopAction([&](int sig) {  // during setup: the summary says so, the process ends
    LoopResult r;
    r.status = RunStatus::kKilled;
    r.reason = std::string("interrupted by ") + signals::StopSignalName(sig) + " during setup";
    try {
      nlohmann::json s = io::SummaryJson(r, Now() - t0, 0.0, 0, "", SoftservoVersion());
      io::WriteFileAtomic((fs::path(opt.out) / "summary.json").string(), s.dump(2) + "\n");
    } catch (const std::exception& e) {
      std::cerr << "softservo replay: " << e.what() << "\n";
    }
    std::cerr << "\nsoftservo replay: " << r.reason << "\n";
  });
  int code = 0;
  try {
    code = Replay(opt, *reader);
  } catch (const rig::SessionError& e) {
    std::cerr << "softservo replay: bad session: " << e.what() << "\n";
    code = 2;
  } catch (const std::exception& e) {
    std::cerr << "softservo replay: " << e.what() << "\n";
    code = 3;
  }
  signals::ClearStopAction();
  return code;
}

}  // namespace

void AddReplayCommand(CLI::App& app) {
  auto opt = std::make_shared<ReplayOptions>();
  CLI::App* cmd = app.add_subcommand("replay", "Run a recorded session offline and compare its commands");
  cmd->add_option("session", opt->session, "Session folder (softservo run/rig --record)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--out,-o", opt->out, "Output folder: commands.csv, timeseries.csv, summary.json")->required();
  cmd->add_option("--set", opt->overrides,
                  "Override a key of the session's scenario: /json/pointer=value (repeatable; the frames, camera pose and "
                  "desired point stay the session's)");
  cmd->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  cmd->add_option("--threads", opt->threads, "Worker threads inside a frame (0 = the CPUs this process may use)")
      ->check(CLI::Range(0, 256));
  cmd->add_flag("--overwrite", opt->overwrite, "Replace a result already in --out");
  cmd->add_flag("--quiet,-q", opt->quiet, "No progress output");
  cmd->callback([opt] {
    const int code = RunReplay(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

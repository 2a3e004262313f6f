#include "tools/run_command.h"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <optional>

#include "sim/camera_world.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/output_folder.h"
#include "io/digest.h"
#include "io/run_output.h"
#include "io/vtu_writer.h"
#include "tools/plan_command.h"
#include "tools/run_recording.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/signals.h"
#include "tools/test_seams.h"
#include "tools/video_writer.h"
#include "tools/version.h"


namespace softservo {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

namespace fs = std::filesystem;
using Log = std::function<void(const std::string&)>;

}  // namespace

std::optional<Scenario> LoadRunScenario(const std::string& command, const std::string& file,
                                        const std::vector<std::string>& overrides, nlohmann::json& resolved) {
  try {
    return LoadScenario(file, overrides, &resolved);
  } catch (const io::ScenarioError& e) {
    std::cerr << command << ": invalid scenario (nothing written):\n" << e.what() << "\n";
    return std::nullopt;
  }
}

namespace {

// The checks before the run folder is made, then the folder: 0, or the exit code (message printed).
int PrepareOut(const RunOptions& opt, const Scenario& scenario, const fs::path& out) {
  if (opt.video && scenario.sensing != Sensing::kCamera) {
    std::cerr << "softservo run: --video needs /sensing = camera (the scenario has /sensing = " << SensingName(scenario.sensing)
              << "; add --set /sensing=camera); nothing written\n";
    return 2;
  }
  if (!opt.record.empty()) {
    if (const std::string why = RecordRefusal(scenario, opt.record); !why.empty()) {
      std::cerr << "softservo run: " << why << "; nothing written\n";
      return 2;
    }
  }
  const io::OutputFolder folder{"softservo run", "run", "use --overwrite or another --out",
                                {"timeseries.csv", "config.json", "video.mp4", "coarse_start.vtu", "coarse_end.vtu",
                                 "truth_end.vtu"}};
  return io::PrepareOutputFolder(folder, out, opt.overwrite);
}

// --video: the camera's view with what perception and the controller made of it.
struct RunVideo {
  std::unique_ptr<VideoWriter> writer;
  const sim::SimCamera* camera = nullptr;
  std::optional<Eigen::Vector2d> desired_px;
  double seconds = 0;  // [s] wall time spent composing and encoding
};

std::unique_ptr<RunVideo> OpenVideo(const SimulatedRun& exp, const Scenario& scenario, const fs::path& out,
                                    const Log& log) {
  auto video = std::make_unique<RunVideo>();
  video->camera = dynamic_cast<const sim::SimCamera*>(exp.world->camera());
  if (!video->camera) throw std::runtime_error("--video: the world has no simulated camera");
  const CameraIntrinsics& in = video->camera->camera().intrinsics();
  video->writer = std::make_unique<VideoWriter>((out / "video.mp4").string(), in.width, in.height,
                                                1.0 / scenario.loop.frame_dt);
  video->desired_px = ProjectToPixel(in, video->camera->sensing().X_bc_est(), exp.Desired());
  VideoWriter& w = *video->writer;
  log("video.mp4: " + w.codec() + ", " + std::to_string(w.video_width()) + " x " + std::to_string(w.video_height()));
  if (!w.h264()) std::cerr << "softservo run: no H.264 (avc1) encoder available; video.mp4 is " << w.codec() << "\n";
  return video;
}

void AddVideoFrame(RunVideo& video, const std::string& title, const FrameRecord& f) {
  const double v0 = Now();
  const PerceptionResult& seen = video.camera->sensing().last();
  VideoOverlay o;
  o.title = title;
  o.t_s = f.t;
  o.error_mm = 1e3 * f.error.norm();
  o.force_n = f.force_n;
  o.marker_found = seen.marker_found;
  o.marker_px = seen.marker_px;
  o.desired_px = video.desired_px;
  o.sensing_valid = f.sensing_valid;
  o.note = f.sensing_note;
  video.writer->AddFrame(video.camera->last_frame(), o);
  video.seconds += Now() - v0;
}

// Closes video.mp4 and records it in the summary.
void CloseVideo(RunVideo& video, const fs::path& out, nlohmann::json& summary) {
  const double v0 = Now();
  video.writer->Close();
  video.seconds += Now() - v0;
  const VideoWriter& w = *video.writer;
  const int n = w.frames();
  summary["video"] = {{"file", n > 0 ? "video.mp4" : ""}, {"codec", w.codec()}, {"frames", n},
                      {"width", w.video_width()}, {"height", w.video_height()},
                      {"bytes", n > 0 ? static_cast<int64_t>(fs::file_size(out / "video.mp4")) : 0}};
  if (n > 0) summary["profile_ms"]["video"] = 1e3 * video.seconds / n;
}

}  // namespace

LoopResult RunSimulatedLoop(const Scenario& scenario, const SimulatedRun& exp, Backend& backend, bool quiet,
                            const FrameCallback& also) {
  const bool tty = isatty(STDERR_FILENO);
  int frame_count = 0;
  auto on_frame = [&](const FrameRecord& f) {
    ++frame_count;
    const bool go_on = !also || also(f);
    const int every = tty ? 3 : 150;
    if (!quiet && frame_count % every == 0) {
      char line[160];
      std::snprintf(line, sizeof line, "t = %6.2f s  |e| = %7.2f mm  |F| = %6.2f N  |v| = %5.1f mm/s", f.t,
                    1e3 * f.error.norm(), f.force_n, 1e3 * f.velocity.norm());
      if (tty) std::cerr << "\r" << line << std::flush;
      else std::cerr << "[" << scenario.name << "] " << line << "\n";
    }
    return go_on && signals::StopSignal() == 0;
  };
  signals::ClearStopAction();  // from here a signal ends the loop after its frame
  LoopResult result = RunClosedLoop(scenario.loop, exp.coarse.setup, backend, Now, on_frame);
  if (tty && !quiet) std::cerr << "\n";
  if (const int sig = signals::StopSignal(); sig != 0)
    result.reason = std::string("interrupted by ") + signals::StopSignalName(sig);
  return result;
}

namespace {

// run's loop with the video frames.
LoopResult RunLoop(const RunOptions& opt, const Scenario& scenario, SimulatedRun& exp, Backend& backend, RunVideo* video) {
  FrameCallback add_video;
  if (video) add_video = [&](const FrameRecord& f) {
    AddVideoFrame(*video, scenario.name, f);
    return true;
  };
  return RunSimulatedLoop(scenario, exp, backend, opt.quiet, add_video);
}

// The one line of the result on stdout, and the reason.
void PrintResult(const Scenario& scenario, const LoopResult& result, double simulated, double loop_wall) {
  std::printf("%-22s %-10s final |e| %7.3f mm  time to 1 mm %s  max |F| %6.2f N  (%zu frames, %.2fx real time)\n",
              scenario.name.c_str(), RunStatusName(result.status), 1e3 * result.final_error,
              result.time_to_band >= 0 ? (std::to_string(result.time_to_band).substr(0, 5) + " s").c_str() : "never",
              result.max_force_n, result.frames.size(), loop_wall > 0 ? simulated / loop_wall : 0.0);
  std::printf("  %s\n", result.reason.c_str());
}

// What identifies the run in every summary it writes.
struct RunIdentity {
  std::string config_sha, version;
  double wall_start = 0;  // [s] Now() when the run began
};

// Builds the experiment, runs the loop, writes timeseries.csv, the .vtu files and
// summary.json. Returns the exit code (0, or 128 + the signal when interrupted).
int RunExperiment(const RunOptions& opt, Scenario& scenario, const fs::path& out, const RunIdentity& id,
                  const Log& log, const std::string& config_text, const nlohmann::json* plan) {
  const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
  // the worker threads (no result depends on them): the truth's settling, then the loop
  scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
  SimulatedRun exp = BuildSimulatedRun(scenario, cache, log);
  log("coarse " + std::to_string(exp.coarse.mesh.num_nodes()) + " nodes, truth " +
      std::to_string(exp.truth.mesh.num_nodes()) + " nodes (sag " +
      std::to_string(exp.info["truth"]["sag_percent"].get<double>()) + " % of height), running " +
      ControllerName(scenario.loop.controller) + " for up to " + std::to_string(scenario.loop.duration) + " s");
  std::unique_ptr<RunVideo> video;
  std::error_code ec;
  if (opt.video) {
    video = OpenVideo(exp, scenario, out, log);
    exp.world->SetRunsBesideController(false);  // each frame's image read after the frame
  }
  else if (opt.overwrite) fs::remove(out / "video.mp4", ec);  // not from an earlier run
  std::unique_ptr<RunRecording> recording;
  if (!opt.record.empty()) recording = StartRunRecording(opt.record, scenario, exp, config_text);
  const double loop_start = Now();
  LoopResult result = RunLoop(opt, scenario, exp, recording ? static_cast<Backend&>(*recording->backend) : *exp.world,
                              video.get());
  const double loop_wall = Now() - loop_start;
  const double simulated = result.frames.size() * scenario.loop.frame_dt;
  nlohmann::json summary = io::SummaryJson(result, loop_wall, simulated, scenario.seed, id.config_sha, id.version);
  summary["scenario"] = scenario.name;
  summary["controller"] = ControllerName(scenario.loop.controller);
  summary["setup_wall_s"] = loop_start - id.wall_start;
  summary["threads"] = scenario.loop.threads;
  summary["model"] = exp.info;
  summary["desired_mm"] = {1e3 * result.desired.x(), 1e3 * result.desired.y(), 1e3 * result.desired.z()};
  if (plan) summary["plan"] = *plan;
  if (video) CloseVideo(*video, out, summary);
  if (recording) {
    recording->writer->Finish();
    summary["record"] = recording->Summary();
  }
  io::WriteFileAtomic((out / "timeseries.csv").string(), io::TimeseriesCsv(result));
  if (opt.vtu) {  // for ParaView: both models at the start and at the end
    io::WriteVtu((out / "coarse_start.vtu").string(), exp.coarse.mesh, &exp.coarse.setup.state.x);
    io::WriteVtu((out / "coarse_end.vtu").string(), exp.coarse.mesh, &result.final_coarse_x);
    io::WriteVtu((out / "truth_end.vtu").string(), exp.truth.mesh, &exp.world->truth_state().x);
  }
  io::WriteFileAtomic((out / "summary.json").string(), summary.dump(2) + "\n");
  if (!opt.quiet) PrintResult(scenario, result, simulated, loop_wall);
  return signals::StopSignal() != 0 ? 128 + signals::StopSignal() : 0;
}

// summary.json of a run that ends without its loop's result (an error, a signal during
// setup); never throws (a failure to write it is printed).
void WriteEndSummary(const fs::path& out, const Scenario& scenario, const RunIdentity& id, RunStatus status,
                     const std::string& reason, const nlohmann::json* plan = nullptr) {
  LoopResult r;
  r.status = status;
  r.reason = reason;
  try {
    nlohmann::json s = io::SummaryJson(r, Now() - id.wall_start, 0.0, scenario.seed, id.config_sha, id.version);
    s["scenario"] = scenario.name;
    s["controller"] = ControllerName(scenario.loop.controller);
    if (plan) s["plan"] = *plan;
    io::WriteFileAtomic((out / "summary.json").string(), s.dump(2) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "softservo run: " << e.what() << "\n";
  }
}

}  // namespace

int RunScenario(const RunOptions& opt) {
  signals::StartStopWatcher();  // (main started it: before any thread)
  nlohmann::json resolved;
  std::optional<Scenario> loaded = LoadRunScenario("softservo run", opt.scenario, opt.overrides, resolved);
  if (!loaded) return 2;
  Scenario& scenario = *loaded;
  const fs::path out(opt.out);
  if (opt.plan || opt.require_feasible) {
    if (const std::string why = MultipointPlanRefusal(scenario); !why.empty()) {
      std::cerr << "softservo run: --plan: " << why << "; nothing written\n";
      return 2;
    }
  }
  if (const int code = PrepareOut(opt, scenario, out); code != 0) return code;
  const std::string config_text = resolved.dump(2) + "\n";
  const RunIdentity id{io::Sha256Hex(resolved.dump()), SoftservoVersion(), Now()};
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << "] " << line << "\n";
  };
  // a signal during setup (meshing, settling): the summary says so, the process ends
  signals::SetStopAction([&](int sig) {
    const std::string reason = std::string("interrupted by ") + signals::StopSignalName(sig) + " during setup";
    WriteEndSummary(out, scenario, id, RunStatus::kKilled, reason);
    std::cerr << "\nsoftservo run: " << reason << "\n";
  });
  int code = 0;
  std::optional<PlanGate> plan;  // --plan, --require-feasible
  const nlohmann::json* plan_json = nullptr;
  try {
    io::WriteFileAtomic((out / "config.json").string(), config_text);
    test_seams::CrashRunIfRequested(out);
    if (opt.plan || opt.require_feasible) {
      // the plan, before the truth is built and before any frame (docs/commands.md#run-plan)
      plan = PlanBeforeMotion(scenario, opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir,
                              opt.plan_max_seconds, log);
      plan_json = &plan->plan;
      if (opt.require_feasible && !plan->feasible) {
        signals::ClearStopAction();
        WriteEndSummary(out, scenario, id, RunStatus::kRefused, plan->refusal + " (--require-feasible)", plan_json);
        std::cerr << "softservo run: " << plan->refusal << " (--require-feasible; no frame was run)\n";
        return kInfeasibleExit;
      }
    }
    code = RunExperiment(opt, scenario, out, id, log, config_text, plan_json);
  } catch (const MsmBuildError& e) {
    // a model refused by its stability check: the run is "unstable", not an error
    signals::ClearStopAction();
    WriteEndSummary(out, scenario, id, RunStatus::kUnstable, e.what(), plan_json);
    std::cerr << "softservo run: " << e.what() << "\n";
  } catch (const std::exception& e) {
    signals::ClearStopAction();
    WriteEndSummary(out, scenario, id, RunStatus::kError, e.what(), plan_json);
    std::cerr << "softservo run: " << e.what() << "\n";
    code = 3;
  }
  signals::ClearStopAction();
  return code;
}

void AddRunCommand(CLI::App& app) {
  auto opt = std::make_shared<RunOptions>();
  CLI::App* run = app.add_subcommand("run", "Run one scenario and write config.json, timeseries.csv, summary.json");
  run->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
  run->add_option("--out,-o", opt->out, "Output folder")->required();
  run->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  run->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  run->add_flag("--overwrite", opt->overwrite, "Replace a run already in --out");
  run->add_flag("--quiet,-q", opt->quiet, "No progress output");
  run->add_flag("--vtu", opt->vtu, "Also write coarse_start/coarse_end/truth_end.vtu (ParaView)");
  run->add_option("--threads", opt->threads,
                  "Worker threads inside a frame (0 = the CPUs this process may use); results are identical "
                  "whatever the count")
      ->check(CLI::Range(0, 256));
  run->add_flag("--video", opt->video,
                "Also write video.mp4 (H.264): the camera's colour view with the measured marker, the desired point "
                "and the error, beside the depth (needs /sensing = camera)");
  run->add_option("--record", opt->record,
                  "Record every camera frame (colour, 16-bit mm depth, tool pose, force, command) into this session "
                  "folder for `softservo replay` (needs /sensing = camera)");
  run->add_flag("--plan", opt->plan,
                "Plan the task first, as `softservo plan` does (from the coarse model alone, before anything moves), "
                "and store the plan in summary.json (\"plan\"): predicted feasible or not, why, the tool's end, the "
                "residual, |F|, gamma's singular values, the work and time");
  run->add_flag("--require-feasible", opt->require_feasible,
                "Plan the task first (implies --plan) and refuse it, before any motion, when the plan predicts it "
                "infeasible: exit 5, summary.json with status \"refused\" and the plan's reason, no frame run");
  run->add_option("--plan-max-seconds", opt->plan_max_seconds,
                  "The plan's time budget in seconds (as `softservo plan --max-seconds`; default 60, 0: none); a plan "
                  "that runs out is the best point so far, not converged")
      ->check(CLI::Range(0.0, 1e6));
  run->callback([opt] {
    const int code = RunScenario(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

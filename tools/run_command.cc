#include "tools/run_command.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "sim/camera_world.h"
#include "tools/io/json_reader.h"
#include "tools/io/digest.h"
#include "tools/io/run_output.h"
#include "tools/io/vtu_writer.h"
#include "tools/scenario.h"
#include "tools/test_seams.h"
#include "tools/video_writer.h"
#include "tools/version.h"


namespace softservo {
namespace {

std::atomic<bool> g_interrupted{false};
extern "C" void OnSigint(int) { g_interrupted = true; }

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

int RunScenario(const RunOptions& opt) {
  namespace fs = std::filesystem;
  // 1. read and validate everything before anything is written
  nlohmann::json doc, resolved;
  Scenario scenario;
  try {
    doc = io::LoadJsonWithBase(opt.scenario);
    io::ApplyOverrides(doc, opt.overrides);
    scenario = ParseScenario(doc, opt.scenario, &resolved);
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo run: invalid scenario (nothing written):\n" << e.what() << "\n";
    return 2;
  }
  if (opt.video && scenario.sensing != Sensing::kCamera) {
    std::cerr << "softservo run: --video needs /sensing = camera (the scenario has /sensing = " << SensingName(scenario.sensing)
              << "; add --set /sensing=camera); nothing written\n";
    return 2;
  }
  const fs::path out(opt.out);
  if (fs::exists(out / "summary.json") && !opt.overwrite) {
    std::cerr << "softservo run: " << out.string() << " already holds a run (summary.json); use --overwrite or another --out\n";
    return 2;
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) {
    std::cerr << "softservo run: cannot create " << out.string() << ": " << ec.message() << "\n";
    return 3;
  }
  const std::string config_text = resolved.dump(2) + "\n";
  const std::string config_sha = io::Sha256Hex(resolved.dump());
  const std::string version = SoftservoVersion();
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << "] " << line << "\n";
  };
  const double wall_start = Now();
  auto fail = [&](const std::string& reason, RunStatus status = RunStatus::kError) {
    LoopResult r;
    r.status = status;
    r.reason = reason;
    nlohmann::json s = io::SummaryJson(r, Now() - wall_start, 0.0, scenario.seed, config_sha, version);
    s["scenario"] = scenario.name;
    io::WriteFileAtomic((out / "summary.json").string(), s.dump(2) + "\n");
    std::cerr << "softservo run: " << reason << "\n";
    return 3;
  };
  try {
    io::WriteFileAtomic((out / "config.json").string(), config_text);
    test_seams::CrashRunIfRequested(out);
    const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
    // the worker threads (no result depends on them): the truth's settling, then the loop
    scenario.loop.threads = opt.threads > 0 ? opt.threads : AvailableCpus();
    Experiment exp = BuildExperiment(scenario, cache, log);
    log("coarse " + std::to_string(exp.coarse_mesh.num_nodes()) + " nodes, truth " +
        std::to_string(exp.truth_mesh.num_nodes()) + " nodes (sag " +
        std::to_string(exp.info["truth"]["sag_percent"].get<double>()) + " % of height), running " +
        ControllerName(scenario.loop.controller) + " for up to " + std::to_string(scenario.loop.duration) + " s");
    // --video: the camera's view with what perception and the controller made of it
    std::unique_ptr<VideoWriter> video;
    const sim::SimCamera* camera = nullptr;
    std::optional<Eigen::Vector2d> desired_px;
    double video_s = 0;  // [s] wall time spent composing and encoding
    if (opt.video) {
      camera = dynamic_cast<const sim::SimCamera*>(exp.world->camera());
      if (!camera) throw std::runtime_error("--video: the world has no simulated camera");
      const CameraIntrinsics& in = camera->camera().intrinsics();
      video = std::make_unique<VideoWriter>((out / "video.mp4").string(), in.width, in.height,
                                            1.0 / scenario.loop.frame_dt);
      desired_px = ProjectToPixel(in, camera->sensing().X_bc_est(), exp.setup.desired);
      log("video.mp4: " + video->codec() + ", " + std::to_string(video->video_width()) + " x " +
          std::to_string(video->video_height()));
      if (!video->h264())
        std::cerr << "softservo run: no H.264 (avc1) encoder available; video.mp4 is " << video->codec() << "\n";
    } else if (opt.overwrite) {
      fs::remove(out / "video.mp4", ec);  // not from an earlier run
    }
    g_interrupted = false;
    auto previous = std::signal(SIGINT, OnSigint);
    const bool tty = isatty(STDERR_FILENO);
    int frame_count = 0;
    auto on_frame = [&](const FrameRecord& f) {
      ++frame_count;
      if (video) {
        const double v0 = Now();
        const PerceptionResult& seen = camera->sensing().last();
        VideoOverlay o;
        o.title = scenario.name;
        o.t_s = f.t;
        o.error_mm = 1e3 * f.error.norm();
        o.force_n = f.force_n;
        o.marker_found = seen.marker_found;
        o.marker_px = seen.marker_px;
        o.desired_px = desired_px;
        o.sensing_valid = f.sensing_valid;
        o.note = f.sensing_note;
        video->AddFrame(camera->last_frame(), o);
        video_s += Now() - v0;
      }
      const int every = tty ? 3 : 150;
      if (!opt.quiet && frame_count % every == 0) {
        char line[160];
        std::snprintf(line, sizeof line, "t = %6.2f s  |e| = %7.2f mm  |F| = %6.2f N  |v| = %5.1f mm/s", f.t,
                      1e3 * f.error.norm(), f.force_n, 1e3 * f.velocity.norm());
        if (tty) std::cerr << "\r" << line << std::flush;
        else std::cerr << "[" << scenario.name << "] " << line << "\n";
      }
      return !g_interrupted.load();
    };
    const double loop_start = Now();
    LoopResult result = RunClosedLoop(scenario.loop, exp.setup, *exp.world, Now, on_frame);
    const double loop_wall = Now() - loop_start;
    std::signal(SIGINT, previous);
    if (tty && !opt.quiet) std::cerr << "\n";
    if (g_interrupted) result.reason = "interrupted by SIGINT";
    const double simulated = result.frames.size() * scenario.loop.frame_dt;
    nlohmann::json summary = io::SummaryJson(result, loop_wall, simulated, scenario.seed, config_sha, version);
    summary["scenario"] = scenario.name;
    summary["controller"] = ControllerName(scenario.loop.controller);
    summary["setup_wall_s"] = loop_start - wall_start;
    summary["threads"] = scenario.loop.threads;
    summary["model"] = exp.info;
    if (video) {
      const double v0 = Now();
      video->Close();
      video_s += Now() - v0;
      const int n = video->frames();
      summary["video"] = {{"file", n > 0 ? "video.mp4" : ""}, {"codec", video->codec()}, {"frames", n},
                          {"width", video->video_width()}, {"height", video->video_height()},
                          {"bytes", n > 0 ? static_cast<int64_t>(fs::file_size(out / "video.mp4")) : 0}};
      if (n > 0) summary["profile_ms"]["video"] = 1e3 * video_s / n;
    }
    io::WriteFileAtomic((out / "timeseries.csv").string(), io::TimeseriesCsv(result));
    if (opt.vtu) {  // for ParaView: both models at the start and at the end
      io::WriteVtu((out / "coarse_start.vtu").string(), exp.coarse_mesh, &exp.setup.state.x);
      io::WriteVtu((out / "coarse_end.vtu").string(), exp.coarse_mesh, &result.final_coarse_x);
      io::WriteVtu((out / "truth_end.vtu").string(), exp.truth_mesh, &exp.world->truth_state().x);
    }
    io::WriteFileAtomic((out / "summary.json").string(), summary.dump(2) + "\n");
    if (!opt.quiet) {
      std::printf("%-22s %-10s final |e| %7.3f mm  time to 1 mm %s  max |F| %6.2f N  (%zu frames, %.2fx real time)\n",
                  scenario.name.c_str(), RunStatusName(result.status), 1e3 * result.final_error,
                  result.time_to_band >= 0 ? (std::to_string(result.time_to_band).substr(0, 5) + " s").c_str() : "never",
                  result.max_force_n, result.frames.size(), loop_wall > 0 ? simulated / loop_wall : 0.0);
      std::printf("  %s\n", result.reason.c_str());
    }
    return g_interrupted ? 130 : 0;
  } catch (const MsmBuildError& e) {
    // a model refused by its stability check: the run is "unstable", not an error
    fail(e.what(), RunStatus::kUnstable);
    return 0;
  } catch (const std::exception& e) {
    return fail(e.what());
  }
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
  run->callback([opt] {
    const int code = RunScenario(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

#include "tools/scan_command.h"

#include <chrono>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "rig/session.h"
#include "tools/devices.h"
#include "io/calibration_file.h"
#include "io/gmsh_io.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/stl_file.h"
#include "io/vtu_writer.h"
#include "tools/run_command.h"
#include "tools/scan.h"
#include "tools/scan_session.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

struct ScanCommandOptions {
  std::string scenario;
  std::string out;
  int views = 4;
  std::vector<std::string> overrides;
  std::string cache_dir;
  std::string surface;  // optional .stl of the closed surface
  // --camera SESSION|realsense (repeatable): recorded or live frames; --calibration (one
  // per --camera, or one for all): each camera's pose X_bc
  std::vector<std::string> cameras, calibrations;
  int frames = 3;                   // --camera: a session's first frames / frames grabbed live
  std::vector<double> crop_min_mm, crop_max_mm;  // the crop box in the table frame [mm]
  int nodes = 0;                    // 0 = the scenario's /coarse/nodes
  bool quiet = false;
};

void WriteMesh(const TetMesh& mesh, const std::string& out) {
  if (std::filesystem::path(out).extension() == ".msh") io::SaveGmshMesh(mesh, out, 4.1);
  else io::WriteVtu(out, mesh);
}

// --camera SESSION|realsense (each with its --calibration): the scenario (the positional
// one, else the first session's config.json) gives only the node count.
int RunSessionScan(const ScanCommandOptions& opt) {
  std::vector<std::unique_ptr<rig::SessionReader>> sessions;
  std::vector<std::unique_ptr<FrameSource>> live;
  std::vector<ScanCapture> captures;
  std::optional<TableCrop> crop;
  int nodes = opt.nodes;
  try {
    if (opt.calibrations.size() != 1 && opt.calibrations.size() != opt.cameras.size())
      throw std::runtime_error("--calibration: expected one file for every --camera (" + std::to_string(opt.cameras.size()) +
                               ") or one for all, got " + std::to_string(opt.calibrations.size()));
    if (opt.crop_min_mm.empty() != opt.crop_max_mm.empty())
      throw std::runtime_error("--crop-min-mm and --crop-max-mm go together (the box's corners in the table frame, mm)");
    if (!opt.crop_min_mm.empty()) {
      crop = TableCrop{1e-3 * Eigen::Vector3d(opt.crop_min_mm[0], opt.crop_min_mm[1], opt.crop_min_mm[2]),
                       1e-3 * Eigen::Vector3d(opt.crop_max_mm[0], opt.crop_max_mm[1], opt.crop_max_mm[2])};
      for (int i = 0; i < 3; ++i)
        if (!(crop->min_m[i] < crop->max_m[i]))
          throw std::runtime_error("--crop-min-mm, --crop-max-mm: expected min < max on every axis, got " +
                                   std::to_string(opt.crop_min_mm[i]) + " and " + std::to_string(opt.crop_max_mm[i]) +
                                   " on axis " + "xyz"[i] + std::string(" (mm, table frame)"));
    }
    std::string config_path;
    for (size_t i = 0; i < opt.cameras.size(); ++i) {
      const std::string& calib = opt.calibrations.size() == 1 ? opt.calibrations[0] : opt.calibrations[i];
      ScanCapture c;
      c.frames = opt.frames;
      // a camera without an arm: a session's folder or a live camera (not the virtual lab's,
      // which renders at an arm: the virtual scan is `scan SCENARIO`)
      const devices::Choice<FrameSource> choice = devices::Find(
          devices::Cameras(), "--camera", opt.cameras[i],
          [](const devices::CameraEntry& e) { return e.source != devices::Source::kLab; });
      if (std::string why = devices::BuildRefusal(choice, "--camera"); !why.empty()) throw std::runtime_error(why);
      c.X_bc = io::ReadCalibrationFile(calib).CameraInTable();  // the points in the table frame
      devices::Parts parts;
      if (choice.from(devices::Source::kRecorded)) {
        sessions.push_back(std::make_unique<rig::SessionReader>(opt.cameras[i]));
        c.session = sessions.back().get();
        c.name = opt.cameras[i];
        if (config_path.empty()) config_path = c.session->ConfigPath();
      } else {
        if (std::string why = devices::CheckParts(choice, parts); !why.empty()) throw std::runtime_error(why);
        live.push_back(choice.entry->make(parts, choice.argument));
        c.live = live.back().get();
        c.name = live.back()->Name();
      }
      captures.push_back(c);
    }
    if (nodes == 0) {
      const std::string file = opt.scenario.empty() ? config_path : opt.scenario;
      if (file.empty()) throw std::runtime_error("--nodes: expected a node count (or a scenario) for a live camera's scan");
      io::LoadedJson loaded = io::LoadJsonChain(file);
      io::ApplyOverrides(loaded, opt.overrides);
      const nlohmann::json& doc = loaded.doc;
      const nlohmann::json::json_pointer p("/coarse/nodes");
      if (!doc.contains(p) || !doc[p].is_number_integer() || doc[p].get<int64_t>() < 50 || doc[p].get<int64_t>() > 2000000)
        throw std::runtime_error(loaded.origins.Of(p.to_string()) + ": /coarse/nodes: expected an integer in [50, 2000000], got " +
                                 (doc.contains(p) ? doc[p].dump() : "nothing") + " (or give --nodes N)");
      nodes = doc[p].get<int>();
    }
  } catch (const rig::SessionError& e) {
    std::cerr << "softservo scan: bad session: " << e.what() << " (nothing written)\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "softservo scan: " << e.what() << " (nothing written)\n";
    return 2;
  }
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[scan] " << line << "\n";
  };
  try {
    ScanOptions options;
    options.target_nodes = nodes;
    const SessionScanResult r = ScanCaptures(captures, options, crop, log);
    for (const std::string& why : r.skipped) log(why + " (frame skipped)");
    if (!opt.surface.empty()) io::WriteStl(opt.surface, r.surface);
    if (!opt.quiet) std::fputs(r.mesh_log.c_str(), stderr);
    WriteMesh(r.mesh, opt.out);
    for (size_t i = 0; i < captures.size(); ++i)
      std::printf("frames          %d showed the object (%s)\n", r.frames_used_per_capture[i], captures[i].name.c_str());
    std::printf("frames used     %d of %d, from %d camera placement%s\n", r.frames_used, r.frames_read,
                static_cast<int>(captures.size()), captures.size() == 1 ? "" : "s");
    if (crop)
      std::printf("crop box        [%.1f, %.1f] x [%.1f, %.1f] x [%.1f, %.1f] mm (table frame): %d points left out\n",
                  1e3 * crop->min_m.x(), 1e3 * crop->max_m.x(), 1e3 * crop->min_m.y(), 1e3 * crop->max_m.y(),
                  1e3 * crop->min_m.z(), 1e3 * crop->max_m.z(), r.crop_points_removed);
    std::printf("surface volume  %.3f cm^3, footprint %.2f cm^2, height %.2f mm\n", r.height_field.volume_m3 * 1e6,
                r.height_field.footprint_area_m2 * 1e4, r.height_field.max_height_m * 1e3);
    std::printf("mesh volume     %.3f cm^3\n", r.mesh.volume() * 1e6);
    std::printf("nodes           %d (target %d, %+.2f%%)\n", r.mesh.num_nodes(), nodes,
                100.0 * (r.mesh.num_nodes() / static_cast<double>(nodes) - 1.0));
    std::printf("tets            %d\n", r.mesh.num_tets());
    std::printf("wrote %s\n", opt.out.c_str());
    return 0;
  } catch (const rig::SessionError& e) {
    std::cerr << "softservo scan: bad session: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::cerr << "softservo scan: error: " << e.what() << std::endl;
    return 3;
  }
}

int RunScan(const ScanCommandOptions& opt) {
  const std::string ext = std::filesystem::path(opt.out).extension().string();
  if (ext != ".msh" && ext != ".vtu") {
    std::cerr << "softservo scan: --out '" << opt.out << "': unsupported extension '" << ext
              << "', expected .msh (Gmsh MSH 4.1) or .vtu (VTK XML)\n";
    return 2;
  }
  if (!opt.cameras.empty() || !opt.calibrations.empty()) {
    if (opt.cameras.empty() || opt.calibrations.empty()) {
      std::cerr << "softservo scan: --camera SESSION|realsense and --calibration FILE go together (the frames and "
                   "their camera pose)\n";
      return 2;
    }
    return RunSessionScan(opt);
  }
  if (!opt.crop_min_mm.empty() || !opt.crop_max_mm.empty()) {
    std::cerr << "softservo scan: --crop-min-mm / --crop-max-mm: expected with --camera (the virtual scan crops by "
                 "the scenario's /camera/crop keys)\n";
    return 2;
  }
  if (opt.scenario.empty()) {
    std::cerr << "softservo scan: give a scenario (the virtual scan) or --camera SESSION --calibration FILE\n";
    return 2;
  }
  Scenario scenario;
  try {
    scenario = LoadScenario(opt.scenario, opt.overrides, nullptr, [](io::LoadedJson& loaded) {
      nlohmann::json& doc = loaded.doc;
      // the task does not reach the scan: a base scenario without one can be scanned
      if (doc.is_object() && !(doc.contains("task") && doc["task"].is_object() && doc["task"].contains("initial_error_mm")))
        doc["task"]["initial_error_mm"] = {0, 0, 0};
    });
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo scan: invalid scenario (nothing written):\n" << e.what() << "\n";
    return 2;
  }
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << scenario.name << "] " << line << "\n";
  };
  try {
    const auto t0 = std::chrono::steady_clock::now();
    ScanOptions options;
    options.views = opt.views;
    options.target_nodes = opt.nodes;
    const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
    ScanResult r;
    ClosedSurface surface;  // kept when the meshing fails, for --surface
    try {
      r = ScanSettledTruth(scenario, cache, options, log, &surface);
    } catch (...) {
      if (!opt.surface.empty() && !surface.triangles.empty()) {
        io::WriteStl(opt.surface, surface);
        std::cerr << "softservo scan: wrote the surface to " << opt.surface << "\n";
      }
      throw;
    }
    if (!opt.surface.empty()) io::WriteStl(opt.surface, r.surface);
    if (!opt.quiet) std::fputs(r.mesh_log.c_str(), stderr);
    WriteMesh(r.mesh, opt.out);
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double truth = r.truth_volume_m3;
    int seen = 0;
    for (const ScanView& v : r.views) seen += v.object_found;
    std::printf("views           %d (%d saw the object)\n", static_cast<int>(r.views.size()), seen);
    std::printf("truth volume    %.3f cm^3 settled (%.3f cm^3 at rest)\n", truth * 1e6, r.truth_rest_volume_m3 * 1e6);
    std::printf("surface volume  %.3f cm^3 (%+.2f%% of the settled truth), footprint %.2f cm^2, height %.2f mm\n",
                r.height_field.volume_m3 * 1e6, 100.0 * (r.height_field.volume_m3 / truth - 1.0),
                r.height_field.footprint_area_m2 * 1e4, r.height_field.max_height_m * 1e3);
    std::printf("mesh volume     %.3f cm^3 (%+.2f%% of the settled truth)\n", r.mesh.volume() * 1e6,
                100.0 * (r.mesh.volume() / truth - 1.0));
    const int target = opt.nodes > 0 ? opt.nodes : scenario.coarse_nodes;
    std::printf("nodes           %d (target %d, %+.2f%%)\n", r.mesh.num_nodes(), target,
                100.0 * (r.mesh.num_nodes() / static_cast<double>(target) - 1.0));
    std::printf("tets            %d\n", r.mesh.num_tets());
    std::printf("springs (edges) %d\n", r.mesh.num_edges());
    std::printf("time            %.2f s (settle %.2f s, capture + perception %.2f s, surface %.2f s, tets %.2f s)\n",
                total, r.settle_s, r.capture_s, r.reconstruct_s, r.mesh_s);
    std::printf("wrote %s\n", opt.out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::cerr << "softservo scan: error: " << e.what() << std::endl;
    return 3;
  }
}

}  // namespace

void AddScanCommand(CLI::App& app) {
  auto opt = std::make_shared<ScanCommandOptions>();
  CLI::App* cmd = app.add_subcommand(
      "scan", "The coarse mesh from RGB-D views: the scenario's settled truth seen by the virtual camera, or the "
              "frames of a recorded session (--camera SESSION --calibration FILE), meshed at /coarse/nodes");
  cmd->add_option("scenario", opt->scenario, "Scenario file (JSON); with --camera SESSION only its /coarse/nodes "
                                             "(default: the session's config.json)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--camera", opt->cameras,
                  "A recorded session's folder (rig/run --record: its first --frames frames) or realsense (live, "
                  "no arm needed: --frames frames grabbed); repeatable, one per camera placement, all merged");
  cmd->add_option("--calibration", opt->calibrations,
                  "With --camera: the calibration file (X_bc, softservo calibrate), one per --camera or one for all")
      ->check(CLI::ExistingFile);
  cmd->add_option("--frames", opt->frames, "With --camera: frames per camera to merge")->check(CLI::Range(1, 100000));
  cmd->add_option("--crop-min-mm", opt->crop_min_mm, "With --camera: the crop box's low corner X Y Z [mm], table frame")
      ->expected(3);
  cmd->add_option("--crop-max-mm", opt->crop_max_mm, "With --camera: the crop box's high corner X Y Z [mm], table frame")
      ->expected(3);
  cmd->add_option("--nodes", opt->nodes, "Target node count (default /coarse/nodes)")->check(CLI::Range(50, 2000000));
  cmd->add_option("--out,-o", opt->out, "Output mesh: .msh (MSH 4.1) or .vtu")->required();
  cmd->add_option("--views", opt->views, "Camera poses around the object (the scenario's first)")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  cmd->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  cmd->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  cmd->add_option("--surface", opt->surface, "Also write the closed surface before meshing (.stl, metres)");
  cmd->add_flag("--quiet,-q", opt->quiet, "No progress output");
  cmd->callback([opt] {
    const int code = RunScan(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

#include "tools/scan_command.h"

#include <chrono>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "rig/session.h"
#include "tools/io/calibration_file.h"
#include "tools/io/gmsh_io.h"
#include "tools/io/json_file.h"
#include "tools/io/json_reader.h"
#include "tools/io/vtu_writer.h"
#include "tools/run_command.h"
#include "tools/scan.h"
#include "tools/scan_session.h"
#include "tools/scenario.h"

namespace softservo {
namespace {

struct ScanCommandOptions {
  std::string scenario;
  std::string out;
  int views = 4;
  std::vector<std::string> overrides;
  std::string cache_dir;
  std::string surface;  // optional .stl of the closed surface
  std::string camera, calibration;  // --camera SESSION: recorded frames, their camera pose X_bc
  int frames = 3;                   // --camera SESSION: its first frames
  int nodes = 0;                    // 0 = the scenario's /coarse/nodes
  bool quiet = false;
};

void WriteMesh(const TetMesh& mesh, const std::string& out) {
  if (std::filesystem::path(out).extension() == ".msh") io::SaveGmshMesh(mesh, out, 4.1);
  else io::WriteVtu(out, mesh);
}

// --camera SESSION: the scenario (the positional one, else the session's config.json)
// gives only the node count.
int RunSessionScan(const ScanCommandOptions& opt) {
  std::unique_ptr<rig::SessionReader> session;
  Eigen::Isometry3d X_bc;
  int nodes = opt.nodes;
  try {
    session = std::make_unique<rig::SessionReader>(opt.camera);
    X_bc = io::ReadCalibrationFile(opt.calibration).CameraInTable();  // the points in the table frame
    if (nodes == 0) {
      const std::string file = opt.scenario.empty() ? session->ConfigPath() : opt.scenario;
      nlohmann::json doc = io::LoadJsonWithBase(file);
      io::ApplyOverrides(doc, opt.overrides);
      const nlohmann::json::json_pointer p("/coarse/nodes");
      if (!doc.contains(p) || !doc[p].is_number_integer() || doc[p].get<int64_t>() < 50 || doc[p].get<int64_t>() > 2000000)
        throw std::runtime_error(file + ": /coarse/nodes: expected an integer in [50, 2000000], got " +
                                 (doc.contains(p) ? doc[p].dump() : "nothing") + " (or give --nodes N)");
      nodes = doc[p].get<int>();
    }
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
    const SessionScanResult r = ScanSession(*session, X_bc, opt.frames, options, log);
    for (const std::string& why : r.skipped) log(why + " (frame skipped)");
    if (!opt.surface.empty()) io::WriteStl(opt.surface, r.surface);
    if (!opt.quiet) std::fputs(r.mesh_log.c_str(), stderr);
    WriteMesh(r.mesh, opt.out);
    std::printf("frames          %d of %d showed the object (%s)\n", r.frames_used, r.frames_read, opt.camera.c_str());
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
  if (!opt.camera.empty() || !opt.calibration.empty()) {
    if (opt.camera.empty() || opt.calibration.empty()) {
      std::cerr << "softservo scan: --camera SESSION and --calibration FILE go together (the frames and their camera "
                   "pose)\n";
      return 2;
    }
    return RunSessionScan(opt);
  }
  if (opt.scenario.empty()) {
    std::cerr << "softservo scan: give a scenario (the virtual scan) or --camera SESSION --calibration FILE\n";
    return 2;
  }
  Scenario scenario;
  try {
    io::LoadedJson loaded = io::LoadJsonChain(opt.scenario);
    io::ApplyOverrides(loaded, opt.overrides);
    nlohmann::json& doc = loaded.doc;
    // the task does not reach the scan: a base scenario without one can be scanned
    if (doc.is_object() && !(doc.contains("task") && doc["task"].is_object() && doc["task"].contains("initial_error_mm")))
      doc["task"]["initial_error_mm"] = {0, 0, 0};
    scenario = ParseScenario(doc, opt.scenario, nullptr, &loaded.origins);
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
    io::ClosedSurface surface;  // kept when the meshing fails, for --surface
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
  cmd->add_option("--camera", opt->camera, "A recorded session's folder (rig/run --record): scan its first --frames frames")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--calibration", opt->calibration, "With --camera: the calibration file (X_bc, softservo calibrate)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--frames", opt->frames, "With --camera: the session's frames to merge")->check(CLI::Range(1, 100000));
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

#include "tools/scan_command.h"

#include <chrono>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "tools/io/gmsh_io.h"
#include "tools/io/json_file.h"
#include "tools/io/json_reader.h"
#include "tools/io/vtu_writer.h"
#include "tools/run_command.h"
#include "tools/scan.h"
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
  bool quiet = false;
};

int RunScan(const ScanCommandOptions& opt) {
  const std::string ext = std::filesystem::path(opt.out).extension().string();
  if (ext != ".msh" && ext != ".vtu") {
    std::cerr << "softservo scan: --out '" << opt.out << "': unsupported extension '" << ext
              << "', expected .msh (Gmsh MSH 4.1) or .vtu (VTK XML)\n";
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
    if (ext == ".msh") {
      io::SaveGmshMesh(r.mesh, opt.out, 4.1);
    } else {
      io::WriteVtu(opt.out, r.mesh);
    }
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
    const int target = scenario.coarse_nodes;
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
      "scan", "Scan the scenario's settled truth with the virtual RGB-D camera and mesh it at /coarse/nodes");
  cmd->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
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

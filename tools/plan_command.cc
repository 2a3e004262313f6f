#include "tools/plan_command.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "io/atomic_file.h"
#include "io/eigen_json.h"
#include "io/gmsh_io.h"
#include "io/json_file.h"
#include "io/json_reader.h"
#include "io/vtu_writer.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"
#include "tools/version.h"

namespace softservo {
namespace {

namespace fs = std::filesystem;


double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}


std::optional<Scenario> LoadPlanScenario(const PlanCommandOptions& opt) {
  try {
    Scenario s = LoadScenario(opt.scenario, opt.overrides);
    if (const std::string why = MultipointPlanRefusal(s); !why.empty()) {
      std::cerr << "softservo plan: " << opt.scenario << ": " << why << " (nothing written)\n";
      return std::nullopt;
    }
    return s;
  } catch (const io::ScenarioError& e) {
    std::cerr << "softservo plan: invalid scenario (nothing written):\n" << e.what() << "\n";
    return std::nullopt;
  }
}

}  // namespace

nlohmann::json PlanJson(const Scenario& s, const ScenarioPlan& sp) {
  const ToolPlan& p = sp.plan;
  const PlanTask& t = sp.task;
  nlohmann::json path = nlohmann::json::array();
  for (const Eigen::Vector3d& q : p.path) path.push_back(io::JsonArray(q, 1e3));
  auto finite_or_null = [](double v) -> nlohmann::json { return std::isfinite(v) ? nlohmann::json(v) : nullptr; };
  return {{"scenario", s.name},
          {"version", SoftservoVersion()},
          {"solved", p.solved},
          {"feasible", p.feasible},
          {"reason", p.reason},
          {"band_mm", 1e3 * t.band},
          {"predicted_residual_mm", 1e3 * p.residual},
          {"initial_error_mm", 1e3 * p.initial_error},
          {"desired_mm", io::JsonArray(p.desired, 1e3)},
          {"feature_start_mm", io::JsonArray(p.feature_start, 1e3)},
          {"feature_end_mm", io::JsonArray(p.feature_end, 1e3)},
          {"tool_start_mm", io::JsonArray(p.tool_start, 1e3)},
          {"tool_end_mm", io::JsonArray(p.tool_end, 1e3)},
          {"tool_displacement_mm", io::JsonArray(p.tool_end - p.tool_start, 1e3)},
          {"tool_displacement_norm_mm", 1e3 * (p.tool_end - p.tool_start).norm()},
          {"path_length_mm", 1e3 * p.path_length},
          {"path_mm", path},
          {"tool_force_n", io::JsonArray(p.tool_force)},
          {"tool_force_norm_n", p.tool_force.norm()},
          {"force_limit_n", finite_or_null(t.force_limit)},
          {"max_spring_strain", p.max_spring_strain},
          {"max_strain_spring", p.max_strain_spring},
          {"binding", p.binding},
          {"gamma_sigma_min", p.sigma_min},
          {"gamma_sigma_max", p.sigma_max},
          {"gamma_sigma_ratio", p.sigma_max > 0 ? p.sigma_min / p.sigma_max : 0.0},
          {"weak_direction", io::JsonArray(p.weak_direction)},
          {"clamped_tangent", p.clamped_tangent},
          {"workspace",
           {{"floor_mm", finite_or_null(1e3 * t.workspace.floor_z)},
            {"box_min_mm", io::JsonArray(t.workspace.box_min, 1e3)},
            {"box_max_mm", io::JsonArray(t.workspace.box_max, 1e3)}}},
          {"converged", p.converged},
          {"stopped_by", p.stopped_by},
          {"solver", PlanSolverName(p.solver)},
          {"iterations", p.iterations},
          {"accepted_steps", p.accepted},
          {"newton_iterations", p.newton_iterations},
          {"load_steps", p.load_steps},
          {"work",
           {{"trials", p.iterations},
            {"accepted", p.accepted},
            {"failed_trials", p.failed_trials},
            {"subdivided_trials", p.subdivisions},
            {"newton_steps", p.newton_iterations},
            {"cg_iterations", p.cg_iterations},
            {"tangents", p.tangents},
            {"tangent_cg_iterations", p.tangent_cg_iterations},
            {"factorisations", p.factorisations},
            {"load_steps", p.load_steps}}},
          {"largest_increment_mm", 1e3 * p.largest_increment},
          {"force_residual_n", p.force_residual},
          {"nodes", sp.mesh.num_nodes()},
          {"time_s", sp.seconds},
          {"build_time_s", sp.build_seconds}};
}

std::string PlanSummaryText(const Scenario& s, const ScenarioPlan& sp) {
  const ToolPlan& p = sp.plan;
  const Eigen::Vector3d d = 1e3 * (p.tool_end - p.tool_start);
  std::string binding;
  for (const std::string& b : p.binding) binding += (binding.empty() ? "" : ",") + b;
  char buf[600];
  std::snprintf(buf, sizeof buf,
                "%-22s %-10s residual %7.3f mm (from %.3f)  tool (%.2f, %.2f, %.2f) mm, path %.2f mm  |F| %6.2f N  "
                "strain %.3f  sigma %.3g/%.3g  binds %s  (%.2f s, %d trials)\n  %s\n",
                s.name.c_str(), p.feasible ? "feasible" : "infeasible", 1e3 * p.residual, 1e3 * p.initial_error, d.x(),
                d.y(), d.z(), 1e3 * p.path_length, p.tool_force.norm(), p.max_spring_strain, p.sigma_min, p.sigma_max,
                binding.empty() ? "-" : binding.c_str(), sp.seconds, p.iterations, p.reason.c_str());
  return buf;
}

std::string PlanProgressLine(const PlanProgress& p, double elapsed_s) {
  char buf[300];
  std::snprintf(buf, sizeof buf,
                "trial %d %s: feature %.4f mm from the target, force residual %.2g N, radius %.3f mm, "
                "%d Newton steps, %d CG iterations, %d factorisations, %.2f s",
                p.trial, p.accepted ? "accepted" : "rejected", 1e3 * p.feature_distance, p.force_residual,
                1e3 * p.radius, p.newton_iterations, p.cg_iterations, p.factorisations, elapsed_s);
  return buf;
}

PlanOptions CommandPlanOptions(PlanSolver solver, double max_seconds,
                               const std::function<void(const std::string&)>& progress) {
  PlanOptions po;
  po.solver = solver;
  // the budget's clock starts at the first question (the model build excluded)
  auto start = std::make_shared<std::optional<double>>();
  auto elapsed = [start] {
    if (!*start) *start = Now();
    return Now() - **start;
  };
  po.stop = [elapsed, max_seconds] {
    const double t = elapsed();
    return max_seconds > 0 && t > max_seconds;
  };
  if (progress) po.progress = [elapsed, progress](const PlanProgress& p) { progress(PlanProgressLine(p, elapsed())); };
  return po;
}

std::string MultipointPlanRefusal(const Scenario& s) {
  if (s.num_features() == 1 && s.num_tools() == 1) return "";
  return "/task/features, /task/manipulated: the plan moves one tool toward one feature point; expected one entry "
         "each, got " + std::to_string(s.num_features()) + " feature point(s) and " + std::to_string(s.num_tools()) +
         " tool(s) (docs/multipoint.md#wiring)";
}

PlanGate PlanBeforeMotion(const Scenario& s, const std::string& cache_dir, double max_seconds,
                          const std::function<void(const std::string&)>& log) {
  if (const std::string why = MultipointPlanRefusal(s); !why.empty()) throw std::invalid_argument("--plan: " + why);
  auto line = [&](const std::string& text) {
    if (log) log("plan: " + text);
  };
  const PlanOptions po = CommandPlanOptions(PlanSolver::kAuto, max_seconds, line);
  const ScenarioPlan sp = PlanScenario(s, cache_dir, line, po);
  PlanGate g;
  g.plan = PlanJson(s, sp);
  g.feasible = sp.plan.solved && sp.plan.feasible;
  const std::string why = sp.plan.solved ? sp.plan.reason : "no plan: " + sp.plan.reason;
  if (!g.feasible) g.refusal = "refused: the plan predicts the task infeasible: " + why;
  char buf[160];
  std::snprintf(buf, sizeof buf, "%s in %.2f s (%d trials): ", g.feasible ? "feasible" : "infeasible", sp.seconds,
                sp.plan.iterations);
  line(buf + why);
  return g;
}

int PlanCommand(const PlanCommandOptions& opt) {
  const std::optional<Scenario> loaded = LoadPlanScenario(opt);
  if (!loaded) return 2;
  const Scenario& s = *loaded;
  const fs::path out(opt.out);
  if (out.extension() != ".json") {
    std::cerr << "softservo plan: --out: expected a .json file name, got \"" << opt.out << "\"; nothing written\n";
    return 2;
  }
  const std::string cache = opt.cache_dir.empty() ? DefaultCacheDir() : opt.cache_dir;
  auto log = [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << s.name << "] " << line << "\n";
  };
  PlanOptions po;
  const std::optional<PlanSolver> solver = ValueNamed(kPlanSolverNames, opt.solver);
  if (!solver) {
    std::cerr << "softservo plan: --solver: expected " << NameList(kPlanSolverNames, " or ") << ", got \"" << opt.solver
              << "\"; nothing written\n";
    return 2;
  }
  po = CommandPlanOptions(*solver, opt.max_seconds, [&](const std::string& line) {
    if (!opt.quiet) std::cerr << "[" << s.name << "] " << line << "\n";
  });
  ScenarioPlan sp;
  try {
    sp = PlanScenario(s, cache, log, po);
  } catch (const std::exception& e) {
    std::cerr << "softservo plan: " << e.what() << "\n";
    return 3;
  }
  try {
    if (out.has_parent_path()) fs::create_directories(out.parent_path());
    nlohmann::json j = PlanJson(s, sp);
    fs::path vtu = out;
    vtu.replace_extension(".vtu");
    if (sp.plan.x.cols() == sp.mesh.num_nodes()) {
      io::WriteVtu(vtu.string(), sp.mesh, &sp.plan.x);
      j["deformation_vtu"] = vtu.filename().string();
    }
    io::WriteFileAtomic(out.string(), j.dump(2) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "softservo plan: " << e.what() << "\n";
    return 3;
  }
  std::cout << PlanSummaryText(s, sp);
  if (!sp.plan.solved) {
    std::cerr << "softservo plan: no plan: " << sp.plan.reason << "\n";
    return 3;
  }
  if (!sp.plan.converged) {
    std::cerr << "softservo plan: not converged (" << sp.plan.stopped_by << "): " << out.string()
              << " holds the best plan so far\n";
    return 3;
  }
  return 0;
}

void AddPlanCommand(CLI::App& app) {
  auto opt = std::make_shared<PlanCommandOptions>();
  CLI::App* c = app.add_subcommand(
      "plan",
      "Predict from the coarse model alone, before anything moves, whether the task is feasible: the quasi-static "
      "tool displacement that brings the feature closest to the desired point within the workspace (floor, box) and "
      "the force limit; writes plan.json and the predicted deformation (.vtu beside it)");
  c->add_option("scenario", opt->scenario, "Scenario file (JSON)")->required()->check(CLI::ExistingFile);
  c->add_option("--out,-o", opt->out, "plan.json to write (default ./plan.json); the .vtu goes beside it");
  c->add_option("--set", opt->overrides, "Override a scenario key: /json/pointer=value (repeatable)");
  c->add_option("--cache", opt->cache_dir, "Mesh cache folder (default $SOFTSERVO_CACHE or ~/.cache/softservo)");
  c->add_flag("--quiet,-q", opt->quiet, "No progress output");
  c->add_option("--max-seconds", opt->max_seconds,
                "The plan's time budget in seconds (default 60; 0: none); when it runs out the best plan so far is "
                "written, marked not converged, and the exit code is 3");
  c->add_option("--solver", opt->solver,
                "Equilibrium solver: auto (newton-cg when every spring shares K, else direct), newton-cg (Newton on "
                "the energy with CG), direct (sparse LDL^T / LU Newton with load steps: the reference)");
  c->callback([opt] {
    const int code = PlanCommand(*opt);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace softservo

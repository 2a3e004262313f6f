// The truth's response to a step of the tool (docs/findings.md#truth, truth damping):
// the tool moves 5 mm sideways (+y) in 3 frames and stops; the feature point's y motion
// d(t) is followed for 10 s. r = d(0.5 s after the stop) / d(10 s) tells a truth that
// settles like an elastic object (r near 1) from one that creeps (r well below 1).
// With the paper's per-node damping rule D = 2 sqrt(m k_max) applied to the truth's own
// small masses (/truth/damping_per_s = 0), every one of its N nodes carries that absolute
// damping: the slow global modes are overdamped by about sqrt(k/m)/omega_1 (~80 at 4000
// nodes, ~140 at 20 000) and the feature creeps for tens of seconds after the tool stops
// (after 10 s it has made 50 % of its motion at 4000 nodes, 25 % at 20 000). The default,
// mass-proportional D = alpha m with alpha = 10 /s, settles in 0.3 s at 4000 nodes (4 %
// overshoot) and 0.5 s at 20 000 (0.3 %) (docs/findings.md#f9).
//
// SOFTSERVO_TRUTH_STEP_NODES=20000 (and optionally SOFTSERVO_TRUTH_STEP_SCALES="1 0.1",
// factors on the paper's rule, and SOFTSERVO_TRUTH_STEP_ALPHAS="20 10 5") prints the table
// for another truth size instead of testing.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "io/json_reader.h"
#include "scenario/scenario_file.h"
#include "tools/simulated_run.h"

namespace softservo {
namespace {

struct StepResponse {
  double ratio_half_s = 0;   // d(0.5 s after the stop) / d(10 s)
  double overshoot = 0;      // max d / d(10 s) - 1
  double d_end_mm = 0;       // d(10 s)
  double t90_s = 0;          // first time d stays above 90 % of d(10 s), after the stop
};

StepResponse MeasureStep(int truth_nodes, const std::vector<std::string>& damping, const std::string& cache) {
  const std::string file = std::string(SOFTSERVO_SOURCE_DIR) + "/scenarios/paper/S-N-pa.json";
  nlohmann::json doc = io::LoadJsonWithBase(file);
  std::vector<std::string> sets = {"/truth/nodes=" + std::to_string(truth_nodes), "/coarse/nodes=2059"};
  sets.insert(sets.end(), damping.begin(), damping.end());
  io::ApplyOverrides(doc, sets);
  const Scenario s = ParseScenario(doc, file, nullptr);
  SimulatedRun e = BuildSimulatedRun(s, cache);
  const double dt = s.loop.frame_dt;
  const double y0 = e.world->Sense().feature.y();
  for (int b = 0; b < 3; ++b) e.world->Act(Eigen::Vector3d(0, 0.05, 0), dt);  // ~5 mm at 50 mm/s, limited by a_max
  std::vector<double> d;
  for (int b = 0; b < static_cast<int>(10.0 / dt); ++b) {
    e.world->Act(Eigen::Vector3d::Zero(), dt);
    d.push_back(e.world->Sense().feature.y() - y0);
  }
  StepResponse r;
  const double end = d.back();
  r.d_end_mm = 1e3 * end;
  r.ratio_half_s = d[static_cast<int>(0.5 / dt) - 1] / end;
  double peak = 0;
  for (double v : d) peak = std::max(peak, v);
  r.overshoot = peak / end - 1;
  int last_below = -1;
  for (int i = 0; i < static_cast<int>(d.size()); ++i)
    if (d[i] < 0.9 * end) last_below = i;
  r.t90_s = (last_below + 1) * dt;
  return r;
}

std::string Cache() { return ::testing::TempDir() + "/softservo-truth-step-cache"; }

TEST(TruthResponse, DefaultDampingSettlesTheOldRuleCreeps) {
  if (const char* n = std::getenv("SOFTSERVO_TRUTH_STEP_NODES"); n && *n) {
    std::vector<std::pair<std::string, std::vector<std::string>>> rows;  // (label, override)
    const char* sc = std::getenv("SOFTSERVO_TRUTH_STEP_SCALES");
    std::istringstream scales(sc ? sc : "1 0.1");
    for (std::string v; scales >> v;)
      rows.push_back({"paper rule x " + v, {"/truth/damping_per_s=0", "/truth/damping_scale=" + v}});
    const char* al = std::getenv("SOFTSERVO_TRUTH_STEP_ALPHAS");
    std::istringstream alphas(al ? al : "20 10 5");
    for (std::string v; alphas >> v;) rows.push_back({"alpha " + v + " /s", {"/truth/damping_per_s=" + v}});
    std::printf("truth %s nodes: damping, d(10 s) mm, d(0.5 s)/d(10 s), overshoot, t90 s\n", n);
    for (const auto& [label, ov] : rows) {
      const StepResponse r = MeasureStep(std::atoi(n), ov, Cache());
      std::printf("  %-22s %6.3f  %6.3f  %6.3f  %6.2f\n", label.c_str(), r.d_end_mm, r.ratio_half_s, r.overshoot,
                  r.t90_s);
      std::fflush(stdout);
    }
    GTEST_SKIP() << "printed the table for SOFTSERVO_TRUTH_STEP_NODES=" << n;
  }
  const StepResponse paper_rule = MeasureStep(4000, {"/truth/damping_per_s=0"}, Cache());
  const StepResponse fast = MeasureStep(4000, {}, Cache());  // the defaults
  std::printf("truth 4000 nodes, paper's rule: d(10 s) %.3f mm, r %.3f, t90 %.2f s; default (alpha 10 /s): d(10 s) "
              "%.3f mm, r %.3f, overshoot %.3f, t90 %.2f s\n",
              paper_rule.d_end_mm, paper_rule.ratio_half_s, paper_rule.t90_s, fast.d_end_mm, fast.ratio_half_s,
              fast.overshoot, fast.t90_s);
  EXPECT_GT(fast.d_end_mm, 1.0);  // the step moves the feature at all
  EXPECT_LT(paper_rule.ratio_half_s, 0.5);
  EXPECT_LT(paper_rule.d_end_mm, 0.7 * fast.d_end_mm);  // still creeping after 10 s
  EXPECT_GT(paper_rule.t90_s, 3.0);
  EXPECT_GT(fast.ratio_half_s, 0.9);
  EXPECT_LT(fast.overshoot, 0.15);
  EXPECT_LT(fast.t90_s, 0.6);
}

}  // namespace
}  // namespace softservo

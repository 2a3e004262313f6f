// `softservo report`: the Table I numbers from a fixed set of fake run folders, checked
// against values computed by hand; label fallbacks; empty and corrupt inputs.
#include "tools/report_command.h"
#include "io/run_output.h"
#include "tools/report/statistics.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace softservo::report {
namespace {

namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::UnorderedElementsAre;

void Write(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

std::string Read(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A summary.json as `softservo run` writes it (the keys the report reads).
std::string Summary(const std::string& status, double final_mm, double force_n, const std::string& t1mm,
                    int frames, const std::string& reason = "", double true_mm = -1) {
  std::ostringstream s;
  s.precision(17);
  s << "{\"status\": \"" << status << "\", \"final_error_mm\": " << final_mm << ", \"max_force_n\": " << force_n;
  if (true_mm >= 0) s << ", \"final_true_error_mm\": " << true_mm;
  s
    << ", \"time_to_1mm_s\": " << t1mm << ", \"frames\": " << frames
    << ", \"wall_s\": 1.5, \"seed\": 1, \"config_sha256\": \"abc\", \"version\": \"0.1.0+test\", \"reason\": \"" << reason
    << "\"}\n";
  return s.str();
}

std::string RunJson(const std::string& id, const std::string& case_name, const std::string& controller,
                    const std::string& extra_labels = "") {
  return "{\"run_id\": \"" + id + "\", \"labels\": {\"case\": \"" + case_name + "\", \"controller\": \"" + controller +
         "\"" + extra_labels + "}, \"overrides\": {}, \"seed\": 1}\n";
}

// Two frames: |e| from 10 mm to final, force rising to max.
std::string Timeseries(double final_mm, double force_n) {
  std::ostringstream s;
  s << "t_s,err_x_mm,err_y_mm,err_z_mm,err_norm_mm,force_n\n"
    << "0,10,0,0,10,0\n"
    << "0.0333333333," << final_mm << ",0,0," << final_mm << "," << force_n << "\n";
  return s.str();
}

class ReportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("softservo_report_test_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A sweep folder as `softservo sweep` lays it out. Numbers chosen so the statistics
  // are easy by hand (see the tests).
  fs::path MakeSweep() {
    const fs::path d = root_ / "sweep";
    auto run = [&](const std::string& id, const std::string& run_json, const std::string& summary, bool series = true,
                   double final_mm = 1.0, double force = 1.0) {
      const fs::path f = d / "runs" / id;
      fs::create_directories(f);
      if (!run_json.empty()) Write(f / "run.json", run_json);
      if (!summary.empty()) Write(f / "summary.json", summary);
      if (series) Write(f / "timeseries.csv", Timeseries(final_mm, force));
    };
    // S-N PA: three seeds, two converged
    run("S-N-pa-s1", RunJson("S-N-pa-s1", "S-N", "pa"), Summary("converged", 0.5, 2.0, "8.0", 300, "", 0.6), true, 0.5, 2.0);
    run("S-N-pa-s2", RunJson("S-N-pa-s2", "S-N", "pa"), Summary("converged", 0.7, 3.0, "10.0", 300, "", 0.8), true, 0.7, 3.0);
    run("S-N-pa-s3", RunJson("S-N-pa-s3", "S-N", "pa"), Summary("timeout", 1.5, 4.0, "null", 900, "time limit", 1.6), true,
        1.5, 4.0);
    // S-N PID: one run
    run("S-N-pid-s1", RunJson("S-N-pid-s1", "S-N", "pid"), Summary("converged", 0.8, 4.0, "12.0", 400));
    // L-F PID: one diverged, one that crashed (run.json only; runs.csv says crashed)
    run("L-F-pid-s1", RunJson("L-F-pid-s1", "L-F", "pid"), Summary("diverged", 30.0, 35.0, "null", 200, "error grew"));
    run("L-F-pid-s2", RunJson("L-F-pid-s2", "L-F", "pid"), "", false);
    // L-F PA: force limit
    run("L-F-pa-s1", RunJson("L-F-pa-s1", "L-F", "pa"), Summary("force_limit", 48.0, 40.5, "null", 150, "force 40.5 N"));
    // Fig. 7: pa converged, pa-6k refused as unstable (no frames, no time series)
    run("fig7-pa-s1", RunJson("fig7-pa-s1", "L-F", "pa", ", \"config\": \"pa\""),
        Summary("converged", 0.6, 12.0, "14.0", 900));
    run("fig7-pa-6k-s1", RunJson("fig7-pa-6k-s1", "L-F", "pa", ", \"config\": \"pa-6k\""),
        Summary("unstable", 0.0, 0.0, "null", 0, "MSM is numerically unstable"), false);
    Write(d / "runs.csv",
          "run_id,case,controller,status,final_error_mm,time_to_1mm_s,max_force_n,frames,wall_s,config_sha256,exit\n"
          "L-F-pid-s2,L-F,pid,crashed,,,,,,,signal 9\n");
    Write(d / "sweep.json", "{\"runs\": [{\"run_id\": \"S-N-pa-s1\"}]}\n");
    return d;
  }

  static const CellStats& CellOf(const Report& r, const std::string& c, const std::string& ctl) {
    for (const auto& cell : r.table1)
      if (cell.case_name == c && cell.controller == ctl) return cell;
    throw std::runtime_error("no cell " + c + " " + ctl);
  }

  fs::path root_;
};

TEST(ReportStats, MeanSampleStdMinMax) {
  const Stats s = ComputeStats({1.0, 2.0, 6.0});
  EXPECT_EQ(s.n, 3);
  EXPECT_DOUBLE_EQ(s.mean, 3.0);
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(7.0));  // ((-2)^2 + (-1)^2 + 3^2) / (3 - 1) = 7
  EXPECT_DOUBLE_EQ(s.min, 1.0);
  EXPECT_DOUBLE_EQ(s.max, 6.0);
  const Stats one = ComputeStats({4.0});
  EXPECT_DOUBLE_EQ(one.mean, 4.0);
  EXPECT_TRUE(std::isnan(one.std));  // no spread from one value
  EXPECT_EQ(ComputeStats({}).n, 0);
  EXPECT_TRUE(std::isnan(ComputeStats({}).mean));
}

TEST(ReportStats, WilsonIntervalMatchesItsClosedForm) {
  // (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), z = 1.96: values by hand
  auto [lo, hi] = WilsonInterval(9, 9);
  EXPECT_NEAR(lo, 9.0 / (9.0 + 1.959963984540054 * 1.959963984540054), 1e-12);  // k = n: n / (n + z^2)
  EXPECT_DOUBLE_EQ(hi, 1.0);
  std::tie(lo, hi) = WilsonInterval(0, 9);
  EXPECT_NEAR(lo, 0.0, 1e-15);
  EXPECT_NEAR(hi, 1.0 - 9.0 / (9.0 + 1.959963984540054 * 1.959963984540054), 1e-12);  // mirror of 9/9
  std::tie(lo, hi) = WilsonInterval(5, 10);
  EXPECT_NEAR(lo, 0.236593, 1e-6);
  EXPECT_NEAR(hi, 0.763407, 1e-6);
  std::tie(lo, hi) = WilsonInterval(8, 9);
  EXPECT_NEAR(lo, 0.565000, 1e-6);
  EXPECT_NEAR(hi, 0.980109, 1e-6);
  EXPECT_TRUE(std::isnan(WilsonInterval(0, 0).first));
}

TEST(ReportStats, MeanOverTheLastTwoSeconds) {
  // 100 frames at 10 Hz, value = frame index: the last 2 s are frames 80..99, mean 89.5
  std::vector<double> t, v;
  for (int i = 0; i < 100; ++i) {
    t.push_back(0.1 * i);
    v.push_back(i);
  }
  EXPECT_DOUBLE_EQ(io::MeanOverLastSeconds(t, v, 2.0), 89.5);
  EXPECT_DOUBLE_EQ(io::MeanOverLastSeconds(t, v, 0.1), 99.0);  // one frame
  // fewer frames than the window: all of them; one frame: it
  EXPECT_DOUBLE_EQ(io::MeanOverLastSeconds({0.0, 0.1, 0.2}, {1.0, 2.0, 6.0}, 2.0), 3.0);
  EXPECT_DOUBLE_EQ(io::MeanOverLastSeconds({0.0}, {4.0}, 2.0), 4.0);
  EXPECT_TRUE(std::isnan(io::MeanOverLastSeconds({}, {}, 2.0)));
  // a NaN inside the window (the true error on a rig) gives NaN; outside it, nothing
  v[90] = std::nan("");
  EXPECT_TRUE(std::isnan(io::MeanOverLastSeconds(t, v, 2.0)));
  EXPECT_DOUBLE_EQ(io::MeanOverLastSeconds(t, v, 0.5), (95.0 + 96 + 97 + 98 + 99) / 5);
}

TEST(ReportPaper, Table1TranscribedFromThePaper) {
  // Table I of the paper, as printed
  ASSERT_EQ(PaperTable1().size(), 8u);
  const PaperEntry* sn_pa = FindPaperEntry("S-N", "pa");
  ASSERT_NE(sn_pa, nullptr);
  EXPECT_EQ(sn_pa->initial_error_mm, "(15,10,-5)");
  EXPECT_DOUBLE_EQ(*sn_pa->final_error_mm, 0.7);
  EXPECT_DOUBLE_EQ(sn_pa->max_force_n, 2.0);
  const PaperEntry* sf_pid = FindPaperEntry("S-F", "pid");
  ASSERT_NE(sf_pid, nullptr);
  EXPECT_EQ(sf_pid->final_error_text, "Diverged");
  EXPECT_FALSE(sf_pid->final_error_mm.has_value());
  EXPECT_EQ(sf_pid->max_force_text, "> 33");
  EXPECT_DOUBLE_EQ(FindPaperEntry("L-N", "pid")->max_force_n, 12.25);
  EXPECT_DOUBLE_EQ(*FindPaperEntry("L-F", "pa")->final_error_mm, 1.1);
  EXPECT_EQ(FindPaperEntry("L-F", "pa")->initial_error_mm, "(35,-30,10)");
  EXPECT_EQ(FindPaperEntry("S-N", "jacobian"), nullptr);  // no model-free baseline in the paper
}

TEST_F(ReportTest, Table1NumbersMatchHandComputation) {
  const Report r = ComputeReport(CollectRuns(MakeSweep().string()));
  EXPECT_EQ(r.set.layout, "sweep");
  EXPECT_TRUE(r.set.problems.empty());
  ASSERT_EQ(r.set.runs.size(), 9u);
  // the paper's grid: 4 cases x PA, PID, Jacobian, whether run or not
  EXPECT_EQ(r.table1.size(), 12u);

  // S-N PA: final 0.5, 0.7, 1.5 -> mean 0.9, deviations -0.4, -0.2, 0.6,
  // std = sqrt((0.16 + 0.04 + 0.36) / 2) = sqrt(0.28); force 2, 3, 4 -> 3 ± 1, max 4;
  // time to 1 mm over the two that reached it: 8, 10 -> 9 ± sqrt(2)
  const CellStats& sn = CellOf(r, "S-N", "pa");
  EXPECT_EQ(sn.n, 3);
  EXPECT_EQ(sn.ran, 3);
  EXPECT_EQ(sn.converged, 2);
  EXPECT_DOUBLE_EQ(sn.convergence_rate, 2.0 / 3.0);
  EXPECT_NEAR(sn.final_error_mm.mean, 0.9, 1e-12);
  EXPECT_NEAR(sn.final_error_mm.std, std::sqrt(0.28), 1e-12);
  EXPECT_NEAR(sn.max_force_n.mean, 3.0, 1e-12);
  EXPECT_NEAR(sn.max_force_n.std, 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(sn.max_force_n.max, 4.0);
  EXPECT_EQ(sn.time_to_1mm_s.n, 2);
  EXPECT_NEAR(sn.time_to_1mm_s.mean, 9.0, 1e-12);
  EXPECT_NEAR(sn.time_to_1mm_s.std, std::sqrt(2.0), 1e-12);
  EXPECT_EQ(sn.status_counts.at("converged"), 2);
  EXPECT_EQ(sn.status_counts.at("timeout"), 1);

  // S-N PID: one run, no spread
  const CellStats& snp = CellOf(r, "S-N", "pid");
  EXPECT_EQ(snp.n, 1);
  EXPECT_DOUBLE_EQ(snp.convergence_rate, 1.0);
  EXPECT_DOUBLE_EQ(snp.final_error_mm.mean, 0.8);
  EXPECT_TRUE(std::isnan(snp.final_error_mm.std));

  // L-F PID: the crashed run counts in n and the rate, not in the error statistics
  const CellStats& lfp = CellOf(r, "L-F", "pid");
  EXPECT_EQ(lfp.n, 2);
  EXPECT_EQ(lfp.ran, 1);
  EXPECT_EQ(lfp.converged, 0);
  EXPECT_DOUBLE_EQ(lfp.convergence_rate, 0.0);
  EXPECT_DOUBLE_EQ(lfp.final_error_mm.mean, 30.0);
  EXPECT_EQ(lfp.final_error_mm.n, 1);
  EXPECT_EQ(lfp.time_to_1mm_s.n, 0);
  EXPECT_EQ(lfp.status_counts.at("crashed"), 1);
  EXPECT_EQ(lfp.status_counts.at("diverged"), 1);

  // Fig. 7 runs are not in Table I: L-F PA holds only its force-limit run
  const CellStats& lfa = CellOf(r, "L-F", "pa");
  EXPECT_EQ(lfa.n, 1);
  EXPECT_EQ(lfa.status_counts.at("force_limit"), 1);
  // cells never run are there with n = 0
  EXPECT_EQ(CellOf(r, "L-N", "jacobian").n, 0);
  EXPECT_TRUE(std::isnan(CellOf(r, "L-N", "jacobian").convergence_rate));

  // status breakdown over all runs
  EXPECT_EQ(r.status_counts.at("converged"), 4);
  EXPECT_EQ(r.status_counts.at("timeout"), 1);
  EXPECT_EQ(r.status_counts.at("diverged"), 1);
  EXPECT_EQ(r.status_counts.at("force_limit"), 1);
  EXPECT_EQ(r.status_counts.at("unstable"), 1);
  EXPECT_EQ(r.status_counts.at("crashed"), 1);
  EXPECT_EQ(r.versions, std::vector<std::string>{"0.1.0+test"});
}

TEST_F(ReportTest, Fig7RowsInThePapersOrder) {
  const Report r = ComputeReport(CollectRuns(MakeSweep().string()));
  ASSERT_EQ(r.fig7.size(), 5u);  // the paper's five, whether run or not
  EXPECT_EQ(r.fig7[0].fig7_config, "pid");
  EXPECT_EQ(r.fig7[0].n, 0);
  EXPECT_EQ(r.fig7[1].fig7_config, "pa");
  EXPECT_EQ(r.fig7[1].converged, 1);
  EXPECT_DOUBLE_EQ(r.fig7[1].final_error_mm.mean, 0.6);
  EXPECT_DOUBLE_EQ(r.fig7[1].time_to_1mm_s.mean, 14.0);
  EXPECT_EQ(r.fig7[3].fig7_config, "pa-6k");
  EXPECT_EQ(r.fig7[3].n, 1);
  EXPECT_EQ(r.fig7[3].ran, 0);  // refused as unstable: no frames, no error statistics
  EXPECT_EQ(r.fig7[3].final_error_mm.n, 0);
  EXPECT_EQ(r.fig7[4].fig7_config, "pa-2059");
}

TEST_F(ReportTest, MarkdownHasTableIBesideThePaperAndIsDeterministic) {
  const fs::path d = MakeSweep();
  const Report r = ComputeReport(CollectRuns(d.string()));
  MarkdownContext ctx;
  ctx.command = "softservo report sweep";
  ctx.plots = {"plots/error_vs_time.png"};
  const std::string md = ReportMarkdown(r, ctx);
  EXPECT_EQ(md, ReportMarkdown(ComputeReport(CollectRuns(d.string())), ctx));
  EXPECT_THAT(md, HasSubstr("`softservo report sweep`"));
  EXPECT_THAT(md, HasSubstr("`0.1.0+test`"));
  // S-N PA row: n, rate, Wilson's 95 % interval of 2/3 (0.208–0.938), the final average
  // error from the time series (summaries without the key; two frames, both in the last
  // 2 s: (10 + 0.5) / 2, (10 + 0.7) / 2, (10 + 1.5) / 2 = 5.25, 5.35, 5.75: 5.45 ± sqrt(0.07)),
  // no true column there: "–", 3.0 ± 1.0 N, max 4.0, 9.0 ± 1.4 s, 2/3 reached; paper 0.7, 2; differs
  EXPECT_THAT(md, HasSubstr("| S-N | PA | 3 | 2/3 (67 %) | 21–94 % | 5.45 ± 0.26 | – | 3.0 ± 1.0 | 4.0 | 9.0 ± 1.4 | "
                            "2/3 | 0.7 | 2 | differs: 2/3 converged (< 8/9), ‖ē‖ 5.45 > 0.7 mm "
                            "(docs/findings.md#table1) |"));
  // the by-labels table keeps the loop's final error (measured 0.90 ± 0.53, true 1.00 ± 0.53) -- not here,
  // these runs have no other label; a cell without the truth's error: "–"
  EXPECT_THAT(md, HasSubstr("| S-N | PID | 1 | 1/1 (100 %) | 21–100 % | 5.50 | – | 4.0 |"));
  // L-F PID: 0 of 1 converged where the paper's diverged: agrees
  EXPECT_THAT(md, HasSubstr("agrees: none converged (the paper's diverged) |"));
  // L-F PA's only run stopped at the force limit: it ran; a cell whose runs have no results yet says so
  EXPECT_THAT(md, HasSubstr("| 1.1 | 13 | differs: 0/1 converged (< 8/9), ‖ē‖ 5.50 > 1.1 mm"));
  // cells without runs are left out (a quick start that runs one case shows only its rows)
  EXPECT_THAT(md, Not(HasSubstr("| S-F | PID |")));
  EXPECT_THAT(md, Not(HasSubstr("| L-N | Jacobian (model-free) |")));
  EXPECT_THAT(md, HasSubstr("## Fig. 7"));
  EXPECT_THAT(md, HasSubstr("the system failed in a local minimum"));
  // failed runs with their reasons
  EXPECT_THAT(md, HasSubstr("| L-F-pid-s1 | L-F | PID | diverged | 30.00 | – | 35.0 | error grew |"));
  EXPECT_THAT(md, HasSubstr("| L-F-pid-s2 | L-F | PID | crashed | – | – | – | no summary.json; runs.csv says crashed (exit signal 9) |"));
  EXPECT_THAT(md, HasSubstr("![error_vs_time](plots/error_vs_time.png)"));
  EXPECT_THAT(md, Not(HasSubstr(root_.string())));  // no absolute paths
  const nlohmann::json j = ReportJson(r, ctx);
  EXPECT_EQ(j["table1"][0]["case"], "S-N");
  EXPECT_EQ(j["table1"][0]["controller"], "pa");
  EXPECT_NEAR(j["table1"][0]["final_error_mm"]["std"].get<double>(), std::sqrt(0.28), 1e-12);
  EXPECT_NEAR(j["table1"][0]["final_true_error_mm"]["mean"].get<double>(), 1.0, 1e-12);
  EXPECT_EQ(j["table1"][0]["final_true_error_mm"]["n"], 3);
  EXPECT_EQ(j["table1"][0]["paper"]["max_force_text"], "2");
  EXPECT_TRUE(j["table1"][2]["final_error_mm"]["mean"].is_null());  // S-N Jacobian: no runs
  EXPECT_FALSE(j["table1"][2].contains("against_paper"));
  EXPECT_NEAR(j["table1"][0]["final_average_error_mm"]["mean"].get<double>(), 5.45, 1e-12);
  EXPECT_NEAR(j["table1"][0]["converged_interval_95"][0].get<double>(), 0.20765, 1e-4);
  EXPECT_NEAR(j["table1"][0]["converged_interval_95"][1].get<double>(), 0.93851, 1e-4);
  EXPECT_EQ(j["table1"][0]["controller_type"], "pa");
}

TEST_F(ReportTest, AgainstThePaperCellByCell) {
  // S-F with a controller label beside the paper's ("pa-paper"): the paper's PA entry by
  // config.json's /controller/type; the final average error from the summary's key (the
  // time series, whose last 2 s average 5.5, is not read then)
  const fs::path d = root_ / "against";
  auto summary = [](const std::string& status, double average_mm) {
    return "{\"status\": \"" + status + "\", \"final_error_mm\": 0.4, \"max_force_n\": 3.0, \"time_to_1mm_s\": " +
           std::string(status == "converged" ? "5.0" : "null") + ", \"frames\": 300, \"final_average_error_mm\": " +
           std::to_string(average_mm) + ", \"final_average_true_error_mm\": 0.6}\n";
  };
  for (int s = 1; s <= 9; ++s) {
    const std::string id = "pa-paper-s" + std::to_string(s);
    Write(d / "runs" / id / "run.json", RunJson(id, "S-F", "pa-paper"));
    Write(d / "runs" / id / "config.json", "{\"controller\": {\"type\": \"pa\"}}");
    Write(d / "runs" / id / "summary.json", summary(s == 9 ? "timeout" : "converged", 0.5));
    Write(d / "runs" / id / "timeseries.csv", Timeseries(1.0, 3.0));
  }
  // the PID converges where the paper's diverged
  Write(d / "runs" / "pid" / "run.json", RunJson("pid", "S-F", "pid"));
  Write(d / "runs" / "pid" / "summary.json", summary("converged", 0.8));
  // L-N PA: 9 of 9 converged but above the paper's 0.9 mm
  for (int s = 1; s <= 9; ++s) {
    const std::string id = "ln-s" + std::to_string(s);
    Write(d / "runs" / id / "run.json", RunJson(id, "L-N", "pa"));
    Write(d / "runs" / id / "summary.json", summary("converged", 1.2));
  }
  // L-F PA not run yet (run.json only, as a sweep leaves a pending run)
  Write(d / "runs" / "lf" / "run.json", RunJson("lf", "L-F", "pa"));
  const Report r = ComputeReport(CollectRuns(d.string()));
  const CellStats& sf = CellOf(r, "S-F", "pa-paper");
  EXPECT_EQ(sf.controller_type, "pa");
  EXPECT_EQ(sf.converged, 8);
  EXPECT_DOUBLE_EQ(sf.final_average_error_mm.mean, 0.5);
  EXPECT_DOUBLE_EQ(sf.final_average_true_error_mm.mean, 0.6);
  MarkdownContext ctx;
  ctx.command = "softservo report against";
  const std::string md = ReportMarkdown(r, ctx);
  EXPECT_THAT(md, HasSubstr("| S-F | pa-paper | 9 | 8/9 (89 %) | 57–98 % | 0.50 ± 0.00 | 0.60 ± 0.00 |"));
  EXPECT_THAT(md, HasSubstr("| 0.9 | 5 | agrees: 8/9 converged, ‖ē‖ 0.50 ≤ 0.9 mm |"));
  EXPECT_THAT(md, HasSubstr("| Diverged | > 33 | differs: 1/1 converged where the paper's diverged "
                            "(docs/findings.md#table1) |"));
  EXPECT_THAT(md, HasSubstr("| 0.9 | 10 | differs: ‖ē‖ 1.20 > 0.9 mm (docs/findings.md#table1) |"));
  EXPECT_THAT(md, HasSubstr("| 1.1 | 13 | no run has results yet |"));
}

TEST_F(ReportTest, StallMarginOverTheConvergedRuns) {
  const fs::path d = root_ / "stall";
  const std::string config = "{\"controller\": {\"type\": \"pa\"}, \"loop\": {\"band_mm\": 1.0, \"stall_time_s\": 10.0}}";
  // replayed from the time series: 20 mm, then 19 mm for 1.5 s (5 %: no progress), 10 mm at t = 2 (progress)
  Write(d / "a" / "run.json", RunJson("a", "L-F", "pa"));
  Write(d / "a" / "config.json", config);
  Write(d / "a" / "summary.json", Summary("converged", 0.5, 3.0, "5.0", 7));
  Write(d / "a" / "timeseries.csv",
        "t_s,err_norm_mm,sensing_valid\n0,20,1\n0.5,19,1\n1,19,0\n1.5,19,1\n2,10,1\n2.5,0.5,1\n3,0.5,1\n");
  // from the summary's key: 2.5 s of 10 s, the smallest margin
  Write(d / "b" / "run.json", RunJson("b", "L-F", "pa"));
  Write(d / "b" / "config.json", config);
  Write(d / "b" / "summary.json",
        "{\"status\": \"converged\", \"final_error_mm\": 0.4, \"max_force_n\": 3.0, \"time_to_1mm_s\": 5.0, "
        "\"frames\": 300, \"longest_no_progress_s\": 2.5}\n");
  // a run that did not converge is not in the margin
  Write(d / "c" / "run.json", RunJson("c", "L-F", "pa"));
  Write(d / "c" / "config.json", config);
  Write(d / "c" / "summary.json",
        "{\"status\": \"timeout\", \"final_error_mm\": 4.0, \"max_force_n\": 3.0, \"time_to_1mm_s\": null, "
        "\"frames\": 300, \"longest_no_progress_s\": 9.0}\n");
  const Report r = ComputeReport(CollectRuns(d.string()));
  std::map<std::string, const RunRecord*> by;
  for (const auto& run : r.set.runs) by[run.run_id] = &run;
  EXPECT_DOUBLE_EQ(by.at("a")->longest_no_progress_s, 1.5);
  EXPECT_DOUBLE_EQ(by.at("a")->stall_time_s, 10.0);
  EXPECT_DOUBLE_EQ(StallMargin(*by.at("a")), 10.0 / 1.5);
  EXPECT_EQ(r.stall_margin_runs, 2);
  EXPECT_DOUBLE_EQ(r.min_stall_margin, 4.0);
  EXPECT_EQ(r.min_stall_margin_run, "b");
  const CellStats& lf = CellOf(r, "L-F", "pa");
  EXPECT_EQ(lf.converged_longest_no_progress_s.n, 2);
  EXPECT_DOUBLE_EQ(lf.converged_longest_no_progress_s.max, 2.5);
  EXPECT_DOUBLE_EQ(lf.min_stall_margin, 4.0);
  MarkdownContext ctx;
  ctx.command = "softservo report stall";
  const std::string md = ReportMarkdown(r, ctx);
  EXPECT_THAT(md, HasSubstr("**Smallest margin: 4.0×** (b: 2.50 s of 10.0 s)"));
  EXPECT_THAT(md, HasSubstr("| L-F | PA | 2 | 2.00 ± 0.71 | 2.50 | 4.0× | b |"));
  EXPECT_DOUBLE_EQ(ReportJson(r, ctx)["stall_margin"]["min"].get<double>(), 4.0);
}

TEST_F(ReportTest, WithoutRunJsonLabelsComeFromConfigAndNames) {
  // a folder of run folders as `softservo run` leaves them (e.g. results/quickstart)
  const fs::path d = root_ / "quick";
  Write(d / "L-F-pa" / "config.json", "{\"name\": \"L-F-pa\", \"controller\": {\"type\": \"pa\"}}");
  Write(d / "L-F-pa" / "summary.json", Summary("timeout", 5.96, 17.4, "null", 900));
  Write(d / "L-F-pa" / "timeseries.csv", Timeseries(5.96, 17.4));
  Write(d / "L-F-pid" / "config.json", "{\"name\": \"L-F-pid\", \"controller\": {\"type\": \"pid\"}}");
  Write(d / "L-F-pid" / "summary.json", Summary("timeout", 10.3, 18.8, "null", 900));
  // the case from the scenario name when the folder does not say it
  Write(d / "run3" / "config.json", "{\"name\": \"S-F-jacobian\", \"controller\": {\"type\": \"jacobian\"}}");
  Write(d / "run3" / "summary.json", Summary("timeout", 40.0, 9.0, "null", 900));
  // neither: case unknown
  Write(d / "mystery" / "config.json", "{\"name\": \"custom\", \"controller\": {\"type\": \"pid\"}}");
  Write(d / "mystery" / "summary.json", Summary("converged", 0.9, 3.0, "5.0", 900));
  // a Fig. 7 scenario without labels
  Write(d / "f7" / "config.json", "{\"name\": \"fig7-pa-2059\", \"controller\": {\"type\": \"pa\"}}");
  Write(d / "f7" / "summary.json", Summary("timeout", 46.0, 40.0, "null", 900));

  const RunSet set = CollectRuns(d.string());
  EXPECT_EQ(set.layout, "folder of runs");
  ASSERT_EQ(set.runs.size(), 5u);
  std::map<std::string, const RunRecord*> by;
  for (const auto& r : set.runs) by[r.key] = &r;
  EXPECT_EQ(by.at("L-F-pa")->case_name, "L-F");
  EXPECT_EQ(by.at("L-F-pa")->controller, "pa");
  EXPECT_FALSE(by.at("L-F-pa")->labels_from_run_json);
  EXPECT_TRUE(by.at("L-F-pa")->has_timeseries);
  EXPECT_EQ(by.at("L-F-pid")->controller, "pid");
  EXPECT_FALSE(by.at("L-F-pid")->has_timeseries);
  EXPECT_EQ(by.at("run3")->case_name, "S-F");
  EXPECT_EQ(by.at("run3")->controller, "jacobian");
  EXPECT_EQ(by.at("mystery")->case_name, "unknown");
  EXPECT_EQ(by.at("f7")->fig7_config, "pa-2059");
  EXPECT_EQ(by.at("f7")->case_name, "L-F");

  const Report r = ComputeReport(set);
  const CellStats& unknown = CellOf(r, "unknown", "pid");
  EXPECT_EQ(unknown.n, 1);
  EXPECT_EQ(CellOf(r, "L-F", "pa").n, 1);  // the Fig. 7 run stays out of Table I
  EXPECT_EQ(r.table1.size(), 15u);        // the 12 of the paper's grid + unknown x 3 controllers
}

// Which sensing each table used: config.json's /sensing, counted per cell and said above
// each table (a run without it: "unknown").
TEST_F(ReportTest, EachTableSaysWhichSensingItsRunsUsed) {
  const fs::path d = root_ / "sensing";
  auto run = [&](const std::string& name, const std::string& sensing) {
    const std::string config = "{\"name\": \"" + name + "\", \"controller\": {\"type\": \"pa\"}" +
                               (sensing.empty() ? "" : ", \"sensing\": \"" + sensing + "\"") + "}";
    Write(d / name / "config.json", config);
    Write(d / name / "summary.json", Summary("converged", 0.6, 5.0, "10.0", 300));
  };
  run("S-N-pa-a", "oracle");
  run("S-N-pa-b", "oracle_visible");
  run("L-F-pa", "oracle_visible");
  run("fig7-pa", "camera");
  run("S-F-pa", "");
  const Report r = ComputeReport(CollectRuns(d.string()));
  EXPECT_EQ(CellOf(r, "S-N", "pa").sensing_counts, (std::map<std::string, int>{{"oracle", 1}, {"oracle_visible", 1}}));
  EXPECT_EQ(CellOf(r, "S-F", "pa").sensing_counts, (std::map<std::string, int>{{"unknown", 1}}));
  MarkdownContext ctx;
  ctx.command = "softservo report sensing";
  const std::string md = ReportMarkdown(r, ctx);
  EXPECT_THAT(md, HasSubstr("## Table I reproduced\n\nPer case and controller, all runs of the cell pooled (seeds, "
                            "manipulated points and any other label); Fig. 7 runs are not included.\n\nSensing "
                            "(`/sensing`): `oracle` 1 run, `oracle_visible` 2 runs, `unknown` 1 run (oracle:"));
  EXPECT_THAT(md, HasSubstr("in the last column.\n\nSensing (`/sensing`): `camera` 1 run (oracle:"));
  EXPECT_EQ(ReportJson(r, ctx)["table1"][0]["sensing_counts"]["oracle_visible"], 1);
}

TEST_F(ReportTest, SingleRunFolder) {
  const fs::path d = root_ / "S-N-pa";
  Write(d / "config.json", "{\"name\": \"S-N-pa\", \"controller\": {\"type\": \"pa\"}}");
  Write(d / "summary.json", Summary("converged", 0.69, 6.3, "28.6", 900));
  const Report r = ComputeReport(CollectRuns(d.string()));
  EXPECT_EQ(r.set.layout, "single run");
  ASSERT_EQ(r.set.runs.size(), 1u);
  EXPECT_EQ(r.set.runs[0].key, ".");
  EXPECT_EQ(r.set.runs[0].run_id, "S-N-pa");
  EXPECT_EQ(CellOf(r, "S-N", "pa").converged, 1);
  EXPECT_DOUBLE_EQ(CellOf(r, "S-N", "pa").time_to_1mm_s.mean, 28.6);
}

TEST_F(ReportTest, EmptyFolderIsAClearErrorAndExitCode2) {
  const fs::path d = root_ / "empty";
  fs::create_directories(d / "sub");
  try {
    CollectRuns(d.string());
    FAIL() << "expected ReportError";
  } catch (const ReportError& e) {
    EXPECT_THAT(e.what(), HasSubstr(d.string() + ": no run found"));
    EXPECT_THAT(e.what(), HasSubstr("summary.json or run.json"));
  }
  ReportOptions o;
  o.dir = d.string();
  o.no_plots = true;
  o.quiet = true;
  EXPECT_EQ(RunReport(o), 2);
  EXPECT_FALSE(fs::exists(d / "report.md"));
  o.dir = (root_ / "does-not-exist").string();
  EXPECT_EQ(RunReport(o), 2);
  EXPECT_THROW(CollectRuns(o.dir), ReportError);
}

TEST_F(ReportTest, CorruptSummaryIsReportedWithItsPathAndSkipped) {
  const fs::path d = MakeSweep();
  Write(d / "runs" / "S-N-pa-bad" / "run.json", RunJson("S-N-pa-bad", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-bad" / "summary.json", "{\"status\": \"converged\", \"final_error_mm\": ");
  Write(d / "runs" / "S-N-pa-typed" / "summary.json",
        "{\"status\": \"converged\", \"final_error_mm\": \"0.5\", \"max_force_n\": 1, \"time_to_1mm_s\": null, "
        "\"frames\": 3}");
  const RunSet set = CollectRuns(d.string());
  ASSERT_EQ(set.problems.size(), 2u);
  EXPECT_EQ(set.problems[0].path, "runs/S-N-pa-bad/summary.json");
  EXPECT_THAT(set.problems[0].message, HasSubstr("invalid JSON"));
  EXPECT_EQ(set.problems[1].path, "runs/S-N-pa-typed/summary.json");
  EXPECT_THAT(set.problems[1].message, HasSubstr("final_error_mm: expected a finite number, got \"0.5\""));
  EXPECT_THAT(set.problems[1].message, HasSubstr("run skipped"));
  // skipped: the S-N PA cell is as without them
  const Report r = ComputeReport(set);
  EXPECT_EQ(CellOf(r, "S-N", "pa").n, 3);
  const std::string md = ReportMarkdown(r, {"softservo report sweep", {}, "--no-plots"});
  EXPECT_THAT(md, HasSubstr("- `runs/S-N-pa-bad/summary.json`: invalid JSON"));
  EXPECT_THAT(md, HasSubstr("2 files could not be used"));

  // the command: skipped with a warning (exit 0), or refused with --strict (exit 2, nothing written)
  ReportOptions o;
  o.dir = d.string();
  o.no_plots = true;
  o.quiet = true;
  o.strict = true;
  EXPECT_EQ(RunReport(o), 2);
  EXPECT_FALSE(fs::exists(d / "report.md"));
  o.strict = false;
  EXPECT_EQ(RunReport(o), 0);
  EXPECT_THAT(Read(d / "report.md"), HasSubstr("runs/S-N-pa-bad/summary.json"));
  const nlohmann::json j = nlohmann::json::parse(Read(d / "report.json"));
  EXPECT_EQ(j["problems"].size(), 2u);
  EXPECT_EQ(j["num_runs"], 9);
}

TEST_F(ReportTest, SummaryOfARunThatNeverRanMayLackResults) {
  // a record the sweep writes for a crashed run: status and reason only -> counted, no numbers
  const fs::path d = root_ / "sweep";
  Write(d / "runs" / "S-N-pa-s1" / "run.json", RunJson("S-N-pa-s1", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s1" / "summary.json", "{\"status\": \"crashed\", \"reason\": \"killed by signal 9\"}");
  // ... and as docs/sweep.md gives it: the result keys null
  Write(d / "runs" / "S-N-pa-s4" / "run.json", RunJson("S-N-pa-s4", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s4" / "summary.json",
        "{\"status\": \"killed\", \"reason\": \"softservo run was ended by signal SIGKILL (9)\", \"written_by\": "
        "\"softservo sweep\", \"exit_code\": null, \"signal\": 9, \"final_error_mm\": null, \"time_to_1mm_s\": null, "
        "\"max_force_n\": null, \"frames\": null, \"seed\": 4, \"config_sha256\": \"abc\", \"version\": \"v\"}");
  Write(d / "runs" / "S-N-pa-s2" / "run.json", RunJson("S-N-pa-s2", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s2" / "summary.json", Summary("converged", 0.4, 2.5, "6.0", 300));
  // but a run whose loop ran must have its results
  Write(d / "runs" / "S-N-pa-s3" / "summary.json", "{\"status\": \"timeout\", \"frames\": 900}");
  const RunSet set = CollectRuns(d.string());
  ASSERT_EQ(set.problems.size(), 1u);
  EXPECT_EQ(set.problems[0].path, "runs/S-N-pa-s3/summary.json");
  EXPECT_THAT(set.problems[0].message, HasSubstr("final_error_mm: missing (status timeout needs it)"));
  const Report r = ComputeReport(set);
  const CellStats& sn = CellOf(r, "S-N", "pa");
  EXPECT_EQ(sn.n, 3);
  EXPECT_EQ(sn.ran, 1);
  EXPECT_DOUBLE_EQ(sn.convergence_rate, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(sn.final_error_mm.mean, 0.4);
  EXPECT_EQ(sn.status_counts.at("crashed"), 1);
  EXPECT_EQ(sn.status_counts.at("killed"), 1);
  EXPECT_THAT(ReportMarkdown(r, {"softservo report sweep", {}, ""}),
              HasSubstr("| S-N-pa-s1 | S-N | PA | crashed | – | – | – | killed by signal 9 |"));
}

TEST_F(ReportTest, SummaryOfAnotherConfigurationThanSweepJsonIsPending) {
  const fs::path d = root_ / "sweep";
  Write(d / "runs" / "S-N-pa-s1" / "run.json", RunJson("S-N-pa-s1", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s1" / "summary.json", Summary("converged", 0.5, 2.0, "8.0", 300));  // sha "abc"
  Write(d / "runs" / "S-N-pa-s2" / "run.json", RunJson("S-N-pa-s2", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s2" / "summary.json", Summary("converged", 0.7, 3.0, "9.0", 300));
  Write(d / "sweep.json",
        "{\"runs\": [{\"run_id\": \"S-N-pa-s1\", \"config_sha256\": \"abc\"}, "
        "{\"run_id\": \"S-N-pa-s2\", \"config_sha256\": \"0123456789abcdef\"}]}");
  const Report r = ComputeReport(CollectRuns(d.string()));
  const CellStats& sn = CellOf(r, "S-N", "pa");
  // the stale run is pending: set aside, not a failed run of the cell
  EXPECT_EQ(sn.n, 1);
  EXPECT_EQ(sn.ran, 1);
  EXPECT_EQ(sn.converged, 1);
  EXPECT_DOUBLE_EQ(sn.final_error_mm.mean, 0.5);
  EXPECT_EQ(sn.status_counts.count("pending"), 0u);
  EXPECT_THAT(r.set.pending, ElementsAre("S-N-pa-s2"));
  EXPECT_THAT(ReportMarkdown(r, {"softservo report sweep", {}, ""}),
              HasSubstr("from 1 run (sweep); 1 more pending (not run yet, or a summary of another configuration): "
                        "not counted anywhere below."));
  EXPECT_EQ(ReportJson(r, {"softservo report sweep", {}, ""})["pending_runs"], 1);
}

// A sweep in progress: runs.csv's pending rows (no folder, or a folder without a summary)
// are not failures of their cells, and a sweep where nothing has finished says so.
TEST_F(ReportTest, ASweepInProgressCountsOnlyTheRunsThatFinished) {
  const fs::path d = root_ / "sweep";
  Write(d / "runs" / "S-N-pa-s1" / "run.json", RunJson("S-N-pa-s1", "S-N", "pa"));
  Write(d / "runs" / "S-N-pa-s1" / "summary.json", Summary("converged", 0.5, 2.0, "8.0", 300));
  Write(d / "runs" / "S-N-pa-s2" / "run.json", RunJson("S-N-pa-s2", "S-N", "pa"));  // interrupted: no summary
  Write(d / "runs.csv",
        "run_id,case,status,final_error_mm,exit\n"
        "S-N-pa-s1,S-N,converged,0.5,0\n"
        "S-N-pa-s2,S-N,pending,,\n"
        "S-N-pa-s3,S-N,pending,,\n");
  const Report r = ComputeReport(CollectRuns(d.string()));
  const CellStats& sn = CellOf(r, "S-N", "pa");
  EXPECT_EQ(sn.n, 1);
  EXPECT_EQ(sn.converged, 1);
  EXPECT_EQ(r.set.runs.size(), 1u);
  EXPECT_THAT(r.set.pending, UnorderedElementsAre("S-N-pa-s2", "S-N-pa-s3"));
  for (const auto& row : r.table1)
    EXPECT_NE(row.controller, "unknown") << "a pending row of runs.csv became a cell of its own";
  // a crashed run is a run that ran: it stays in its cell
  Write(d / "runs.csv",
        "run_id,case,status,final_error_mm,exit\n"
        "S-N-pa-s1,S-N,converged,0.5,0\n"
        "S-N-pa-s2,S-N,crashed,,134\n"
        "S-N-pa-s3,S-N,pending,,\n");
  const Report r2 = ComputeReport(CollectRuns(d.string()));
  EXPECT_EQ(CellOf(r2, "S-N", "pa").n, 2);
  EXPECT_THAT(r2.set.pending, ElementsAre("S-N-pa-s3"));
  // nothing finished yet
  const fs::path e = root_ / "fresh";
  Write(e / "runs.csv", "run_id,case,status,final_error_mm,exit\nS-N-pa-s1,S-N,pending,,\n");
  try {
    CollectRuns(e.string());
    ADD_FAILURE() << "a sweep with no finished run gave a report";
  } catch (const ReportError& err) {
    EXPECT_THAT(err.what(), HasSubstr("no run has finished yet (1 pending"));
  }
}

TEST_F(ReportTest, OtherLabelsSplitTheCellsInASecondTable) {
  const fs::path d = root_ / "sweep";
  auto run = [&](const std::string& id, const std::string& manip, double final_mm) {
    Write(d / "runs" / id / "run.json", RunJson(id, "L-N", "pa", ", \"manip\": \"" + manip + "\""));
    Write(d / "runs" / id / "summary.json", Summary("converged", final_mm, 5.0, "10.0", 300));
  };
  run("L-N_m1_pa_s1", "m1", 0.2);
  run("L-N_m1_pa_s2", "m1", 0.4);
  run("L-N_m2_pa_s1", "m2", 0.9);
  const Report r = ComputeReport(CollectRuns(d.string()));
  EXPECT_NEAR(CellOf(r, "L-N", "pa").final_error_mm.mean, 0.5, 1e-12);  // pooled: (0.2 + 0.4 + 0.9) / 3
  std::vector<const CellStats*> ln;
  for (const auto& c : r.table1_by_variant)
    if (c.case_name == "L-N" && c.controller == "pa") ln.push_back(&c);
  ASSERT_EQ(ln.size(), 2u);
  EXPECT_EQ(ln[0]->variant, "manip=m1");
  EXPECT_EQ(ln[0]->n, 2);
  EXPECT_NEAR(ln[0]->final_error_mm.mean, 0.3, 1e-12);
  EXPECT_EQ(ln[1]->variant, "manip=m2");
  EXPECT_DOUBLE_EQ(ln[1]->final_error_mm.mean, 0.9);
  EXPECT_THAT(ReportMarkdown(r, {"softservo report sweep", {}, ""}),
              HasSubstr("| L-N | PA | manip=m1 | 2 | 2/2 (100 %) | 0.30 ± 0.14 |"));
}

TEST_F(ReportTest, CommandWritesReportWithoutPlotsWhenAsked) {
  const fs::path d = MakeSweep();
  ReportOptions o;
  o.dir = d.string();
  o.out = (root_ / "out").string();
  o.no_plots = true;
  o.quiet = true;
  ASSERT_EQ(RunReport(o), 0);
  const std::string md = Read(root_ / "out" / "report.md");
  EXPECT_THAT(md, HasSubstr("No plots: --no-plots."));
  EXPECT_FALSE(fs::exists(root_ / "out" / "plots"));
  EXPECT_TRUE(fs::exists(root_ / "out" / "report.json"));
  ASSERT_EQ(RunReport(o), 0);  // rerun: same bytes
  EXPECT_EQ(Read(root_ / "out" / "report.md"), md);
}

TEST_F(ReportTest, MissingPlotScriptIsExit3WithTheReportSayingSo) {
  const fs::path d = MakeSweep();
  ReportOptions o;
  o.dir = d.string();
  o.quiet = true;
  o.plot_script = (root_ / "no_such_script.py").string();
  EXPECT_EQ(RunReport(o), 3);
  const std::string md = Read(d / "report.md");
  EXPECT_THAT(md, HasSubstr("No plots: the plotting script " + o.plot_script + " is missing."));
  EXPECT_TRUE(fs::exists(d / "plots" / "plots.json"));  // the manifest, to draw them later
}

TEST_F(ReportTest, PlotManifestListsRunsWithTimeSeries) {
  const fs::path d = MakeSweep();
  const Report r = ComputeReport(CollectRuns(d.string()));
  const nlohmann::json m = PlotManifest(r, (d / "plots").string(), (d / "plots").string());
  ASSERT_EQ(m["plots"].size(), 3u);  // error and force by case, Fig. 7
  EXPECT_EQ(m["dpi"], 150);
  const auto& err = m["plots"][0];
  EXPECT_EQ(err["file"], "error_vs_time.png");
  ASSERT_EQ(err["panels"].size(), 2u);  // S-N and L-F have runs
  EXPECT_THAT(err["panels"][0]["title"].get<std::string>(), HasSubstr("S-N"));
  EXPECT_EQ(err["panels"][0]["series"].size(), 4u);  // 3 PA + 1 PID
  EXPECT_EQ(err["panels"][0]["series"][0]["path"], "../runs/S-N-pa-s1");
  EXPECT_EQ(err["panels"][1]["series"].size(), 2u);  // L-F PID s1 and PA; the crashed PID run has no series
  const auto& fig7 = m["plots"][2];
  EXPECT_EQ(fig7["kind"], "fig7");
  ASSERT_EQ(fig7["curves"].size(), 5u);
  EXPECT_EQ(fig7["curves"][1]["color"], "blue");
  EXPECT_EQ(fig7["curves"][1]["paths"].size(), 1u);
  EXPECT_EQ(fig7["curves"][3]["paths"].size(), 0u);
  EXPECT_THAT(fig7["curves"][3]["note"].get<std::string>(), HasSubstr("unstable"));
}

// A controller label beyond pa / pid / jacobian (a variant such as "pa-dls") gets a group
// of its own in the plots, with its name in the legend, not the grey "other controller".
TEST_F(ReportTest, PlotManifestGivesAVariantControllerItsOwnGroup) {
  const fs::path d = MakeSweep();
  const fs::path f = d / "runs" / "S-N-pa-dls-s1";
  fs::create_directories(f);
  Write(f / "run.json", RunJson("S-N-pa-dls-s1", "S-N", "pa-dls"));
  Write(f / "summary.json", Summary("converged", 0.6, 2.5, "9.0", 300));
  Write(f / "timeseries.csv", Timeseries(0.6, 2.5));
  const Report r = ComputeReport(CollectRuns(d.string()));
  const nlohmann::json m = PlotManifest(r, (d / "plots").string(), (d / "plots").string());
  ASSERT_TRUE(m["groups"].contains("pa-dls"));
  EXPECT_EQ(m["groups"]["pa-dls"]["label"], "pa-dls");
  EXPECT_NE(m["groups"]["pa-dls"]["color"], m["groups"]["other"]["color"]);
  const std::vector<std::string> order = m["group_order"];
  EXPECT_EQ(order, (std::vector<std::string>{"pa", "pid", "jacobian", "pa-dls", "other"}));
  int dls = 0;
  for (const auto& s : m["plots"][0]["panels"][0]["series"]) dls += s["group"] == "pa-dls";
  EXPECT_EQ(dls, 1);
}

// The plans beside the outcomes (docs/report.md#prediction): a tiny sweep whose summaries
// carry `run --plan`'s plan; the confusion table per controller counted by hand, a run
// without a plan left out, an ill-typed plan reported and its run counted without it.
TEST_F(ReportTest, PredictionBesideOutcomeCountsTheConfusionTable) {
  const fs::path d = root_ / "planned";
  auto run = [&](const std::string& id, const std::string& ctl, const std::string& summary, const std::string& plan) {
    Write(d / "runs" / id / "run.json", RunJson(id, "L-F", ctl));
    std::string s = summary;
    if (!plan.empty()) s.insert(s.rfind('}'), ", \"plan\": " + plan);
    Write(d / "runs" / id / "summary.json", s);
  };
  auto plan = [](bool feasible, double residual_mm, double force_n, const std::string& binding) {
    std::ostringstream p;
    p << "{\"feasible\": " << (feasible ? "true" : "false") << ", \"converged\": true, \"predicted_residual_mm\": "
      << residual_mm << ", \"tool_force_norm_n\": " << force_n << ", \"binding\": [" << binding
      << "], \"reason\": \"why\"}";
    return p.str();
  };
  // PA: predicted feasible -> 2 converged, 1 timeout; infeasible -> 1 force_limit, 1 converged, 1 refused
  run("a1", "pa", Summary("converged", 0.5, 10.0, "8.0", 300), plan(true, 0.01, 9.5, ""));
  run("a2", "pa", Summary("converged", 0.6, 11.0, "9.0", 300), plan(true, 0.02, 10.5, ""));
  run("a3", "pa", Summary("timeout", 3.0, 12.0, "null", 900), plan(true, 0.5, 11.0, ""));
  run("a4", "pa", Summary("force_limit", 9.0, 40.2, "null", 200), plan(false, 8.25, 40.0, "\"force_limit\""));
  run("a5", "pa", Summary("converged", 0.9, 20.0, "12.0", 400), plan(false, 1.5, 20.0, "\"floor\""));
  run("a6", "pa",
      "{\"status\": \"refused\", \"reason\": \"refused: the plan predicts the task infeasible\", \"frames\": 0, "
      "\"final_error_mm\": 0, \"max_force_n\": 0, \"time_to_1mm_s\": null}",
      plan(false, 30.0, 40.0, "\"force_limit\", \"floor\""));
  // PID: one predicted feasible that diverged
  run("b1", "pid", Summary("diverged", 40.0, 30.0, "null", 100), plan(true, 0.1, 5.0, ""));
  // no plan: not in the table; an ill-typed plan: a problem, the run counted without it
  run("c1", "pa", Summary("converged", 0.5, 10.0, "8.0", 300), "");
  run("c2", "pa", Summary("converged", 0.5, 10.0, "8.0", 300), "\"yes\"");
  const RunSet set = CollectRuns(d.string());
  ASSERT_EQ(set.problems.size(), 1u);
  EXPECT_EQ(set.problems[0].path, "runs/c2/summary.json");
  EXPECT_THAT(set.problems[0].message, HasSubstr("plan: expected an object with a boolean \"feasible\""));
  const Report r = ComputeReport(set);
  EXPECT_EQ(r.set.runs.size(), 9u);
  EXPECT_EQ(r.planned_runs, 7);
  ASSERT_EQ(r.prediction.size(), 3u);  // PA, PID, all
  const PredictionTable& pa = r.prediction[0];
  EXPECT_EQ(pa.controller, "pa");
  EXPECT_EQ(pa.feasible.converged, 2);
  EXPECT_EQ(pa.feasible.not_converged, 1);
  EXPECT_EQ(pa.feasible.no_outcome, 0);
  EXPECT_EQ(pa.infeasible.converged, 1);
  EXPECT_EQ(pa.infeasible.not_converged, 1);
  EXPECT_EQ(pa.infeasible.no_outcome, 1);
  EXPECT_EQ(pa.agree(), 3);
  EXPECT_EQ(pa.with_outcome(), 5);
  EXPECT_EQ(r.prediction[1].controller, "pid");
  EXPECT_EQ(r.prediction[1].feasible.not_converged, 1);
  EXPECT_EQ(r.prediction[2].controller, "all");
  EXPECT_EQ(r.prediction[2].feasible.total(), 4);
  EXPECT_EQ(r.prediction[2].infeasible.total(), 3);
  const std::string md = ReportMarkdown(r, {"softservo report sweep", {}, ""});
  EXPECT_THAT(md, HasSubstr("## Prediction beside outcome"));
  EXPECT_THAT(md, HasSubstr("| PA | feasible | 2 | 1 | 0 | 3 |"));
  EXPECT_THAT(md, HasSubstr("| PA | infeasible | 1 | 1 | 1 | 3 |"));
  EXPECT_THAT(md, HasSubstr("| PID | feasible | 0 | 1 | 0 | 1 |"));
  EXPECT_THAT(md, HasSubstr("| all | infeasible | 1 | 1 | 1 | 3 |"));
  EXPECT_THAT(md, HasSubstr("PA: the prediction named the outcome of 3 of 5 runs with an outcome"));
  EXPECT_THAT(md, HasSubstr("| a4 | L-F | PA | infeasible | 8.25 | 40.0 | force_limit | force_limit | 9.00 | 40.2 |"));
  EXPECT_THAT(md, HasSubstr("| a6 | L-F | PA | infeasible | 30.00 | 40.0 | force_limit, floor | refused | – | – |"));
  EXPECT_THAT(md, Not(HasSubstr("| c1 | L-F | PA | ")));
  const nlohmann::json j = ReportJson(r, {"softservo report sweep", {}, ""});
  EXPECT_EQ(j["prediction"]["planned_runs"], 7);
  EXPECT_EQ(j["prediction"]["tables"][0]["infeasible"]["no_outcome"], 1);
  EXPECT_EQ(j["prediction"]["tables"][0]["agree"], 3);
  // a sweep without plans has no such section
  EXPECT_THAT(ReportMarkdown(ComputeReport(CollectRuns(MakeSweep().string())), {"softservo report sweep", {}, ""}),
              Not(HasSubstr("Prediction beside outcome")));
}

}  // namespace
}  // namespace softservo::report

#include "tools/report/statistics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <tuple>

#include "tools/report/paper.h"

namespace softservo::report {

Stats ComputeStats(const std::vector<double>& v) {
  Stats s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / s.n;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  if (s.n >= 2) {
    double ss = 0.0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.std = std::sqrt(ss / (s.n - 1));
  }
  return s;
}

std::pair<double, double> WilsonInterval(int k, int n) {
  if (n <= 0) return {kNaN, kNaN};
  constexpr double z = 1.959963984540054;  // the standard normal's 97.5 % quantile
  const double p = static_cast<double>(k) / n, z2n = z * z / n;
  const double centre = (p + z2n / 2) / (1 + z2n);
  const double half = z / (1 + z2n) * std::sqrt(p * (1 - p) / n + z2n / (4.0 * n));
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

double StallMargin(const RunRecord& r) {
  if (!std::isfinite(r.longest_no_progress_s) || !std::isfinite(r.stall_time_s) || r.stall_time_s <= 0) return kNaN;
  return r.longest_no_progress_s > 0 ? r.stall_time_s / r.longest_no_progress_s
                                     : std::numeric_limits<double>::infinity();
}

namespace {

CellStats Cell(const std::vector<const RunRecord*>& runs) {
  CellStats c;
  std::vector<double> fe, fte, mf, tt, fae, fate, lnp;
  std::set<std::string> types;
  for (const RunRecord* r : runs) {
    ++c.n;
    types.insert(r->controller_type);
    c.run_keys.push_back(r->key);
    ++c.status_counts[r->status];
    ++c.sensing_counts[r->sensing];
    if (r->run_status == RunStatus::kConverged) ++c.converged;
    if (r->has_summary && r->frames > 0 && std::isfinite(r->final_error_mm) && std::isfinite(r->max_force_n)) {
      ++c.ran;
      fe.push_back(r->final_error_mm);
      if (std::isfinite(r->final_true_error_mm)) fte.push_back(r->final_true_error_mm);
      mf.push_back(r->max_force_n);
      if (std::isfinite(r->final_average_error_mm)) fae.push_back(r->final_average_error_mm);
      if (std::isfinite(r->final_average_true_error_mm)) fate.push_back(r->final_average_true_error_mm);
    }
    if (r->time_to_1mm_s) tt.push_back(*r->time_to_1mm_s);
    if (r->run_status == RunStatus::kConverged && std::isfinite(r->longest_no_progress_s)) {
      lnp.push_back(r->longest_no_progress_s);
      const double margin = StallMargin(*r);
      if (!std::isnan(margin) && !(margin >= c.min_stall_margin)) {
        c.min_stall_margin = margin;
        c.min_stall_margin_run = r->run_id;
      }
    }
  }
  c.converged_longest_no_progress_s = ComputeStats(lnp);
  if (c.n > 0) c.convergence_rate = static_cast<double>(c.converged) / c.n;
  c.final_error_mm = ComputeStats(fe);
  c.final_true_error_mm = ComputeStats(fte);
  c.max_force_n = ComputeStats(mf);
  c.time_to_1mm_s = ComputeStats(tt);
  c.final_average_error_mm = ComputeStats(fae);
  c.final_average_true_error_mm = ComputeStats(fate);
  std::tie(c.converged_lo, c.converged_hi) = WilsonInterval(c.converged, c.n);
  if (types.size() == 1) c.controller_type = *types.begin();
  return c;
}

// The paper's order, then any other value present (sorted).
std::vector<std::string> PaperOrderPlus(const std::vector<std::string>& paper, const std::set<std::string>& present) {
  std::vector<std::string> list = paper;
  for (const auto& c : present)
    if (RankIn(paper, c) == paper.size()) list.push_back(c);
  std::sort(list.begin(), list.end(), [&](auto& a, auto& b) { return OrderedLess(paper, a, b); });
  return list;
}

bool InTableCell(const RunRecord& r, const std::string& case_name, const std::string& controller) {
  return r.fig7_config.empty() && r.case_name == case_name && r.controller == controller;
}

// Table I: the paper's grid (4 cases x PA, PID, Jacobian) always, plus any other present;
// split by the other labels when some cell holds more than one such value.
void TableOne(const std::set<std::string>& cases, const std::set<std::string>& controllers, Report& rep) {
  const auto& runs = rep.set.runs;
  const std::vector<std::string> case_list = PaperOrderPlus(PaperCases(), cases);
  const std::vector<std::string> ctrl_list = PaperOrderPlus(PaperControllers(), controllers);
  bool any_multi_variant = false;
  for (const auto& cs : case_list)
    for (const auto& ct : ctrl_list) {
      std::vector<const RunRecord*> in;
      std::set<std::string> variants;
      for (const auto& r : runs)
        if (InTableCell(r, cs, ct)) {
          in.push_back(&r);
          variants.insert(r.variant);
        }
      CellStats c = Cell(in);
      c.case_name = cs;
      c.controller = ct;
      if (c.controller_type.empty()) c.controller_type = ct;
      rep.table1.push_back(std::move(c));
      if (variants.size() > 1) any_multi_variant = true;
    }
  if (!any_multi_variant) return;
  for (const auto& cs : case_list)
    for (const auto& ct : ctrl_list) {
      std::map<std::string, std::vector<const RunRecord*>> by;
      for (const auto& r : runs)
        if (InTableCell(r, cs, ct)) by[r.variant].push_back(&r);
      for (const auto& [v, in] : by) {
        CellStats c = Cell(in);
        c.case_name = cs;
        c.controller = ct;
        if (c.controller_type.empty()) c.controller_type = ct;
        c.variant = v;
        rep.table1_by_variant.push_back(std::move(c));
      }
    }
}

// Fig. 7: the paper's five configurations always (when any Fig. 7 run exists), then others.
void FigSeven(const std::set<std::string>& fig7_configs, Report& rep) {
  std::vector<std::string> order;
  for (const auto& f : PaperFig7()) order.push_back(f.config);
  std::vector<std::string> list = order;
  for (const auto& c : fig7_configs)
    if (RankIn(order, c) == order.size()) list.push_back(c);
  for (const auto& cfg : list) {
    std::vector<const RunRecord*> in;
    for (const auto& r : rep.set.runs)
      if (r.fig7_config == cfg) in.push_back(&r);
    CellStats c = Cell(in);
    c.fig7_config = cfg;
    c.case_name = "L-F";
    for (const RunRecord* r : in) {
      c.case_name = r->case_name;
      c.controller = r->controller;
      break;
    }
    rep.fig7.push_back(std::move(c));
  }
}

// The plans beside the outcomes (Report::prediction), per controller in the given order.
void Prediction(const std::vector<std::string>& controllers, Report& rep) {
  std::map<std::string, PredictionTable> by;
  PredictionTable all{"all", {}, {}};
  for (const auto& r : rep.set.runs) {
    if (!r.plan) continue;
    ++rep.planned_runs;
    for (PredictionTable* t : {&by[r.controller], &all}) {
      PredictionCounts& c = r.plan->feasible ? t->feasible : t->infeasible;
      if (r.run_status == RunStatus::kConverged) ++c.converged;
      else if (LoopRan(r.run_status)) ++c.not_converged;
      else ++c.no_outcome;
    }
  }
  for (const auto& ct : controllers) {
    const auto it = by.find(ct);
    if (it == by.end()) continue;
    it->second.controller = ct;
    rep.prediction.push_back(it->second);
  }
  if (rep.prediction.size() > 1) rep.prediction.push_back(all);
}

}  // namespace

Report ComputeReport(RunSet set) {
  Report rep;
  rep.set = std::move(set);
  const auto& statuses = KnownStatuses();
  std::set<std::string> versions, extra_statuses;
  std::set<std::string> cases, controllers, fig7_configs;
  bool any_table = false;
  for (const auto& r : rep.set.runs) {
    ++rep.status_counts[r.status];
    if (RankIn(statuses, r.status) == statuses.size()) extra_statuses.insert(r.status);
    if (!r.version.empty()) versions.insert(r.version);
    const double margin = StallMargin(r);
    if (r.run_status == RunStatus::kConverged && !std::isnan(margin)) {
      ++rep.stall_margin_runs;
      if (!(margin >= rep.min_stall_margin)) {
        rep.min_stall_margin = margin;
        rep.min_stall_margin_run = r.run_id;
        rep.min_stall_margin_longest_s = r.longest_no_progress_s;
        rep.min_stall_margin_stall_time_s = r.stall_time_s;
      }
    }
    if (r.fig7_config.empty()) {
      any_table = true;
      cases.insert(r.case_name);
      controllers.insert(r.controller);
    } else {
      fig7_configs.insert(r.fig7_config);
    }
  }
  rep.versions.assign(versions.begin(), versions.end());
  rep.statuses = statuses;
  rep.statuses.insert(rep.statuses.end(), extra_statuses.begin(), extra_statuses.end());
  if (any_table) TableOne(cases, controllers, rep);
  if (!fig7_configs.empty()) FigSeven(fig7_configs, rep);
  std::set<std::string> planned_controllers;
  for (const auto& r : rep.set.runs)
    if (r.plan) planned_controllers.insert(r.controller);
  Prediction(PaperOrderPlus(PaperControllers(), planned_controllers), rep);
  return rep;
}

}  // namespace softservo::report

#include "io/run_output.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdio>

namespace softservo::io {

namespace {
// RFC 4180 field: quoted when it holds a comma, a quote or a line break.
std::string CsvQuote(const std::string& text) {
  if (text.find_first_of(",\"\n\r") == std::string::npos) return text;
  std::string q = "\"";
  for (char c : text) {
    if (c == '"') q += '"';
    q += (c == '\n' || c == '\r') ? ' ' : c;
  }
  return q + "\"";
}

// Several points and tools (docs/outputs.md#multipoint): point p's columns are point 1's
// names with the suffix _p (p = 2..F), tool k's tool 1's with _k (k = 2..M), then the
// stop rules' distance, the worst point's |e_p| and the command's common saturation factor.
std::string MorePointsHeader(const FrameRecord& f) {
  std::string h;
  for (int p = 2; p <= f.more_error.cols() + 1; ++p) {
    const std::string n = "_" + std::to_string(p);
    for (const char* c : {"err_x_mm", "err_y_mm", "err_z_mm", "err_norm_mm", "true_err_x_mm", "true_err_y_mm",
                          "true_err_z_mm", "true_err_norm_mm"})
      h += std::string(",") + c + n;
  }
  for (int k = 2; k <= f.more_velocity.cols() + 1; ++k) {
    const std::string n = "_" + std::to_string(k);
    for (const char* c : {"vel_x_mps", "vel_y_mps", "vel_z_mps", "tool_dx_mm", "tool_dy_mm", "tool_dz_mm", "force_n"})
      h += std::string(",") + c + n;
  }
  return h + ",distance_mm,worst_err_mm,command_scale";
}

void PutMorePoints(const FrameRecord& f, std::string& out) {
  char buf[64];
  auto put = [&](double v) {
    std::snprintf(buf, sizeof buf, ",%.9g", v);
    out += buf;
  };
  for (int p = 0; p < f.more_error.cols(); ++p) {
    for (int c = 0; c < 3; ++c) put(1e3 * f.more_error(c, p));
    put(1e3 * f.more_error.col(p).norm());
    for (int c = 0; c < 3; ++c) put(1e3 * f.more_true_error(c, p));
    put(1e3 * f.more_true_error.col(p).norm());
  }
  for (int k = 0; k < f.more_velocity.cols(); ++k) {
    for (int c = 0; c < 3; ++c) put(f.more_velocity(c, k));
    for (int c = 0; c < 3; ++c) put(1e3 * f.more_tool_displacement(c, k));
    put(k < static_cast<int>(f.more_force_n.size()) ? f.more_force_n[k] : std::numeric_limits<double>::quiet_NaN());
  }
  put(1e3 * Distance(f));
  put(1e3 * f.worst_error);
  put(f.command_scale);
}

// summary.json's "multipoint": each point's final |e_p| (measured, true) and desired
// point, each tool's max |F|, the stop rule (null with one point and one tool).
nlohmann::json MultipointJson(const LoopResult& r) {
  if (r.point_final_error.empty()) return nullptr;
  nlohmann::json points = nlohmann::json::array(), tools = nlohmann::json::array();
  for (size_t p = 0; p < r.point_final_error.size(); ++p) {
    const Eigen::Vector3d d = p == 0 ? r.desired : Eigen::Vector3d(r.more_desired.col(static_cast<Eigen::Index>(p - 1)));
    points.push_back({{"final_error_mm", 1e3 * r.point_final_error[p]},
                      {"final_true_error_mm", std::isfinite(r.point_final_true_error[p])
                                                  ? nlohmann::json(1e3 * r.point_final_true_error[p])
                                                  : nlohmann::json(nullptr)},
                      {"desired_mm", {1e3 * d.x(), 1e3 * d.y(), 1e3 * d.z()}}});
  }
  for (double f : r.tool_max_force_n) tools.push_back({{"max_force_n", f}});
  return {{"stop_rule", r.stop_rule}, {"points", points}, {"tools", tools}};
}

// PA's command over the last 15 s (ComputeCommandStats), with the window it covers.
nlohmann::json CommandJson(const LoopResult& r) {
  constexpr double kWindow = 15.0;  // [s]
  const CommandStats st = ComputeCommandStats(r.frames, kWindow);
  return {{"window_s", kWindow},
          {"frames", st.frames},
          {"saturated_fraction", st.saturated_fraction},
          {"weak_sign_flips", st.weak_sign_flips},
          {"feedforward_weak_share", st.feedforward_weak_share}};
}
}  // namespace

std::string TimeseriesCsv(const LoopResult& r) {
  std::string out =
      "t_s,stamp_s,err_x_mm,err_y_mm,err_z_mm,err_norm_mm,force_n,vel_x_mps,vel_y_mps,vel_z_mps,"
      "tool_dx_mm,tool_dy_mm,tool_dz_mm,model_drift_mm,model_feature_error_mm,sensing_valid,gamma_rank,static_gamma_ok,"
      "static_gamma_iterations,static_gamma_lambda_min,static_gamma_compressed,static_gamma_min_stretch,"
      "gamma_f_00,gamma_f_01,gamma_f_02,gamma_f_10,gamma_f_11,gamma_f_12,gamma_f_20,gamma_f_21,gamma_f_22,"
      "ind_r_f_x_mm,ind_r_f_y_mm,ind_r_f_z_mm,true_err_x_mm,true_err_y_mm,true_err_z_mm,true_err_norm_mm,observed_nodes,tool_at_floor,"
      "gamma_sigma_1,gamma_sigma_2,gamma_sigma_3,inverse_gain_1,inverse_gain_2,inverse_gain_3,weak_x,weak_y,weak_z,"
      "vel_fb_x_mps,vel_fb_y_mps,vel_fb_z_mps,vel_ff_x_mps,vel_ff_y_mps,vel_ff_z_mps,vel_fb_weak_mps,vel_ff_weak_mps,"
      "vel_weak_mps,saturated,damping_lambda,gamma_error,feature_source,feature_residual_mm,feature_nodes,"
      "handback_offset_mm,model_feature_x_mm,model_feature_y_mm,model_feature_z_mm,marker_area_px,marker_expected_area_px,sensing_note";
  // several points or tools: their columns after today's (docs/outputs.md#multipoint)
  const bool multi = !r.frames.empty() && (r.frames[0].more_error.cols() > 0 || r.frames[0].more_velocity.cols() > 0);
  if (multi) out += MorePointsHeader(r.frames[0]);
  out += '\n';
  char buf[64];
  auto put = [&](double v, bool last = false) {
    std::snprintf(buf, sizeof buf, last ? "%.9g\n" : "%.9g,", v);
    out += buf;
  };
  // stamp_s from the first frame's stamp (a camera's clock may start anywhere: 9 digits
  // of an epoch time would lose the milliseconds)
  double stamp0 = std::numeric_limits<double>::quiet_NaN();
  for (const FrameRecord& f : r.frames)
    if (std::isfinite(f.stamp_s)) {
      stamp0 = f.stamp_s;
      break;
    }
  for (const FrameRecord& f : r.frames) {
    put(f.t);
    put(f.stamp_s - stamp0);
    for (int c = 0; c < 3; ++c) put(1e3 * f.error[c]);
    put(1e3 * f.error.norm());
    put(f.force_n);
    for (int c = 0; c < 3; ++c) put(f.velocity[c]);
    for (int c = 0; c < 3; ++c) put(1e3 * f.tool_displacement[c]);
    put(1e3 * f.model_drift);
    put(1e3 * f.model_feature_error);
    put(f.sensing_valid ? 1 : 0);
    put(f.gamma_rank);
    put(f.static_gamma_ok);
    put(f.static_gamma_iterations);
    put(f.static_gamma_lambda_min);
    put(f.static_gamma_compressed);
    put(f.static_gamma_min_stretch);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) put(f.gamma_f(i, j));
    for (int c = 0; c < 3; ++c) put(1e3 * f.ind_r_f[c]);
    for (int c = 0; c < 3; ++c) put(1e3 * f.true_error[c]);
    put(1e3 * f.true_error.norm());
    put(f.observed_nodes);
    put(f.tool_at_floor ? 1 : 0);
    for (int c = 0; c < 3; ++c) put(f.gamma_sigma[c]);
    for (int c = 0; c < 3; ++c) put(f.inverse_gain[c]);
    for (int c = 0; c < 3; ++c) put(f.weak_direction[c]);
    for (int c = 0; c < 3; ++c) put(f.command_feedback[c]);
    for (int c = 0; c < 3; ++c) put(f.command_feedforward[c]);
    put(f.command_feedback.dot(f.weak_direction));
    put(f.command_feedforward.dot(f.weak_direction));
    put(f.velocity.dot(f.weak_direction));
    put(f.command_saturated ? 1 : 0);
    put(f.command_lambda);
    put(f.gamma_error);
    out += FeatureSourceName(f.feature_source);
    out += ',';
    put(1e3 * f.feature_residual);
    put(f.feature_nodes);
    put(1e3 * f.handback_offset);
    for (int a = 0; a < 3; ++a) put(1e3 * f.model_feature(a));
    put(f.marker_area_px);
    put(f.marker_expected_area_px);
    out += CsvQuote(f.sensing_note);
    if (multi) PutMorePoints(f, out);
    out += '\n';
  }
  return out;
}

double MeanOverLastSeconds(const std::vector<double>& t, const std::vector<double>& values, double window_s) {
  const size_t n = std::min(t.size(), values.size());
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  size_t count = 1;
  if (n >= 2) {
    const double dt = t[1] - t[0];
    const long frames = dt > 0 ? std::lround(window_s / dt) : static_cast<long>(n);
    count = static_cast<size_t>(std::clamp<long>(frames, 1, static_cast<long>(n)));
  }
  double sum = 0;
  for (size_t i = n - count; i < n; ++i) sum += values[i];
  return sum / static_cast<double>(count);
}

nlohmann::json SummaryJson(const LoopResult& r, double wall_s, double simulated_s, uint64_t seed,
                           const std::string& config_sha256, const std::string& version) {
  nlohmann::json profile = nlohmann::json::object();
  for (const auto& [name, ms] : r.profile_ms) profile[name] = ms;
  // the gamma^inf solves that ended (FrameRecord::static_gamma_*)
  int solves = 0, failed = 0, compressed_max = 0;
  double iterations = 0, iterations_max = 0;
  double lambda_min = std::numeric_limits<double>::infinity(), stretch_min = lambda_min;
  for (const FrameRecord& f : r.frames) {
    if (f.static_gamma_ok < 0) continue;
    ++solves;
    failed += f.static_gamma_ok == 0;
    iterations += f.static_gamma_iterations;
    iterations_max = std::max(iterations_max, f.static_gamma_iterations);
    compressed_max = std::max(compressed_max, static_cast<int>(f.static_gamma_compressed));
    if (std::isfinite(f.static_gamma_lambda_min)) lambda_min = std::min(lambda_min, f.static_gamma_lambda_min);
    stretch_min = std::min(stretch_min, f.static_gamma_min_stretch);
  }
  auto finite_or_null = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  // the frames whose feature the model carried (FrameRecord::feature_source), and those
  // of them whose model was not trusted
  int model_frames = 0, model_untrusted = 0;
  for (const FrameRecord& f : r.frames) {
    if (f.feature_source != FrameRecord::FeatureSource::kModel) continue;
    ++model_frames;
    model_untrusted += !f.sensing_valid;
  }
  const nlohmann::json static_gamma = {{"solves", solves},
                                       {"failed", failed},
                                       {"iterations_mean", solves > 0 ? iterations / solves : 0.0},
                                       {"iterations_max", iterations_max},
                                       {"lambda_min", finite_or_null(lambda_min)},
                                       {"compressed_max", compressed_max},
                                       {"min_stretch", finite_or_null(stretch_min)}};
  // Table I's final average error, measured and true (kFinalAverageWindowS)
  std::vector<double> t, e, te;
  for (const FrameRecord& f : r.frames) {
    t.push_back(f.t);
    e.push_back(1e3 * Distance(f));
    double true_error = f.true_error.norm();  // (several points: the worst point's)
    for (int p = 0; p < f.more_true_error.cols(); ++p) true_error = std::max(true_error, f.more_true_error.col(p).norm());
    te.push_back(1e3 * true_error);
  }
  nlohmann::json summary = {{"status", RunStatusName(r.status)},
          {"reason", r.reason},
          {"final_error_mm", 1e3 * r.final_error},
          {"final_true_error_mm",
           std::isfinite(r.final_true_error) ? nlohmann::json(1e3 * r.final_true_error) : nlohmann::json(nullptr)},
          {"final_average_error_mm", finite_or_null(MeanOverLastSeconds(t, e, kFinalAverageWindowS))},
          {"final_average_true_error_mm", finite_or_null(MeanOverLastSeconds(t, te, kFinalAverageWindowS))},
          {"time_to_1mm_s", r.time_to_band >= 0 ? nlohmann::json(r.time_to_band) : nlohmann::json(nullptr)},
          {"max_force_n", r.max_force_n},
          {"longest_no_progress_s", r.longest_no_progress},
          {"frames", r.frames.size()},
          {"simulated_s", simulated_s},
          {"wall_s", wall_s},
          {"realtime_factor", wall_s > 0 ? simulated_s / wall_s : 0.0},
          {"seed", seed},
          {"config_sha256", config_sha256},
          {"version", version},
          {"profile_ms", profile},
          {"controller_frame_ms", {{"mean", r.controller_frame_ms.mean}, {"max", r.controller_frame_ms.max}}},
          {"static_gamma", static_gamma},
          {"feature_model", {{"frames", model_frames}, {"untrusted", model_untrusted}}},
          {"command", CommandJson(r)}};
  if (const nlohmann::json multi = MultipointJson(r); !multi.is_null()) summary["multipoint"] = multi;
  return summary;
}

}  // namespace softservo::io

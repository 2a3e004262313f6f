#include "core/control/controllers.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace softservo {

Eigen::Matrix3d PseudoInverse(const Eigen::Matrix3d& a, double rel_tol, int* rank) {
  return DampedPseudoInverse(a, rel_tol, 0.0, rank);
}

Eigen::Matrix3d DampedPseudoInverse(const Eigen::Matrix3d& a, double rel_tol, double rel_damping, int* rank) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sigma = svd.singularValues();
  const double cutoff = std::max(rel_tol * sigma[0], 1e-300);
  const double lambda = rel_damping * sigma[0];
  Eigen::Vector3d inv = Eigen::Vector3d::Zero();
  int kept = 0;
  for (int i = 0; i < 3; ++i)
    if (std::isfinite(sigma[i]) && sigma[i] > cutoff) {
      inv[i] = lambda > 0 ? sigma[i] / (sigma[i] * sigma[i] + lambda * lambda) : 1.0 / sigma[i];
      ++kept;
    }
  if (rank) *rank = kept;
  if (kept == 0) return Eigen::Matrix3d::Zero();
  return svd.matrixV() * inv.asDiagonal() * svd.matrixU().transpose();
}

Eigen::Vector3d SaturateNorm(const Eigen::Vector3d& v, double v_max) {
  const double n = v.norm();
  if (v_max > 0 && n > v_max) return v * (v_max / n);
  return v;
}

Eigen::Vector3d ComputePaVelocity(const Eigen::Matrix3d& gamma_f, const Eigen::Vector3d& ind_r_f,
                                  const Eigen::Vector3d& error, double frame_dt, const PaGains& gains,
                                  int* rank) {
  // (9)
  const Eigen::Vector3d v =
      -DampedPseudoInverse(gamma_f, gains.rank_tol, gains.damping, rank) *
      (gains.gp * error + (gains.feedforward ? Eigen::Vector3d(ind_r_f / frame_dt) : Eigen::Vector3d::Zero()));
  return SaturateNorm(v, gains.v_max);
}

namespace {

// The value named `name` in a {value, name} table; throws std::invalid_argument
// "<what>: expected one of <names>, got '<name>'" otherwise.
template <class Enum, size_t N>
Enum ParseIn(const EnumName<Enum> (&table)[N], const std::string& name, const char* what) {
  if (const auto value = ValueNamed(table, name)) return *value;
  throw std::invalid_argument(std::string(what) + ": expected one of " + NameList(table) + ", got '" + name + "'");
}

}  // namespace

PaLaw ParsePaLaw(const std::string& name) { return ParseIn(kPaLawNames, name, "PA law"); }
PaSaturation ParsePaSaturation(const std::string& name) { return ParseIn(kPaSaturationNames, name, "PA saturation"); }

double ErrorSizedDampingSquared(double sigma_min, double eps) {
  if (!(eps > 0) || !(sigma_min < eps)) return 0.0;
  const double r = std::max(sigma_min, 0.0) / eps;
  return (1 - r * r) * eps * eps;
}

PaCommand ComputePaCommand(const PaInputs& in, const PaGains& gains) {
  PaCommand c;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(in.gamma_f, Eigen::ComputeFullU | Eigen::ComputeFullV);
  c.sigma = svd.singularValues();
  c.weak = svd.matrixV().col(2);
  Eigen::Index big = 0;
  c.weak.cwiseAbs().maxCoeff(&big);
  if (c.weak[big] < 0) c.weak = -c.weak;
  const double cutoff = std::max(gains.rank_tol * c.sigma[0], 1e-300);
  const double lambda_user = gains.damping * c.sigma[0];
  double lambda2 = lambda_user * lambda_user;
  if (gains.law == PaLaw::kQuasiStatic)  // (Q3)
    lambda2 = std::max(lambda2, ErrorSizedDampingSquared(c.sigma[2], in.gamma_error));
  c.lambda = std::sqrt(lambda2);
  for (int i = 0; i < 3; ++i)
    if (std::isfinite(c.sigma[i]) && c.sigma[i] > cutoff) {
      c.gain[i] = lambda2 > 0 ? c.sigma[i] / (c.sigma[i] * c.sigma[i] + lambda2) : 1.0 / c.sigma[i];
      ++c.rank;
    }
  const Eigen::Matrix3d inv = c.rank > 0 ? Eigen::Matrix3d(svd.matrixV() * c.gain.asDiagonal() * svd.matrixU().transpose())
                                         : Eigen::Matrix3d::Zero();
  Eigen::Vector3d raw;
  Eigen::Vector3d b;  // raw = -inv b
  if (gains.law == PaLaw::kPaper) {
    // (9): inv is DampedPseudoInverse's matrix (the same SVD, gains and product), so raw
    // has ComputePaVelocity's bits; its parts for the record
    const Eigen::Vector3d drift = gains.feedforward ? Eigen::Vector3d(in.ind_r_f / in.frame_dt) : Eigen::Vector3d::Zero();
    b = gains.gp * in.error + drift;
    raw = -inv * b;
    c.feedback = -inv * (gains.gp * in.error);
    c.feedforward = -inv * drift;
  } else {
    // (Q2), (Q4)
    const Eigen::Vector3d predicted = in.error + in.gamma_f * (in.frame_dt * in.in_flight);
    b = gains.gp * predicted;
    c.feedback = -inv * b;
    raw = c.feedback;
  }
  if (gains.saturation == PaSaturation::kNorm || !(gains.v_max > 0)) {
    c.saturated = gains.v_max > 0 && raw.norm() > gains.v_max;
    c.velocity = SaturateNorm(raw, gains.v_max);
    return c;
  }
  // kSelective (Buss & Kim): each direction's part clamped at its own limit, then the sum
  Eigen::Vector3d rho;
  for (int j = 0; j < 3; ++j) rho[j] = in.gamma_f.col(j).norm();
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3; ++i) {
    if (c.gain[i] == 0) continue;
    const Eigen::Vector3d phi = -c.gain[i] * svd.matrixU().col(i).dot(b) * svd.matrixV().col(i);
    const double m = c.gain[i] * svd.matrixV().col(i).cwiseAbs().dot(rho);
    const double limit = std::min(1.0, 1.0 / m) * gains.v_max;
    const double n = phi.norm();
    if (n > limit) c.saturated = true;
    sum += n > limit ? Eigen::Vector3d(phi * (limit / n)) : phi;
  }
  if (sum.norm() > gains.v_max) c.saturated = true;
  c.velocity = SaturateNorm(sum, gains.v_max);
  return c;
}

Eigen::Vector3d ComputeStaticDisplacement(const Eigen::Matrix3d& gamma_inf_f, const Eigen::Vector3d& error,
                                          double rank_tol) {
  // (6)
  return -PseudoInverse(gamma_inf_f, rank_tol) * error;
}

Eigen::Vector3d StaticLawVelocity(const StaticLawGains& gains, const PaGains& pa, double band,
                                  StaticLawState& s, const Eigen::Vector3d& x_f, const Eigen::Vector3d& error,
                                  double frame_dt, bool first_frame,
                                  const std::function<Eigen::Matrix3d()>& gamma_inf,
                                  const Eigen::Vector3d& in_flight) {
  const double feature_speed = first_frame ? 0.0 : (x_f - s.prev_feature).norm() / frame_dt;
  s.prev_feature = x_f;
  if (s.waiting) {
    s.still_frames = feature_speed < gains.settle_speed ? s.still_frames + 1 : 0;
    if (s.still_frames >= gains.still_frames && error.norm() >= band) {
      s.remaining = ComputeStaticDisplacement(gamma_inf(), error, pa.rank_tol);  // (6)
      s.waiting = false;
    }
  }
  if (s.waiting) return Eigen::Vector3d::Zero();
  const Eigen::Vector3d still_to_command = s.remaining - in_flight;
  const Eigen::Vector3d velocity = SaturateNorm(still_to_command / frame_dt, pa.v_max);
  if (still_to_command.norm() < gains.done_displacement) {
    s.waiting = true;
    s.still_frames = 0;
  }
  return velocity;
}

void StaticLawMoved(StaticLawState& s, const Eigen::Vector3d& moved) {
  if (!s.waiting) s.remaining -= moved;
}

Eigen::Vector3d ComputePidVelocity(const PidGains& g, PidState& s, const Eigen::Vector3d& error,
                                   double frame_dt) {
  const Eigen::Vector3d derivative =
      s.has_prev ? Eigen::Vector3d((error - s.prev_error) / frame_dt) : Eigen::Vector3d::Zero();
  Eigen::Vector3d integral = s.integral + error * frame_dt;
  for (int c = 0; c < 3; ++c)
    integral[c] = std::clamp(integral[c], -g.integral_limit, g.integral_limit);
  const Eigen::Vector3d raw = -(g.gp * error + g.gd * derivative + g.gi * integral);
  const bool saturated = g.v_max > 0 && raw.norm() > g.v_max;
  if (!saturated) s.integral = integral;  // conditional integration (anti-windup)
  s.prev_error = error;
  s.has_prev = true;
  const Eigen::Vector3d v = saturated ? Eigen::Vector3d(-(g.gp * error + g.gd * derivative + g.gi * s.integral))
                                      : raw;
  return SaturateNorm(v, g.v_max);
}

Eigen::Vector3d ComputeBroydenVelocity(const BroydenGains& g, BroydenState& s, const Eigen::Vector3d& x_f,
                                       const Eigen::Vector3d& x_m, const Eigen::Vector3d& error) {
  if (s.has_prev) {
    const Eigen::Vector3d dm = x_m - s.prev_x_m;
    const Eigen::Vector3d df = x_f - s.prev_x_f;
    const double dm2 = dm.squaredNorm();
    if (dm.norm() > g.min_motion)  // Broyden: J += alpha (df - J dm) dm^T / |dm|^2
      s.jacobian += g.alpha * (df - s.jacobian * dm) * dm.transpose() / dm2;
  }
  s.prev_x_f = x_f;
  s.prev_x_m = x_m;
  s.has_prev = true;
  return SaturateNorm(-PseudoInverse(s.jacobian, g.rank_tol) * (g.gp * error), g.v_max);
}

}  // namespace softservo

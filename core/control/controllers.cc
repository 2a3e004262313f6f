#include "core/control/controllers.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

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

Eigen::Vector3d ComputeStaticDisplacement(const Eigen::Matrix3d& gamma_inf_f, const Eigen::Vector3d& error,
                                          double rank_tol) {
  // (6)
  return -PseudoInverse(gamma_inf_f, rank_tol) * error;
}

Eigen::Vector3d StaticLawVelocity(const StaticLawGains& gains, const PaGains& pa, double band,
                                  StaticLawState& s, const Eigen::Vector3d& x_f, const Eigen::Vector3d& error,
                                  double frame_dt, bool first_frame,
                                  const std::function<Eigen::Matrix3d()>& gamma_inf) {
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
  const Eigen::Vector3d velocity = SaturateNorm(s.remaining / frame_dt, pa.v_max);
  if (s.remaining.norm() < gains.done_displacement) {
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

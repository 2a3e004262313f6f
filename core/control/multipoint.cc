#include "core/control/multipoint.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace softservo {
namespace {

struct Sizes {
  int num_f = 0, num_m = 0;
};

[[noreturn]] void SizeError(const char* caller, const char* what, const std::string& expected, Eigen::Index got) {
  throw std::invalid_argument(std::string(caller) + ": " + what + ": expected " + expected + ", got " +
                              std::to_string(got));
}

// F and M from gamma (3F x 3M, F, M >= 1), and every other argument's size checked.
Sizes CheckGamma(const char* caller, const Eigen::MatrixXd& gamma, const Eigen::VectorXd& error,
                 const Eigen::VectorXd& weights) {
  if (gamma.rows() < 3 || gamma.rows() % 3 != 0) SizeError(caller, "gamma rows", "3F, F >= 1", gamma.rows());
  if (gamma.cols() < 3 || gamma.cols() % 3 != 0) SizeError(caller, "gamma columns", "3M, M >= 1", gamma.cols());
  const Sizes s{static_cast<int>(gamma.rows() / 3), static_cast<int>(gamma.cols() / 3)};
  if (error.size() != gamma.rows()) SizeError(caller, "error size", std::to_string(gamma.rows()) + " (3F)", error.size());
  if (weights.size() != 0 && weights.size() != s.num_f)
    SizeError(caller, "weights size", "0 or " + std::to_string(s.num_f) + " (F)", weights.size());
  return s;
}

Sizes CheckInputs(const MultiPaInputs& in, const PaGains& gains) {
  const char* caller = "ComputeMultiPaCommand";
  const Sizes s = CheckGamma(caller, in.gamma, in.error, in.weights);
  if (in.ind_r.size() != 0 && in.ind_r.size() != in.gamma.rows())
    SizeError(caller, "ind_r size", "0 or " + std::to_string(in.gamma.rows()) + " (3F)", in.ind_r.size());
  if (in.in_flight.size() != 0 && in.in_flight.size() != in.gamma.cols())
    SizeError(caller, "in_flight size", "0 or " + std::to_string(in.gamma.cols()) + " (3M)", in.in_flight.size());
  if (in.v_max.size() != 0 && in.v_max.size() != s.num_m)
    SizeError(caller, "v_max size", "0 or " + std::to_string(s.num_m) + " (M)", in.v_max.size());
  if (gains.saturation == PaSaturation::kSelective && (s.num_f > 1 || s.num_m > 1))
    throw std::invalid_argument(std::string(caller) + ": saturation 'selective' is for 1 feature and 1 tool, got " +
                                std::to_string(s.num_f) + " features and " + std::to_string(s.num_m) +
                                " tools (use 'norm')");
  return s;
}

// Omega's diagonal (3F): sqrt(w^_p) three times per point.
Eigen::VectorXd RowScale(const Eigen::VectorXd& normalised) {
  Eigen::VectorXd omega(3 * normalised.size());
  for (Eigen::Index p = 0; p < normalised.size(); ++p) omega.segment<3>(3 * p).setConstant(std::sqrt(normalised[p]));
  return omega;
}

Eigen::VectorXd OrZero(const Eigen::VectorXd& v, Eigen::Index size) {
  return v.size() == 0 ? Eigen::VectorXd::Zero(size) : v;
}

// (M8)'s inverse of a: its SVD's singular values and gains, V diag(gain) U^T.
struct Inverse {
  Eigen::VectorXd sigma, gain, weak;
  Eigen::MatrixXd matrix;  // cols x rows of a
  double lambda = 0;
  int rank = 0;
};
Inverse DampedInverse(const Eigen::MatrixXd& a, double rank_tol, double damping, double eps, bool error_sized) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeThinU | Eigen::ComputeThinV);
  Inverse inv;
  inv.sigma = svd.singularValues();
  const Eigen::Index r = inv.sigma.size();
  inv.weak = svd.matrixV().col(r - 1);
  Eigen::Index big = 0;
  inv.weak.cwiseAbs().maxCoeff(&big);
  if (inv.weak[big] < 0) inv.weak = -inv.weak;
  const double cutoff = std::max(rank_tol * inv.sigma[0], 1e-300);
  const double lambda_user = damping * inv.sigma[0];
  double lambda2 = lambda_user * lambda_user;
  if (error_sized) lambda2 = std::max(lambda2, ErrorSizedDampingSquared(inv.sigma[r - 1], eps));  // (Q3)
  inv.lambda = std::sqrt(lambda2);
  inv.gain = Eigen::VectorXd::Zero(r);
  for (Eigen::Index i = 0; i < r; ++i)
    if (std::isfinite(inv.sigma[i]) && inv.sigma[i] > cutoff) {
      inv.gain[i] = lambda2 > 0 ? inv.sigma[i] / (inv.sigma[i] * inv.sigma[i] + lambda2) : 1.0 / inv.sigma[i];
      ++inv.rank;
    }
  inv.matrix = inv.rank > 0 ? Eigen::MatrixXd(svd.matrixV() * inv.gain.asDiagonal() * svd.matrixU().transpose())
                            : Eigen::MatrixXd::Zero(a.cols(), a.rows());
  return inv;
}

// (M12): one factor for every tool, so that each is within its limit (v_max <= 0: none).
void SaturateTools(const Eigen::VectorXd& raw, const Eigen::VectorXd& v_max, MultiPaCommand& c) {
  double scale = 1;
  for (Eigen::Index k = 0; k < v_max.size(); ++k) {
    const double n = raw.segment<3>(3 * k).norm();
    if (v_max[k] > 0 && n > v_max[k]) scale = std::min(scale, v_max[k] / n);
  }
  c.scale = scale;
  c.saturated = scale < 1;
  c.velocity = c.saturated ? Eigen::VectorXd(raw * scale) : raw;
}

MultiPaCommand FromSinglePoint(const PaCommand& one) {
  MultiPaCommand c;
  c.velocity = one.velocity;
  c.sigma = one.sigma;
  c.gain = one.gain;
  c.weak = one.weak;
  c.feedback = one.feedback;
  c.feedforward = one.feedforward;
  c.lambda = one.lambda;
  c.saturated = one.saturated;
  c.rank = one.rank;
  const double raw = (one.feedback + one.feedforward).norm();
  c.scale = one.saturated && raw > 0 ? one.velocity.norm() / raw : 1.0;
  return c;
}

}  // namespace

Eigen::VectorXd NormalisedWeights(const Eigen::VectorXd& weights, int num_features) {
  if (weights.size() == 0) return Eigen::VectorXd::Ones(num_features);
  if (weights.size() != num_features)
    SizeError("NormalisedWeights", "weights size", "0 or " + std::to_string(num_features) + " (F)", weights.size());
  for (Eigen::Index p = 0; p < weights.size(); ++p)
    if (!std::isfinite(weights[p]) || !(weights[p] > 0))
      throw std::invalid_argument("NormalisedWeights: weight of point " + std::to_string(p) +
                                  ": expected finite and > 0, got " + std::to_string(weights[p]));
  return weights / weights.maxCoeff();
}

namespace detail {

MultiPaCommand ComputeMultiPaCommandGeneral(const MultiPaInputs& in, const PaGains& gains) {
  const Sizes s = CheckInputs(in, gains);
  if (gains.saturation == PaSaturation::kSelective)
    throw std::invalid_argument("ComputeMultiPaCommandGeneral: saturation 'selective' is ComputePaCommand's only");
  const Eigen::VectorXd omega = RowScale(NormalisedWeights(in.weights, s.num_f));
  const Eigen::MatrixXd a = omega.asDiagonal() * in.gamma;
  const bool quasi_static = gains.law == PaLaw::kQuasiStatic;
  const Inverse inv = DampedInverse(a, gains.rank_tol, gains.damping, in.gamma_error, quasi_static);  // (M8)
  MultiPaCommand c;
  c.sigma = inv.sigma;
  c.gain = inv.gain;
  c.weak = inv.weak;
  c.lambda = inv.lambda;
  c.rank = inv.rank;
  Eigen::VectorXd raw;
  if (!quasi_static) {
    // (M10)
    const Eigen::VectorXd drift = gains.feedforward ? Eigen::VectorXd(OrZero(in.ind_r, in.gamma.rows()) / in.frame_dt)
                                                    : Eigen::VectorXd::Zero(in.gamma.rows());
    const Eigen::VectorXd fb = omega.cwiseProduct(gains.gp * in.error), ff = omega.cwiseProduct(drift);
    raw = -inv.matrix * (fb + ff);
    c.feedback = -inv.matrix * fb;
    c.feedforward = -inv.matrix * ff;
  } else {
    // (M9): (Q2), (Q4)
    const Eigen::VectorXd predicted = in.error + in.gamma * (in.frame_dt * OrZero(in.in_flight, in.gamma.cols()));
    c.feedback = -inv.matrix * omega.cwiseProduct(gains.gp * predicted);
    c.feedforward = Eigen::VectorXd::Zero(in.gamma.cols());
    raw = c.feedback;
  }
  SaturateTools(raw, in.v_max.size() == 0 ? Eigen::VectorXd::Constant(s.num_m, gains.v_max) : in.v_max, c);
  return c;
}

}  // namespace detail

MultiPaCommand ComputeMultiPaCommand(const MultiPaInputs& in, const PaGains& gains) {
  const Sizes s = CheckInputs(in, gains);
  if (s.num_f > 1 || s.num_m > 1) return detail::ComputeMultiPaCommandGeneral(in, gains);
  // F = M = 1: w^ = 1, Omega = I; the single-point law itself
  NormalisedWeights(in.weights, 1);  // (its check)
  PaInputs one;
  one.gamma_f = in.gamma;
  if (in.ind_r.size() != 0) one.ind_r_f = in.ind_r;
  one.error = in.error;
  one.frame_dt = in.frame_dt;
  one.gamma_error = in.gamma_error;
  if (in.in_flight.size() != 0) one.in_flight = in.in_flight;
  PaGains g = gains;
  if (in.v_max.size() != 0) g.v_max = in.v_max[0];
  return FromSinglePoint(ComputePaCommand(one, g));
}

Eigen::VectorXd ComputeMultiStaticDisplacement(const Eigen::MatrixXd& gamma_inf, const Eigen::VectorXd& error,
                                               const Eigen::VectorXd& weights, double rank_tol) {
  const Sizes s = CheckGamma("ComputeMultiStaticDisplacement", gamma_inf, error, weights);
  const Eigen::VectorXd w = NormalisedWeights(weights, s.num_f);
  if (s.num_f == 1 && s.num_m == 1)
    return ComputeStaticDisplacement(Eigen::Matrix3d(gamma_inf), Eigen::Vector3d(error), rank_tol);  // (6)
  const Eigen::VectorXd omega = RowScale(w);
  const Inverse inv = DampedInverse(omega.asDiagonal() * gamma_inf, rank_tol, 0.0, 0.0, false);
  return -inv.matrix * omega.cwiseProduct(error);  // (M11)
}

Eigen::VectorXd WeightedLeastSquaresResidual(const Eigen::MatrixXd& gamma, const Eigen::VectorXd& error,
                                             const Eigen::VectorXd& weights, double rank_tol) {
  return error + gamma * ComputeMultiStaticDisplacement(gamma, error, weights, rank_tol);  // (M13)
}

}  // namespace softservo

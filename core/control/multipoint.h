// The laws of controllers.h for F feature points and M manipulated points (the tools),
// on the stacked gamma (3F x 3M) of core/model/propagation_multi.h and
// static_gamma_multi.h. Derivation: docs/multipoint.md (M6)-(M13).
//
// Per-point weights w_p > 0 are normalised by the largest, w^_p = w_p / max_q w_q (the
// heaviest point weighs 1; with one point w^ = 1 exactly), Omega = diag(sqrt(w^_p) I_3).
// Every law is the damped least-squares solution of its stacked equation in Omega's
// metric, with the inverse of (Q3) applied to A = Omega Gamma:
//   A^# = V diag(g_i) U^T,  g_i = sigma_i / (sigma_i^2 + lambda^2) (1 / sigma_i when lambda = 0)
//   for sigma_i > max(rank_tol sigma_1, 1e-300), else 0, over the min(3F, 3M) singular values,
//   lambda^2 = max((damping sigma_1)^2, (Q3)'s lambda^2 at sigma_min = sigma_(min(3F,3M))).  (M8)
//   quasi-static (Q1)-(Q4): E^ = E + Gamma dt v_in-flight, v = -A^# Omega G_p E^            (M9)
//   paper (9):              v = -A^# Omega (G_p E + ^ind R / dt)                          (M10)
//   static (6):             Delta = -(Omega Gamma^inf)^+ Omega E  (rank_tol cut, no damping) (M11)
// F > M (and A of full column rank, lambda = 0): weighted least squares, the normal
// equations Gamma^T W (Gamma v + G_p E^) = 0; F < M (full row rank): the minimum-norm
// command, which meets the stacked equation exactly (the weights then drop out); F = M:
// Gamma^-1, the weights drop out too. The command is saturated by one factor for every tool,
// min(1, min_k v_max,k / |v_k|), so that its direction (and the feature motion it asks
// for) is kept (M12).
//
// F = M = 1: these are ComputePaCommand and ComputeStaticDisplacement themselves, called
// with the 3 x 3 blocks, so their bits are the single-point law's.
#pragma once

#include <Eigen/Core>

#include "core/control/controllers.h"

namespace softservo {

struct MultiPaInputs {
  Eigen::MatrixXd gamma;      // [-] (3F x 3M) the stacked gamma (one-frame or gamma^inf)
  Eigen::VectorXd ind_r;      // [m] (3F) the one-frame drift of every feature (kPaper); empty: 0
  Eigen::VectorXd error;      // [m] (3F) e_p = x_(f_p) - x_(f_p)^des, stacked
  Eigen::VectorXd weights;    // [-] (F) w_p > 0; empty: all 1
  double frame_dt = 1.0 / 30;  // [s] Delta t
  double gamma_error = 0;     // [-] eps of (Q3) for A = Omega Gamma (an absolute 2-norm); 0: none
  Eigen::VectorXd in_flight;  // [m/s] (3M) the command still being executed (Q2); empty: 0
  Eigen::VectorXd v_max;      // [m/s] (M) each tool's speed limit; empty: PaGains::v_max for every tool
};

struct MultiPaCommand {
  Eigen::VectorXd velocity;     // [m/s] (3M) the command, saturated
  Eigen::VectorXd sigma;        // (min(3F, 3M)) singular values of Omega Gamma, descending
  Eigen::VectorXd gain;         // the inverse's gain along each (0 where cut)
  Eigen::VectorXd weak;         // (3M) right singular vector of the smallest (largest |component| > 0)
  Eigen::VectorXd feedback;     // [m/s] (3M) -A^# Omega G_p E (quasi-static: E^), unsaturated
  Eigen::VectorXd feedforward;  // [m/s] (3M) -A^# Omega ^ind R / dt (kPaper with it), unsaturated
  double lambda = 0;            // [-] the damping used (absolute, in A's units)
  double scale = 1;             // the saturation factor applied to every tool (1: none)
  bool saturated = false;       // scale < 1
  int rank = 0;                 // singular values kept
};

// (M8)-(M10), (M12) per PaGains::law. Throws std::invalid_argument, naming the argument,
// the size expected and the size given, on inconsistent sizes, on a weight that is not
// finite and > 0, and for PaSaturation::kSelective with F or M > 1 (not generalised).
MultiPaCommand ComputeMultiPaCommand(const MultiPaInputs& in, const PaGains& gains);

// (M11): -(Omega Gamma^inf)^+ Omega E [m] (3M). Throws as ComputeMultiPaCommand.
Eigen::VectorXd ComputeMultiStaticDisplacement(const Eigen::MatrixXd& gamma_inf, const Eigen::VectorXd& error,
                                               const Eigen::VectorXd& weights = {}, double rank_tol = 1e-3);

// w^_p = w_p / max_q w_q (F); empty weights: F ones. Throws on a weight not finite and > 0.
Eigen::VectorXd NormalisedWeights(const Eigen::VectorXd& weights, int num_features);

// The settled error the law drives to with gamma fixed (M13): the weighted least-squares
// residual r = E - Gamma (Omega Gamma)^+ Omega E (3F) (rank_tol cut); Omega r is orthogonal
// to the range of Omega Gamma, and r = 0 when E is in Gamma's range. |Omega r| is the
// smallest weighted error any tool motion reaches to first order.
Eigen::VectorXd WeightedLeastSquaresResidual(const Eigen::MatrixXd& gamma, const Eigen::VectorXd& error,
                                             const Eigen::VectorXd& weights = {}, double rank_tol = 1e-3);

namespace detail {
// (M8)-(M10), (M12) on dynamic matrices whatever F and M (ComputeMultiPaCommand sends
// F = M = 1 to ComputePaCommand instead): the tests hold it to ComputePaCommand.
MultiPaCommand ComputeMultiPaCommandGeneral(const MultiPaInputs& in, const PaGains& gains);
}  // namespace detail

}  // namespace softservo

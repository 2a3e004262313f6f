// Controllers of the indirect positioning task. Each is a pure function of what it is
// given; a law with memory (static, PID, Broyden) takes it as an explicit state struct.
// All velocities are of the manipulated point, in the frame the error is expressed in.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <iterator>
#include <string>

#include "core/util/enum_names.h"

namespace softservo {

// SVD pseudo-inverse; singular values below rel_tol * sigma_max (or below abs 1e-300)
// are treated as zero. `rank` (optional) receives the number kept. Never NaN.
Eigen::Matrix3d PseudoInverse(const Eigen::Matrix3d& a, double rel_tol, int* rank = nullptr);

// Damped least-squares inverse (Nakamura & Hanafusa 1986; Wampler 1986):
//   a^# = V diag(sigma_i / (sigma_i^2 + lambda^2)) U^T,  lambda = rel_damping * sigma_max,
// the minimiser of |a v - y|^2 + lambda^2 |v|^2. Its gain along a direction is at most
// 1 / (2 lambda), where a^+ has 1 / sigma_min. rel_damping = 0 is PseudoInverse exactly.
Eigen::Matrix3d DampedPseudoInverse(const Eigen::Matrix3d& a, double rel_tol, double rel_damping,
                                    int* rank = nullptr);

// Scales v down (direction kept) so that |v| <= v_max. v_max <= 0: no limit.
Eigen::Vector3d SaturateNorm(const Eigen::Vector3d& v, double v_max);

// Which form of law (9) PA runs (docs/findings.md#law):
//   kPaper: (9) as the paper writes it, xdot_m = -gamma_f^+ (G_p e + ^ind r_f / Delta t),
//     with the options feedforward (the drift term) and damping (gamma^#);
//   kQuasiStatic: the law consistent with gamma_f = gamma^inf_f (Q1)-(Q4) below.
enum class PaLaw { kPaper, kQuasiStatic };
inline constexpr EnumName<PaLaw> kPaLawNames[] = {{PaLaw::kPaper, "paper"}, {PaLaw::kQuasiStatic, "quasi-static"}};
static_assert(NamesEveryValue(kPaLawNames));
constexpr const char* PaLawName(PaLaw law) { return NameOf(kPaLawNames, law); }
// "paper" or "quasi-static"; throws std::invalid_argument naming the choices otherwise.
PaLaw ParsePaLaw(const std::string& name);

// How PA's command is saturated at v_max (docs/findings.md#selective-saturation):
//   kNorm: the whole command scaled down by its norm (direction kept), (Q4);
//   kSelective: selectively damped least squares (Buss & Kim 2005) — each singular
//     direction's part phi_i = -g_i (u_i . b) v_i of the command (b the vector the inverse
//     is applied to, g_i the inverse's gain) clamped at its own limit
//     gamma_i = min(1, 1 / M_i) v_max, M_i = g_i sum_j |V_ji| rho_j (rho_j = |column j of
//     gamma_f|: M_i bounds the feature speed a unit of direction i's demand makes; N_i = 1
//     for one feature point), then the sum clamped by its norm at v_max. B&K clamp by the
//     max-abs norm of the joint vector; here the tool's speed limit is a 2-norm, so both
//     clamps are 2-norms.
enum class PaSaturation { kNorm, kSelective };
inline constexpr EnumName<PaSaturation> kPaSaturationNames[] = {{PaSaturation::kNorm, "norm"},
                                                                {PaSaturation::kSelective, "selective"}};
static_assert(NamesEveryValue(kPaSaturationNames));
constexpr const char* PaSaturationName(PaSaturation saturation) {
  return NameOf(kPaSaturationNames, saturation);
}
// "norm" or "selective"; throws std::invalid_argument naming the choices otherwise.
PaSaturation ParsePaSaturation(const std::string& name);

struct PaGains {
  double gp = 0.7;          // [1/s] G_p of (9)
  double rank_tol = 1e-3;   // relative singular-value tolerance of gamma_f^+
  double v_max = 0.05;      // [m/s] velocity saturation
  bool feedforward = true;  // include ^ind r_f / Delta t (false: the feedback term only); kPaper only
  double damping = 0.0;     // lambda / sigma_max of the damped inverse (0: the paper's gamma_f^+)
  PaLaw law = PaLaw::kPaper;
  PaSaturation saturation = PaSaturation::kNorm;
};

// Law (9) made consistent with gamma^inf (kQuasiStatic; derivation in
// docs/findings.md#law):
//   (Q1) no one-frame drift: gamma^inf already is the settled response, so the drift the
//        model still makes toward it (and f_c's pull toward the truth) is not added again;
//        at equilibrium the static counterpart of ^ind r_f is zero;
//   (Q2) the command in flight (a command delay): e_hat = e + gamma_f Delta t v_inflight,
//        the error once the command being executed has had its settled effect;
//   (Q3) the inverse damped where gamma_f is not resolved (Chiaverini 1997):
//        lambda^2 = (1 - (sigma_min / eps)^2) eps^2 when sigma_min < eps, else 0, with eps
//        the estimated error of gamma_f itself (PaInputs::gamma_error); combined with the
//        user's damping as lambda^2 = max(lambda_user^2, lambda_eps^2);
//   (Q4) xdot_m = -gamma_f^{#lambda} G_p e_hat, saturated by its norm at v_max
//        (PaGains::saturation: or per singular direction, kSelective).
struct PaInputs {
  Eigen::Matrix3d gamma_f = Eigen::Matrix3d::Zero();
  Eigen::Vector3d ind_r_f = Eigen::Vector3d::Zero();   // [m] the one-frame drift
  Eigen::Vector3d error = Eigen::Vector3d::Zero();     // [m] e = x_f - x_f^des
  double frame_dt = 1.0 / 30;                          // [s] Delta t
  double gamma_error = 0;                              // [-] eps of (Q3), an absolute 2-norm; 0: none
  Eigen::Vector3d in_flight = Eigen::Vector3d::Zero();  // [m/s] the command still being executed (Q2)
};
// The command and its parts, for the record (timeseries.csv): all velocities [m/s].
struct PaCommand {
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();  // the command, saturated
  Eigen::Vector3d sigma = Eigen::Vector3d::Zero();     // singular values of gamma_f, descending
  Eigen::Vector3d gain = Eigen::Vector3d::Zero();      // the inverse's gain along each (0 where cut)
  Eigen::Vector3d weak = Eigen::Vector3d::Zero();      // right singular vector of sigma_3 (largest |component| > 0)
  Eigen::Vector3d feedback = Eigen::Vector3d::Zero();     // -inv G_p e (kQuasiStatic: G_p e_hat), unsaturated
  Eigen::Vector3d feedforward = Eigen::Vector3d::Zero();  // -inv ^ind r_f / Delta t (kPaper with it), unsaturated
  double lambda = 0;       // [-] the damping used (absolute, in gamma's units)
  bool saturated = false;  // kNorm: |unsaturated command| > v_max; kSelective: any clamp acted
  int rank = 0;            // singular values kept
};
// Either law of PaGains::law. kPaper's velocity is ComputePaVelocity's, bit for bit.
PaCommand ComputePaCommand(const PaInputs& in, const PaGains& gains);

// (Q3)'s damping for a smallest singular value sigma_min and a gamma error eps (both
// absolute): (1 - (sigma_min / eps)^2) eps^2 below eps, 0 at or above it (and for eps <= 0).
double ErrorSizedDampingSquared(double sigma_min, double eps);

// Law (9): xdot_m = -gamma_f^+ (G_p e + ^ind r_f / Delta t); with gains.damping > 0 the
// damped inverse gamma_f^# replaces gamma_f^+ (an option beyond the paper).
// error e = x_f - x_f^des [m]; ind_r_f [m]; frame_dt = Delta t [s].
Eigen::Vector3d ComputePaVelocity(const Eigen::Matrix3d& gamma_f, const Eigen::Vector3d& ind_r_f,
                                  const Eigen::Vector3d& error, double frame_dt, const PaGains& gains,
                                  int* rank = nullptr);

// Law (6), static manipulation: Delta_m = -(gamma^inf_f)^+ e, applied once per
// equilibrium. Returns the displacement [m].
Eigen::Vector3d ComputeStaticDisplacement(const Eigen::Matrix3d& gamma_inf_f, const Eigen::Vector3d& error,
                                          double rank_tol = 1e-3);

// Law (6) run as a sequence of static steps (III-A): wait until the feature is still (an
// equilibrium), then move the manipulated point by Delta_m = -(gamma^inf_f)^+ e at up to
// v_max, then wait again. Two pure functions on an explicit state: StaticLawVelocity
// (the control step of a valid frame) and StaticLawMoved (after the act step of every
// frame).
struct StaticLawGains {
  double settle_speed = 1e-4;       // [m/s] a frame is still when |dx_f/dt| is below this
  int still_frames = 3;             // still frames in a row that make an equilibrium
  double done_displacement = 1e-7;  // [m] a move is over once less than this remains
};
struct StaticLawState {
  bool waiting = true;                                     // false: moving
  int still_frames = 0;                                    // still frames in a row so far
  Eigen::Vector3d remaining = Eigen::Vector3d::Zero();     // [m] Delta_m still to make
  Eigen::Vector3d prev_feature = Eigen::Vector3d::Zero();  // [m] x_f of the last call
};
// x_f: the measured feature [m]; error e = x_f - x_f^des [m]. In a wait, a frame is still
// when |x_f - prev_feature| / frame_dt < settle_speed (first_frame: the run's first frame,
// speed 0); after still_frames still frames with |e| >= band, gamma_inf() (gamma^inf_f at
// the current model state, asked for only then) gives the move -(gamma^inf_f)^+ e
// (pa.rank_tol). Moving: returns (remaining - in_flight) / frame_dt saturated at pa.v_max
// (the law shares PA's rank_tol and v_max), and waits again once
// |remaining - in_flight| < done_displacement. `in_flight` [m]: the displacement of the
// command still being executed (a command delay; zero without one), not yet in remaining.
Eigen::Vector3d StaticLawVelocity(const StaticLawGains& gains, const PaGains& pa, double band,
                                  StaticLawState& state, const Eigen::Vector3d& x_f,
                                  const Eigen::Vector3d& error, double frame_dt, bool first_frame,
                                  const std::function<Eigen::Matrix3d()>& gamma_inf,
                                  const Eigen::Vector3d& in_flight = Eigen::Vector3d::Zero());
// The tool really moved by `moved` [m] this frame: while moving, remaining -= moved.
void StaticLawMoved(StaticLawState& state, const Eigen::Vector3d& moved);

// PID of Wada / Shibata: xdot_m = -(G_p e + G_d de/dt + G_i int e).
struct PidGains {
  double gp = 0.7;            // [1/s]
  double gi = 0.0;            // [1/s^2]
  double gd = 0.0;            // [-]
  double integral_limit = 0.05;  // [m s] per component clamp of int e (anti-windup)
  double v_max = 0.05;        // [m/s]
};
struct PidState {
  Eigen::Vector3d integral = Eigen::Vector3d::Zero();    // [m s]
  Eigen::Vector3d prev_error = Eigen::Vector3d::Zero();  // [m]
  bool has_prev = false;
};
// Anti-windup: the integral is clamped and is not advanced in a frame whose command
// saturates (conditional integration).
Eigen::Vector3d ComputePidVelocity(const PidGains& gains, PidState& state, const Eigen::Vector3d& error,
                                   double frame_dt);

// Model-free baseline (refs [5]-[7]): deformation Jacobian J_hat (dx_f = J_hat dx_m)
// estimated online with Broyden's rank-one update, xdot_m = -J_hat^+ G_p e.
struct BroydenGains {
  double gp = 0.7;           // [1/s]
  double alpha = 0.5;        // Broyden step in (0, 1]
  double min_motion = 1e-5;  // [m] no update below this manipulated motion
  double rank_tol = 1e-3;
  double v_max = 0.05;       // [m/s]
};
struct BroydenState {
  Eigen::Matrix3d jacobian = Eigen::Matrix3d::Identity();  // initial guess
  Eigen::Vector3d prev_x_f = Eigen::Vector3d::Zero(), prev_x_m = Eigen::Vector3d::Zero();
  bool has_prev = false;
};
// x_f, x_m: current measured feature and manipulated positions [m].
Eigen::Vector3d ComputeBroydenVelocity(const BroydenGains& gains, BroydenState& state,
                                       const Eigen::Vector3d& x_f, const Eigen::Vector3d& x_m,
                                       const Eigen::Vector3d& error);

}  // namespace softservo

// Controllers of the indirect positioning task. Each is a pure function of what it is
// given; a law with memory (static, PID, Broyden) takes it as an explicit state struct.
// All velocities are of the manipulated point, in the frame the error is expressed in.
#pragma once

#include <Eigen/Core>
#include <functional>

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

struct PaGains {
  double gp = 0.7;          // [1/s] G_p of (9)
  double rank_tol = 1e-3;   // relative singular-value tolerance of gamma_f^+
  double v_max = 0.05;      // [m/s] velocity saturation
  bool feedforward = true;  // include ^ind r_f / Delta t (false: the feedback term only)
  double damping = 0.0;     // lambda / sigma_max of the damped inverse (0: the paper's gamma_f^+)
};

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
// (pa.rank_tol). Moving: returns remaining / frame_dt saturated at pa.v_max (the law
// shares PA's rank_tol and v_max), and waits again once |remaining| < done_displacement.
Eigen::Vector3d StaticLawVelocity(const StaticLawGains& gains, const PaGains& pa, double band,
                                  StaticLawState& state, const Eigen::Vector3d& x_f,
                                  const Eigen::Vector3d& error, double frame_dt, bool first_frame,
                                  const std::function<Eigen::Matrix3d()>& gamma_inf);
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

// The law consistent with gamma^inf (PaLaw::kQuasiStatic, (Q1)-(Q4) of
// core/control/controllers.h; docs/findings.md#law) against closed forms, and the
// mechanism of docs/findings.md#law on a two-mode plant where it can be computed.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <cmath>
#include <random>
#include <vector>

#include "core/control/controllers.h"
#include "core/loop/closed_loop.h"

namespace softservo {
namespace {

// A rotation from a seeded random matrix (QR), for matrices with a known SVD.
Eigen::Matrix3d RandomRotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Matrix3d a;
  for (int i = 0; i < 9; ++i) a(i / 3, i % 3) = n(rng);
  Eigen::HouseholderQR<Eigen::Matrix3d> qr(a);
  Eigen::Matrix3d q = qr.householderQ();
  if (q.determinant() < 0) q.col(0) = -q.col(0);
  return q;
}

TEST(PaLaw, NamesParseAndPrint) {
  for (const auto& [law, name] : kPaLawNames) {
    EXPECT_EQ(ParsePaLaw(name), law);
    EXPECT_STREQ(PaLawName(law), name);
  }
  try {
    ParsePaLaw("consistent");
    FAIL() << "an unknown name parsed";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "PA law: expected one of paper, quasi-static, got 'consistent'");
  }
}

// (Q3): lambda^2 = (1 - (s/eps)^2) eps^2 below eps, zero at and above it (continuous
// there), eps^2 at s = 0, decreasing in s; no damping without an error estimate.
TEST(PaLaw, ErrorSizedDampingClosedForm) {
  const double eps = 0.02;
  EXPECT_EQ(ErrorSizedDampingSquared(0.0, eps), eps * eps);
  EXPECT_EQ(ErrorSizedDampingSquared(eps, eps), 0.0);
  EXPECT_EQ(ErrorSizedDampingSquared(0.5, eps), 0.0);
  EXPECT_EQ(ErrorSizedDampingSquared(0.001, 0.0), 0.0);
  EXPECT_NEAR(ErrorSizedDampingSquared(0.01, eps), 0.75 * eps * eps, 1e-18);
  EXPECT_LT(ErrorSizedDampingSquared(eps * (1 - 1e-9), eps), 3e-9 * eps * eps);  // continuous at eps
  double prev = 1;
  for (double s = 0; s < eps; s += eps / 64) {
    const double l2 = ErrorSizedDampingSquared(s, eps);
    EXPECT_LT(l2, prev);
    prev = l2;
  }
}

// The inverse on a matrix with a known weak direction and a known error: gamma =
// U diag(1, 0.4, 0.003) V^T, the true map gamma + E with |E| = eps. With gamma^+ some
// such E makes gamma_true gamma^+ indefinite with an eigenvalue of -(eps - s3)/s3 (the
// weak direction's sign flipped: local stability lost, Chaumette & Hutchinson 2006);
// with (Q3)'s inverse every E of that size moves gamma_true gamma^# by at most
// eps/(2 lambda) <= 1/(2 sqrt(1 - (s3/eps)^2)) from the PSD gamma gamma^#, so its
// symmetric part keeps every eigenvalue above -0.51. The strong directions keep their
// gain within 0.1 % of 1/sigma.
TEST(PaLaw, InverseSizedToTheErrorOfGamma) {
  std::mt19937 rng(7);
  const Eigen::Matrix3d u = RandomRotation(rng), v = RandomRotation(rng);
  const Eigen::Vector3d sigma(1.0, 0.4, 0.003);
  const Eigen::Matrix3d gamma = u * sigma.asDiagonal() * v.transpose();
  const double eps = 0.02;
  PaGains g;
  g.law = PaLaw::kQuasiStatic;
  g.v_max = 0;
  PaInputs in;
  in.gamma_f = gamma;
  in.gamma_error = eps;
  const PaCommand c = ComputePaCommand(in, g);
  EXPECT_NEAR(c.sigma[2], 0.003, 1e-15);
  EXPECT_NEAR(c.lambda, eps * std::sqrt(1 - std::pow(0.003 / eps, 2)), 1e-15);
  EXPECT_LE(c.gain[2], 1 / (2 * c.lambda) + 1e-12);
  EXPECT_NEAR(c.gain[0], 1.0, 1e-3);
  EXPECT_NEAR(c.gain[1] * 0.4, 1.0, 3e-3);
  EXPECT_NEAR(std::abs(c.weak.dot(v.col(2))), 1.0, 1e-12);
  const Eigen::Matrix3d damped = v * c.gain.asDiagonal() * u.transpose();
  const Eigen::Matrix3d plain = PseudoInverse(gamma, 1e-3);
  // the worst E for gamma^+: the weak singular value taken to s3 - eps
  const Eigen::Matrix3d flip = -eps * u.col(2) * v.col(2).transpose();
  const Eigen::Vector3d plain_eig = ((gamma + flip) * plain).eigenvalues().real();
  EXPECT_NEAR(plain_eig.minCoeff(), -(eps - 0.003) / 0.003, 1e-9);
  std::normal_distribution<double> n(0, 1);
  double worst = 1;
  for (int trial = 0; trial < 2000; ++trial) {
    Eigen::Matrix3d e;
    for (int i = 0; i < 9; ++i) e(i / 3, i % 3) = n(rng);
    if (trial == 0) e = flip;
    e *= eps / Eigen::JacobiSVD<Eigen::Matrix3d>(e).singularValues()[0];
    const Eigen::Matrix3d m = (gamma + e) * damped;
    const double low = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(0.5 * (m + m.transpose())).eigenvalues()[0];
    worst = std::min(worst, low);
  }
  EXPECT_GT(worst, -0.51);
  // the flip itself: the weak direction's gain (s3 - eps) s3 / (s3^2 + lambda^2), where gamma^+ had -5.67
  const Eigen::Vector3d damped_eig = ((gamma + flip) * damped).eigenvalues().real();
  EXPECT_NEAR(damped_eig.minCoeff(), (0.003 - eps) * 0.003 / (0.003 * 0.003 + c.lambda * c.lambda), 1e-9);
  EXPECT_LT(worst, damped_eig.minCoeff() + 1e-9);
}

// (Q1), (Q2), (Q4) on an invertible gamma without damping: the drift does not enter, and
// the command in flight is counted as its settled effect: v = -G_p gamma^-1 e - G_p Delta t v_in.
TEST(PaLaw, QuasiStaticCommandClosedForm) {
  Eigen::Matrix3d gamma;
  gamma << 0.8, 0.1, -0.05, 0.02, 0.5, 0.1, 0.0, -0.1, 0.3;
  PaGains g;
  g.law = PaLaw::kQuasiStatic;
  g.v_max = 0;
  PaInputs in;
  in.gamma_f = gamma;
  in.error = Eigen::Vector3d(2e-3, -1e-3, 3e-3);
  in.in_flight = Eigen::Vector3d(0.01, -0.02, 0.005);
  const Eigen::Vector3d expected = -g.gp * gamma.inverse() * in.error - g.gp * in.frame_dt * in.in_flight;
  const PaCommand c = ComputePaCommand(in, g);
  EXPECT_LT((c.velocity - expected).norm(), 1e-14);
  EXPECT_EQ(c.lambda, 0.0);
  in.ind_r_f = Eigen::Vector3d(1e-3, 2e-3, -1e-3);
  EXPECT_EQ(ComputePaCommand(in, g).velocity, c.velocity);
  EXPECT_TRUE(ComputePaCommand(in, g).feedforward.isZero());
  g.v_max = 0.005;
  const PaCommand s = ComputePaCommand(in, g);
  EXPECT_TRUE(s.saturated);
  EXPECT_NEAR(s.velocity.norm(), 0.005, 1e-15);
}

TEST(PaLaw, SaturationNamesParseAndPrint) {
  for (const auto& [saturation, name] : kPaSaturationNames) {
    EXPECT_EQ(ParsePaSaturation(name), saturation);
    EXPECT_STREQ(PaSaturationName(saturation), name);
  }
  EXPECT_THROW(ParsePaSaturation("sdls"), std::invalid_argument);
}

// Selective saturation (Buss & Kim) on gamma = U diag(s) V^T with a known SVD:
// below every limit it is the unsaturated command (the norm clamp's too); a demand along
// the weak direction is clamped at that direction's own limit min(1, 1/M_3) v_max,
// M_3 = (1/s_3) sum_j |V_j3| |gamma col j|, while the strong direction's part is left
// whole — where the norm clamp shrinks both.
TEST(PaLaw, SelectiveSaturationClampsEachDirectionAtItsOwnLimit) {
  std::mt19937 rng(5);
  const Eigen::Matrix3d u = RandomRotation(rng), v = RandomRotation(rng);
  const Eigen::Vector3d s(0.9, 0.5, 0.05);
  const Eigen::Matrix3d gamma = u * s.asDiagonal() * v.transpose();
  PaGains g;
  g.law = PaLaw::kQuasiStatic;
  g.v_max = 0.05;
  PaInputs in;
  in.gamma_f = gamma;
  // small: no clamp acts, both saturations give the unsaturated command
  in.error = 1e-4 * u.col(0) + 1e-5 * u.col(2);
  g.saturation = PaSaturation::kSelective;
  const PaCommand small = ComputePaCommand(in, g);
  EXPECT_FALSE(small.saturated);
  const Eigen::Vector3d exact = -g.gp * gamma.inverse() * in.error;
  EXPECT_LT((small.velocity - exact).norm(), 1e-15);
  g.saturation = PaSaturation::kNorm;
  EXPECT_LT((ComputePaCommand(in, g).velocity - exact).norm(), 1e-15);
  // a large demand along the weak direction, a small one along the strong one
  const double a1 = 0.01, a3 = 0.02;  // |phi_1| = gp a1 / s1 = 7.8 mm/s, |phi_3| = gp a3 / s3 = 280 mm/s
  in.error = a1 * u.col(0) + a3 * u.col(2);
  g.saturation = PaSaturation::kSelective;
  const PaCommand sel = ComputePaCommand(in, g);
  EXPECT_TRUE(sel.saturated);
  double m3 = 0;
  for (int j = 0; j < 3; ++j) m3 += std::abs(v(j, 2)) * gamma.col(j).norm() / s[2];
  ASSERT_GT(m3, 1.0);  // the triangle inequality: M_i >= 1 for the undamped inverse
  const double limit3 = g.v_max / m3;
  const Eigen::Vector3d phi1 = -g.gp * a1 / s[0] * v.col(0);
  const Eigen::Vector3d phi3 = -limit3 * v.col(2);  // the sign of -g_3 (u_3 . b) v_3
  Eigen::Vector3d expected = phi1 + phi3;
  if (expected.norm() > g.v_max) expected *= g.v_max / expected.norm();
  EXPECT_LT((sel.velocity - expected).norm(), 1e-15);
  // the norm clamp: the same direction as the raw command, so the strong part shrinks by
  // the same factor as the weak one (280 mm/s → 50: a factor ~5.6)
  g.saturation = PaSaturation::kNorm;
  const PaCommand nrm = ComputePaCommand(in, g);
  EXPECT_NEAR(nrm.velocity.norm(), g.v_max, 1e-15);
  EXPECT_LT(std::abs(nrm.velocity.dot(v.col(0))), 0.25 * std::abs(sel.velocity.dot(v.col(0))));
  EXPECT_GT((nrm.velocity - sel.velocity).norm(), 1e-3);
}

// The paper's law through ComputePaCommand is ComputePaVelocity bit for bit, and its
// parts add up to the unsaturated command.
TEST(PaLaw, PaperLawIsComputePaVelocityBitForBit) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 500; ++trial) {
    PaInputs in;
    for (int i = 0; i < 9; ++i) in.gamma_f(i / 3, i % 3) = n(rng) * (i % 4 == 0 ? 1.0 : 0.1);
    if (trial % 7 == 0) in.gamma_f.col(2) *= 1e-4;
    for (int i = 0; i < 3; ++i) {
      in.ind_r_f[i] = 1e-4 * n(rng);
      in.error[i] = 1e-2 * n(rng);
    }
    in.gamma_error = 0.05;  // not used by the paper's law
    PaGains g;
    g.feedforward = trial % 2 == 0;
    g.damping = trial % 3 == 0 ? 0.05 : 0.0;
    g.v_max = trial % 5 == 0 ? 0.0 : 0.05;
    int rank = -1;
    const Eigen::Vector3d v = ComputePaVelocity(in.gamma_f, in.ind_r_f, in.error, in.frame_dt, g, &rank);
    const PaCommand c = ComputePaCommand(in, g);
    ASSERT_EQ(c.velocity, v) << trial;
    EXPECT_EQ(c.rank, rank);
    const Eigen::Vector3d parts = c.feedback + c.feedforward;
    if (!c.saturated) {
      EXPECT_LT((parts - v).norm(), 1e-9 * (1 + v.norm())) << trial;
    }
    if (!g.feedforward) {
      EXPECT_TRUE(c.feedforward.isZero());
    }
  }
}

// The mechanism (docs/findings.md#law) on a plant where it has a closed form: the
// feature relaxes toward its equilibrium y = G m by a share beta a frame,
// x_{b+1} = x_b + beta (y_{b+1} - x_b), and the model knows that lag exactly
// (^ind r_f = beta (y_b - x_b), the one-frame drift with the tool held), but its
// gamma^inf underestimates the weak direction's sigma tenfold (M = G gammahat^-1 has an
// eigenvalue 10). With the drift term the lag mode is multiplied by
// (1 - beta)(1 - beta mu) each frame = -1.4 for beta = 0.3, mu = 10: it diverges and the
// command flips sign frame to frame; without it (Q1) the lag mode decays as (1 - beta)
// and e as (1 - G_p Delta t mu) <= 1: the run converges.
struct LagPlantRun {
  double final_error = 0;  // [m] |e| after the run
  int weak_sign_flips = 0;
};
LagPlantRun RunLagPlant(PaLaw law, bool feedforward) {
  const Eigen::Matrix3d g_true = Eigen::Vector3d(0.9, 0.6, 0.01).asDiagonal();
  const Eigen::Matrix3d g_model = Eigen::Vector3d(0.9, 0.6, 0.001).asDiagonal();
  const double beta = 0.3, dt = 1.0 / 30;
  PaGains gains;
  gains.law = law;
  gains.feedforward = feedforward;
  gains.v_max = 0;
  Eigen::Vector3d m = Eigen::Vector3d::Zero(), x = Eigen::Vector3d::Zero();
  const Eigen::Vector3d desired(3e-3, -2e-3, 1e-5);
  std::vector<FrameRecord> frames;
  for (int b = 0; b < 600; ++b) {
    const Eigen::Vector3d y = g_true * m;
    PaInputs in;
    in.gamma_f = g_model;
    in.ind_r_f = beta * (y - x);
    in.error = x - desired;
    in.frame_dt = dt;
    const PaCommand c = ComputePaCommand(in, gains);
    FrameRecord rec;
    rec.t = b * dt;
    rec.velocity = c.velocity;
    rec.weak_direction = c.weak;
    frames.push_back(rec);
    m += dt * c.velocity;
    x += beta * (g_true * m - x);
    if (!x.allFinite() || x.norm() > 1) break;
  }
  return {(x - desired).norm(), ComputeCommandStats(frames, 5.0).weak_sign_flips};
}

TEST(PaLaw, DriftThroughTheStaticInverseDivergesWhereTheConsistentLawConverges) {
  const LagPlantRun paper = RunLagPlant(PaLaw::kPaper, true);
  const LagPlantRun no_drift = RunLagPlant(PaLaw::kPaper, false);
  const LagPlantRun consistent = RunLagPlant(PaLaw::kQuasiStatic, true);
  EXPECT_GT(paper.final_error, 1e-2);  // diverged
  EXPECT_GT(paper.weak_sign_flips, 20);  // it flips frame to frame until it leaves the 1 m box
  EXPECT_LT(consistent.final_error, 1e-7);
  EXPECT_EQ(consistent.final_error, no_drift.final_error);  // (Q1) is the feedback term alone
  EXPECT_EQ(consistent.weak_sign_flips, 0);
}

// The static law (6) with a command delay: the displacement still in flight is not
// commanded again. A move of R = 3 mm at v_max = 60 mm/s (2 mm a frame of 1/30 s), the
// tool making each command one frame late: it commands 2 mm, then the 1 mm left beyond
// the 2 mm in flight, then waits - 3 mm in all; counting only the executed motion it
// would command 2 + 2 + 1 = 5 mm.
TEST(PaLaw, StaticLawCountsTheCommandInFlight) {
  StaticLawGains gains;
  PaGains pa;
  pa.v_max = 0.06;
  const double dt = 1.0 / 30;
  StaticLawState s;
  s.waiting = false;
  s.remaining = Eigen::Vector3d(3e-3, 0, 0);
  auto no_gamma = [] { return Eigen::Matrix3d::Identity(); };
  Eigen::Vector3d in_flight = Eigen::Vector3d::Zero(), commanded = Eigen::Vector3d::Zero();
  for (int b = 0; b < 6; ++b) {
    const Eigen::Vector3d v = StaticLawVelocity(gains, pa, 1e-3, s, Eigen::Vector3d::Zero(),
                                                Eigen::Vector3d::Zero(), dt, false, no_gamma, in_flight);
    commanded += dt * v;
    StaticLawMoved(s, in_flight);  // the tool made the command of the frame before
    in_flight = dt * v;
  }
  EXPECT_NEAR(commanded.x(), 3e-3, 1e-15);
  EXPECT_TRUE(s.waiting);
}

// summary.json's command statistics over a window of valid frames.
TEST(PaLaw, CommandStatsCountOverTheWindow) {
  std::vector<FrameRecord> frames;
  for (int b = 0; b < 10; ++b) {
    FrameRecord f;
    f.t = b * 0.1;
    f.weak_direction = Eigen::Vector3d::UnitZ();
    f.velocity = Eigen::Vector3d(0, 0, b % 2 == 0 ? 0.01 : -0.01);
    if (b == 5) f.velocity.z() = 0;  // too small to count: the flip is taken across it
    f.command_saturated = b >= 6;
    f.command_feedback = Eigen::Vector3d(0, 0, 0.03);
    f.command_feedforward = Eigen::Vector3d(0, 0, b >= 6 ? -0.01 : 0.0);
    f.sensing_valid = b != 9;
    frames.push_back(f);
  }
  const CommandStats all = ComputeCommandStats(frames, 100);
  EXPECT_EQ(all.frames, 9);
  EXPECT_NEAR(all.saturated_fraction, 3.0 / 9, 1e-15);
  EXPECT_EQ(all.weak_sign_flips, 6);  // 0..8 without 5: + - + - + (+) - +, no flip from 4 to 6
  EXPECT_NEAR(all.feedforward_weak_share, 0.03 / (9 * 0.03 + 0.03), 1e-15);
  const CommandStats last = ComputeCommandStats(frames, 0.35);  // t >= 0.55: frames 6, 7, 8
  EXPECT_EQ(last.frames, 3);
  EXPECT_EQ(last.weak_sign_flips, 2);
  EXPECT_NEAR(last.saturated_fraction, 1.0, 1e-15);
}

}  // namespace
}  // namespace softservo

// The laws on the stacked gamma (core/control/multipoint.h, docs/multipoint.md
// (M6)-(M13)): F = M = 1 bit for bit the single-point law; weighted least squares for
// F > M against closed forms (consistent targets: zero residual; inconsistent: the weighted
// mean, and the normal equations); minimum norm for F < M; the error-sized damping on
// the stacked gamma; one saturation factor for every tool; the refusals.
#include "core/control/multipoint.h"

#include <Eigen/Cholesky>
#include <Eigen/SVD>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace softservo {
namespace {

// A deterministic, well-conditioned 3F x 3M matrix (no random generator).
Eigen::MatrixXd Gamma(int f, int m, double seed) {
  Eigen::MatrixXd g(3 * f, 3 * m);
  for (int r = 0; r < g.rows(); ++r)
    for (int c = 0; c < g.cols(); ++c) g(r, c) = std::sin(seed + 1.7 * r + 0.9 * c * c + 0.3 * r * c);
  for (int i = 0; i < std::min(g.rows(), g.cols()); ++i) g(i, i) += 2.0;
  return g;
}

Eigen::VectorXd Vec(int n, double seed, double scale) {
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v[i] = scale * std::cos(seed + 2.3 * i);
  return v;
}

PaGains Gains(PaLaw law) {
  PaGains g;
  g.law = law;
  g.v_max = 1e3;  // unsaturated unless a test says otherwise
  return g;
}

// F = M = 1: ComputeMultiPaCommand is ComputePaCommand bit for bit, for both laws, with
// and without the drift term, the error-sized and the user's damping, a command in
// flight, saturation by norm and selective, a weight (any weight: normalised to 1);
// ComputeMultiStaticDisplacement is ComputeStaticDisplacement's.
TEST(MultiPointLaw, OnePointAndOneToolIsTheSinglePointLawBitForBit) {
  int cases = 0;
  for (const PaLaw law : {PaLaw::kPaper, PaLaw::kQuasiStatic})
    for (const PaSaturation sat : {PaSaturation::kNorm, PaSaturation::kSelective})
      for (const bool ff : {true, false})
        for (const double damping : {0.0, 0.1})
          for (const double eps : {0.0, 0.3})
            for (const double v_max : {0.05, 1e-3})
              for (const double seed : {0.1, 1.3}) {
                PaInputs one;
                Eigen::Matrix3d g = Gamma(1, 1, seed);
                if (eps > 0) g.col(2) *= 0.05;  // sigma_min below eps: the (Q3) damping acts
                one.gamma_f = g;
                one.ind_r_f = Vec(3, seed + 5, 1e-3);
                one.error = Vec(3, seed, 0.02);
                one.gamma_error = eps;
                one.in_flight = Vec(3, seed + 9, 0.01);
                PaGains gains = Gains(law);
                gains.saturation = sat;
                gains.feedforward = ff;
                gains.damping = damping;
                gains.v_max = v_max;
                const PaCommand ref = ComputePaCommand(one, gains);
                MultiPaInputs in;
                in.gamma = one.gamma_f;
                in.ind_r = one.ind_r_f;
                in.error = one.error;
                in.gamma_error = eps;
                in.in_flight = one.in_flight;
                in.weights = Eigen::VectorXd::Constant(1, 3.7);
                const MultiPaCommand c = ComputeMultiPaCommand(in, gains);
                EXPECT_EQ(Eigen::Vector3d(c.velocity), ref.velocity);
                EXPECT_EQ(Eigen::Vector3d(c.feedback), ref.feedback);
                EXPECT_EQ(Eigen::Vector3d(c.feedforward), ref.feedforward);
                EXPECT_EQ(Eigen::Vector3d(c.sigma), ref.sigma);
                EXPECT_EQ(Eigen::Vector3d(c.gain), ref.gain);
                EXPECT_EQ(c.lambda, ref.lambda);
                EXPECT_EQ(c.rank, ref.rank);
                EXPECT_EQ(c.saturated, ref.saturated);
                // the limit per tool given instead of PaGains::v_max
                PaGains no_limit = gains;
                no_limit.v_max = 123;
                in.v_max = Eigen::VectorXd::Constant(1, v_max);
                EXPECT_EQ(Eigen::Vector3d(ComputeMultiPaCommand(in, no_limit).velocity), ref.velocity);
                ++cases;
              }
  EXPECT_EQ(cases, 128);
  for (const double seed : {0.2, 0.7}) {
    const Eigen::Matrix3d g = Gamma(1, 1, seed);
    const Eigen::Vector3d e = Vec(3, seed, 0.01);
    EXPECT_EQ(Eigen::Vector3d(ComputeMultiStaticDisplacement(g, e, Eigen::VectorXd::Constant(1, 0.5), 1e-3)),
              ComputeStaticDisplacement(g, e, 1e-3));
  }
}

// The general (dynamic-size) path on F = M = 1 computes the single-point formula too, to
// rounding: one formula, whatever the sizes.
TEST(MultiPointLaw, GeneralPathAtOnePointAndOneToolMatchesTheSinglePointLaw) {
  for (const PaLaw law : {PaLaw::kPaper, PaLaw::kQuasiStatic})
    for (const double eps : {0.0, 0.3})
      for (const double v_max : {0.05, 1e-3}) {
        PaInputs one;
        Eigen::Matrix3d g = Gamma(1, 1, 0.4);
        g.col(1) *= 0.05;
        one.gamma_f = g;
        one.ind_r_f = Vec(3, 2, 1e-3);
        one.error = Vec(3, 1, 0.02);
        one.gamma_error = eps;
        one.in_flight = Vec(3, 3, 0.01);
        PaGains gains = Gains(law);
        gains.v_max = v_max;
        gains.damping = 0.01;
        const PaCommand ref = ComputePaCommand(one, gains);
        MultiPaInputs in;
        in.gamma = one.gamma_f;
        in.ind_r = one.ind_r_f;
        in.error = one.error;
        in.gamma_error = eps;
        in.in_flight = one.in_flight;
        const MultiPaCommand c = detail::ComputeMultiPaCommandGeneral(in, gains);
        EXPECT_LT((c.velocity - ref.velocity).norm(), 1e-12 * ref.velocity.norm());
        EXPECT_LT((c.sigma - ref.sigma).norm(), 1e-14);
        EXPECT_NEAR(c.lambda, ref.lambda, 1e-15);
        EXPECT_EQ(c.rank, ref.rank);
        EXPECT_EQ(c.saturated, ref.saturated);
        EXPECT_LT((c.weak - ref.weak).norm(), 1e-12);
      }
}

// F > M, consistent targets (E = -Gamma delta: reachable): zero weighted residual and the
// command -G_p delta exactly, whatever the weights; (6) moves by delta.
TEST(MultiPointLaw, ConsistentTargetsAreReachedExactlyWhateverTheWeights) {
  for (const int f : {2, 3}) {
    const Eigen::MatrixXd g = Gamma(f, 1, 0.5);
    const Eigen::Vector3d delta(0.004, -0.002, 0.003);
    const Eigen::VectorXd e = -g * delta;
    for (const Eigen::VectorXd& w : {Eigen::VectorXd(), Vec(f, 0.3, 1).cwiseAbs().eval()}) {
      const Eigen::VectorXd r = WeightedLeastSquaresResidual(g, e, w);
      EXPECT_LT(r.norm(), 1e-14 * e.norm()) << f;
      MultiPaInputs in;
      in.gamma = g;
      in.error = e;
      in.weights = w;
      const PaGains gains = Gains(PaLaw::kQuasiStatic);
      const MultiPaCommand c = ComputeMultiPaCommand(in, gains);
      EXPECT_LT((c.velocity - gains.gp * delta).norm(), 1e-13 * delta.norm()) << f;
      EXPECT_EQ(c.rank, 3);
      EXPECT_LT((ComputeMultiStaticDisplacement(g, e, w) - delta).norm(), 1e-13 * delta.norm());
    }
  }
}

// F = 2 features that move with the one tool (Gamma = [I; I]) and want different moves:
// the weighted least squares is the weighted mean, -(w1 e1 + w2 e2) / (w1 + w2), for the
// quasi-static law (times G_p) and (6); the residual e_p - mean; the paper's law (9) the
// same mean of G_p e_p + r_p / dt.
TEST(MultiPointLaw, InconsistentTargetsShareTheResidualByTheirWeights) {
  Eigen::MatrixXd g(6, 3);
  g << Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Identity();
  const Eigen::Vector3d e1(0.01, -0.004, 0.002), e2(-0.006, 0.003, 0.008);
  Eigen::VectorXd e(6);
  e << e1, e2;
  for (const auto& [w1, w2] : {std::pair{1.0, 1.0}, std::pair{3.0, 1.0}, std::pair{0.2, 5.0}}) {
    Eigen::VectorXd w(2);
    w << w1, w2;
    const Eigen::Vector3d mean = (w1 * e1 + w2 * e2) / (w1 + w2);
    const Eigen::VectorXd r = WeightedLeastSquaresResidual(g, e, w);
    EXPECT_LT((r.head<3>() - (e1 - mean)).norm(), 1e-15);
    EXPECT_LT((r.tail<3>() - (e2 - mean)).norm(), 1e-15);
    EXPECT_LT((ComputeMultiStaticDisplacement(g, e, w) + mean).norm(), 1e-15);
    MultiPaInputs in;
    in.gamma = g;
    in.error = e;
    in.weights = w;
    const PaGains qs = Gains(PaLaw::kQuasiStatic);
    EXPECT_LT((ComputeMultiPaCommand(in, qs).velocity + qs.gp * mean).norm(), 1e-15);
    // (9): the drift per feature enters the mean as r_p / dt
    const Eigen::Vector3d r1(1e-4, 2e-4, -1e-4), r2(-3e-4, 0, 2e-4);
    in.ind_r.resize(6);
    in.ind_r << r1, r2;
    const PaGains paper = Gains(PaLaw::kPaper);
    const Eigen::Vector3d b1 = paper.gp * e1 + r1 / in.frame_dt, b2 = paper.gp * e2 + r2 / in.frame_dt;
    const MultiPaCommand c = ComputeMultiPaCommand(in, paper);
    EXPECT_LT((c.velocity + (w1 * b1 + w2 * b2) / (w1 + w2)).norm(), 1e-14);
    EXPECT_LT((c.feedback + c.feedforward - c.velocity).norm(), 1e-15);
  }
}

// F > M on a general Gamma: the command solves the weighted normal equations
// Gamma^T W (Gamma v + G_p E) = 0 (closed form by a Cholesky solve), and the residual is
// W-orthogonal to Gamma's range and matches E + Gamma (Gamma^T W Gamma)^-1 Gamma^T W (-E).
TEST(MultiPointLaw, WeightedLeastSquaresSolvesTheNormalEquations) {
  for (const auto& [f, m] : {std::pair{2, 1}, std::pair{3, 2}, std::pair{4, 1}}) {
    const Eigen::MatrixXd g = Gamma(f, m, 0.9);
    const Eigen::VectorXd e = Vec(3 * f, 0.1, 0.01);
    Eigen::VectorXd w = Vec(f, 1.1, 1).cwiseAbs();
    w[0] = 4.0;
    Eigen::VectorXd w3(3 * f);
    for (int p = 0; p < f; ++p) w3.segment<3>(3 * p).setConstant(w[p]);
    const Eigen::MatrixXd normal = g.transpose() * w3.asDiagonal() * g;
    const Eigen::VectorXd closed = -normal.ldlt().solve(g.transpose() * w3.asDiagonal() * e);
    const Eigen::VectorXd delta = ComputeMultiStaticDisplacement(g, e, w);
    EXPECT_LT((delta - closed).norm(), 1e-12 * closed.norm()) << f << " " << m;
    const Eigen::VectorXd r = WeightedLeastSquaresResidual(g, e, w);
    EXPECT_LT((r - (e + g * closed)).norm(), 1e-12 * e.norm());
    EXPECT_LT((g.transpose() * w3.asDiagonal() * r).norm(), 1e-13 * e.norm()) << "W-orthogonal to the range";
    EXPECT_GT(r.norm(), 0.05 * e.norm()) << "inconsistent: a residual remains";
    MultiPaInputs in;
    in.gamma = g;
    in.error = e;
    in.weights = w;
    const PaGains qs = Gains(PaLaw::kQuasiStatic);
    EXPECT_LT((ComputeMultiPaCommand(in, qs).velocity - qs.gp * closed).norm(), 1e-12 * closed.norm());
  }
}

// (M13): on a linear plant with Gamma fixed, the quasi-static law (no delay, unsaturated)
// drives the stacked error to the weighted least-squares residual of the initial error,
// at the rate (1 - G_p dt) in Gamma's range; with F < M to zero.
TEST(MultiPointLaw, ClosedLoopOnALinearPlantEndsAtTheWeightedResidual) {
  for (const auto& [f, m] : {std::pair{2, 1}, std::pair{3, 2}, std::pair{1, 2}}) {
    const Eigen::MatrixXd g = Gamma(f, m, 1.7);
    const Eigen::VectorXd e0 = Vec(3 * f, 0.5, 0.02);
    const Eigen::VectorXd w = Vec(f, 0.9, 1).cwiseAbs() + Eigen::VectorXd::Constant(f, 0.2);
    const Eigen::VectorXd r = WeightedLeastSquaresResidual(g, e0, w);
    MultiPaInputs in;
    in.gamma = g;
    in.weights = w;
    in.error = e0;
    const PaGains qs = Gains(PaLaw::kQuasiStatic);
    for (int b = 0; b < 2000; ++b) in.error += g * (in.frame_dt * ComputeMultiPaCommand(in, qs).velocity);
    EXPECT_LT((in.error - r).norm(), 1e-12 * e0.norm()) << f << " " << m;
    if (f > m) {
      EXPECT_GT(r.norm(), 0.05 * e0.norm());
    } else {
      EXPECT_LT(r.norm(), 1e-13 * e0.norm());
    }
  }
}

// F < M: the minimum-norm command, which meets the stacked equation exactly; with
// Gamma = [I I] both tools take half the move; the weights drop out; a command in flight
// enters through E^ = E + Gamma dt v_in-flight (Q2).
TEST(MultiPointLaw, FewerFeaturesThanToolsTakesTheMinimumNormCommand) {
  Eigen::MatrixXd two(3, 6);
  two << Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Identity();
  const Eigen::Vector3d e(0.01, -0.02, 0.005);
  MultiPaInputs in;
  in.gamma = two;
  in.error = e;
  const PaGains qs = Gains(PaLaw::kQuasiStatic);
  const MultiPaCommand half = ComputeMultiPaCommand(in, qs);
  EXPECT_LT((half.velocity.head<3>() + qs.gp * e / 2).norm(), 1e-16);
  EXPECT_LT((half.velocity.tail<3>() + qs.gp * e / 2).norm(), 1e-16);
  EXPECT_EQ(half.weak.size(), 6);
  for (const auto& [f, m] : {std::pair{1, 2}, std::pair{2, 3}, std::pair{1, 3}}) {
    const Eigen::MatrixXd g = Gamma(f, m, 0.3);
    const Eigen::VectorXd err = Vec(3 * f, 0.7, 0.01), in_flight = Vec(3 * m, 0.2, 0.004);
    const Eigen::VectorXd predicted = err + g * (in.frame_dt * in_flight);
    const Eigen::VectorXd closed = -g.transpose() * (g * g.transpose()).ldlt().solve(qs.gp * predicted);
    MultiPaInputs multi;
    multi.gamma = g;
    multi.error = err;
    multi.in_flight = in_flight;
    const MultiPaCommand c = ComputeMultiPaCommand(multi, qs);
    EXPECT_LT((c.velocity - closed).norm(), 1e-12 * closed.norm()) << f << " " << m;
    EXPECT_LT((g * c.velocity + qs.gp * predicted).norm(), 1e-12 * predicted.norm()) << "met exactly";
    multi.weights = Vec(f, 0.4, 1).cwiseAbs() + Eigen::VectorXd::Constant(f, 0.1);
    EXPECT_LT((ComputeMultiPaCommand(multi, qs).velocity - closed).norm(), 1e-12 * closed.norm()) << "weights drop out";
    EXPECT_LT(WeightedLeastSquaresResidual(g, err, multi.weights).norm(), 1e-13 * err.norm());
  }
}

// (M8) on the stacked gamma: the singular values of Omega Gamma (weights normalised by
// the largest), the cut at rank_tol sigma_1, (Q3)'s lambda^2 = (1 - (sigma_min / eps)^2)
// eps^2 at the smallest of the min(3F, 3M) singular values, and the gains
// sigma / (sigma^2 + lambda^2).
TEST(MultiPointLaw, ErrorSizedDampingActsOnTheWeightedStackedGamma) {
  // F = 2, M = 1: Gamma = [diag(1, 0.5, 0.02); 0], weights (4, 1) -> Omega = diag(1, 0.5):
  // sigma = (1, 0.5, 0.02) from the first point alone
  Eigen::MatrixXd g = Eigen::MatrixXd::Zero(6, 3);
  g.topRows<3>() = Eigen::Vector3d(1, 0.5, 0.02).asDiagonal();
  MultiPaInputs in;
  in.gamma = g;
  in.error = Vec(6, 0.2, 0.01);
  in.weights = Eigen::Vector2d(4, 1);
  in.gamma_error = 0.1;
  const PaGains qs = Gains(PaLaw::kQuasiStatic);
  const MultiPaCommand c = ComputeMultiPaCommand(in, qs);
  ASSERT_EQ(c.sigma.size(), 3);
  EXPECT_NEAR(c.sigma[0], 1, 1e-15);
  EXPECT_NEAR(c.sigma[1], 0.5, 1e-15);
  EXPECT_NEAR(c.sigma[2], 0.02, 1e-15);
  const double lambda2 = (1 - (0.02 / 0.1) * (0.02 / 0.1)) * 0.01;
  EXPECT_NEAR(c.lambda, std::sqrt(lambda2), 1e-15);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(c.gain[i], c.sigma[i] / (c.sigma[i] * c.sigma[i] + lambda2), 1e-12);
  const Eigen::Vector3d expected(-qs.gp * in.error[0] * 1 / (1 + lambda2), -qs.gp * in.error[1] * 0.5 / (0.25 + lambda2),
                                 -qs.gp * in.error[2] * 0.02 / (0.0004 + lambda2));
  EXPECT_LT((c.velocity - expected).norm(), 1e-15);
  EXPECT_LT((c.weak - Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  // the paper's law takes only the user's damping
  const MultiPaCommand paper = ComputeMultiPaCommand(in, Gains(PaLaw::kPaper));
  EXPECT_EQ(paper.lambda, 0.0);
  // a cut: sigma below rank_tol sigma_1 gets no gain
  PaGains cut = qs;
  cut.rank_tol = 0.05;
  const MultiPaCommand cc = ComputeMultiPaCommand(in, cut);
  EXPECT_EQ(cc.rank, 2);
  EXPECT_EQ(cc.gain[2], 0.0);
}

// (M12): one factor for every tool, the binding tool at its limit, the direction of the
// stacked command kept; no limit (v_max <= 0) for a tool.
TEST(MultiPointLaw, OneSaturationFactorKeepsEveryToolWithinItsLimit) {
  Eigen::MatrixXd two(3, 6);
  two << Eigen::Matrix3d::Identity(), 2 * Eigen::Matrix3d::Identity();
  MultiPaInputs in;
  in.gamma = two;
  in.error = Eigen::Vector3d(0.03, -0.01, 0.02);
  in.v_max = Eigen::Vector2d(0.05, 0.004);
  const PaGains qs = Gains(PaLaw::kQuasiStatic);
  const MultiPaCommand c = ComputeMultiPaCommand(in, qs);
  ASSERT_TRUE(c.saturated);
  EXPECT_NEAR(c.velocity.tail<3>().norm(), 0.004, 1e-17) << "the binding tool at its limit";
  EXPECT_LT(c.velocity.head<3>().norm(), 0.05);
  EXPECT_LT((c.velocity - c.scale * c.feedback).norm(), 1e-18);
  EXPECT_NEAR(c.scale, 0.004 / c.feedback.tail<3>().norm(), 1e-15);
  in.v_max = Eigen::Vector2d(0.0, 0.0);
  const MultiPaCommand free = ComputeMultiPaCommand(in, qs);
  EXPECT_FALSE(free.saturated);
  EXPECT_EQ(free.velocity, free.feedback);
}

// Refusals: sizes, weights, and the selective saturation beyond one point and one tool.
TEST(MultiPointLaw, InconsistentInputsAreRefusedWithTheSizes) {
  using ::testing::HasSubstr;
  auto message = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no throw");
  };
  MultiPaInputs in;
  in.gamma = Gamma(2, 1, 0.1);
  in.error = Vec(5, 0, 1);
  const PaGains qs = Gains(PaLaw::kQuasiStatic);
  EXPECT_EQ(message([&] { ComputeMultiPaCommand(in, qs); }),
            "ComputeMultiPaCommand: error size: expected 6 (3F), got 5");
  in.error = Vec(6, 0, 1);
  in.weights = Eigen::Vector3d(1, 1, 1);
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, qs); }), HasSubstr("weights size: expected 0 or 2 (F), got 3"));
  in.weights = Eigen::Vector2d(1, -1);
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, qs); }),
              HasSubstr("weight of point 1: expected finite and > 0, got -1"));
  in.weights = Eigen::Vector2d(1, 2);
  in.in_flight = Vec(6, 0, 1);
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, qs); }), HasSubstr("in_flight size: expected 0 or 3 (3M), got 6"));
  in.in_flight.resize(0);
  in.v_max = Eigen::Vector2d(1, 1);
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, qs); }), HasSubstr("v_max size: expected 0 or 1 (M), got 2"));
  in.v_max.resize(0);
  PaGains selective = qs;
  selective.saturation = PaSaturation::kSelective;
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, selective); }),
              HasSubstr("saturation 'selective' is for 1 feature and 1 tool, got 2 features and 1 tools"));
  in.gamma = Eigen::MatrixXd::Zero(6, 4);
  EXPECT_THAT(message([&] { ComputeMultiPaCommand(in, qs); }), HasSubstr("gamma columns: expected 3M, M >= 1, got 4"));
  EXPECT_THAT(message([&] { ComputeMultiStaticDisplacement(Gamma(2, 1, 0), Vec(3, 0, 1)); }),
              HasSubstr("ComputeMultiStaticDisplacement: error size: expected 6 (3F), got 3"));
}

}  // namespace
}  // namespace softservo

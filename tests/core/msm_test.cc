#include "core/model/msm.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <thread>

#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;

MsmParams PaperParams() {
  MsmParams p;  // K = diag(30, 10, 30), D_v = 0.35, m_1 = D^2/(4 k_max)
  p.table = false;
  return p;
}

// Four collinear nodes of Fig. 2: P1 manipulated, P2, P3 free, P4 fixed.
MsmModel FourNodeChain(const MsmParams& p, double spacing) {
  Eigen::Matrix3Xd x(3, 4);
  for (int i = 0; i < 4; ++i) x.col(i) = Eigen::Vector3d(i * spacing, 0, 0);
  return BuildMsmModelFromSprings(x, {{0, 1}, {1, 2}, {2, 3}}, Eigen::VectorXd::Ones(4) * 1e-6, p, {3}, {0});
}

TEST(FourNodeChain, MotionFollowsClosedFormRecursionsOfSectionIII) {
  const MsmParams p = PaperParams();
  const MsmModel model = FourNodeChain(p, 0.01);
  const double m1 = model.mass[1], kx = p.stiffness[0], dt = p.dt, D = model.damping[1];
  EXPECT_NEAR(m1, 0.35 * 0.35 / (4 * 30), 1e-15);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  const double delta = 0.004;  // Delta_1 < l0
  Eigen::Matrix3Xd target(3, 1);
  target.col(0) = Eigen::Vector3d(delta, 0, 0);
  SetManipulatedPositions(model, s, target);
  // the paper's recursions 1) and 2), with gamma^{t0} = 0
  const double c = kx * dt * dt / m1, damp = 1.0 - dt * D / m1;
  double g2 = 0, g2_prev = 0, g3 = 0, g3_prev = 0;
  for (int step = 1; step <= 600; ++step) {
    ASSERT_TRUE(StepMsm(model, s, &target, nullptr, scratch));
    const double n2 = g2 - c * (g2 - g3) + c * (1 - g2) + damp * (g2 - g2_prev);
    const double n3 = g3 - c * g3 + c * (g2 - g3) + damp * (g3 - g3_prev);
    g2_prev = g2, g3_prev = g3, g2 = n2, g3 = n3;
    if (step == 1) {
      EXPECT_NEAR(g2, c, 1e-15);
      EXPECT_EQ(g3, 0.0);
    }
    if (step == 2) {  // gamma_3^{t0+2dt} = K dt^2/m gamma_2^{t0+dt}
      EXPECT_NEAR(g3, c * c, 1e-15);
    }
    EXPECT_NEAR(s.x(0, 1) - 0.01, g2 * delta, 1e-12) << "step " << step;
    EXPECT_NEAR(s.x(0, 2) - 0.02, g3 * delta, 1e-12) << "step " << step;
    EXPECT_EQ(s.x(0, 3), 0.03);
  }
}

TEST(FourNodeChain, EquilibriumMatchesStaticSolution) {
  const MsmModel model = FourNodeChain(PaperParams(), 0.01);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  Eigen::Matrix3Xd target(3, 1);
  target.col(0) = Eigen::Vector3d(0.003, 0, 0);
  SetManipulatedPositions(model, s, target);
  ASSERT_GT(testing::SettleByStepMsm(model, s, 1e-12, 2000000, scratch), 0);
  // equal springs in series: the displacement interpolates linearly, gamma^inf = 2/3, 1/3
  EXPECT_NEAR(s.x(0, 1) - 0.01, 2.0 / 3.0 * 0.003, 1e-11);
  EXPECT_NEAR(s.x(0, 2) - 0.02, 1.0 / 3.0 * 0.003, 1e-11);
}

// one free node on a spring to a fixed node, along x
MsmModel SingleSpring(double k, double mass, double damping, double dt) {
  MsmParams p;
  p.stiffness = Eigen::Vector3d::Constant(k);
  p.node_mass = mass;
  p.damping = damping;
  p.dt = dt;
  p.table = false;
  Eigen::Matrix3Xd x(3, 2);
  x << 0, 0.01, 0, 0, 0, 0;
  return BuildMsmModelFromSprings(x, {{0, 1}}, Eigen::VectorXd::Ones(2) * 1e-6, p, {0}, {});
}

TEST(SingleSpring, OscillationPeriodMatchesDiscreteAndContinuousFormulas) {
  const double k = 30, m = 1e-3, dt = 1.0 / 6000;
  const MsmModel model = SingleSpring(k, m, 0.0, dt);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  s.x(0, 1) += 0.001;
  std::vector<double> crossings;  // upward zero crossings of the displacement, interpolated
  double prev = s.x(0, 1) - 0.01;
  for (int step = 1; step <= 60000; ++step) {
    ASSERT_TRUE(StepMsm(model, s, nullptr, nullptr, scratch));
    const double u = s.x(0, 1) - 0.01;
    if (prev < 0 && u >= 0) crossings.push_back((step - 1 + prev / (prev - u)) * dt);
    prev = u;
  }
  ASSERT_GT(crossings.size(), 10u);
  const double period = (crossings.back() - crossings.front()) / (crossings.size() - 1);
  const double w = std::sqrt(k / m);
  const double discrete = 2 * std::numbers::pi * dt / std::acos(1 - w * w * dt * dt / 2);
  EXPECT_NEAR(period, discrete, 1e-4 * discrete);
  EXPECT_NEAR(period, 2 * std::numbers::pi / w, 5e-3 * period);
}

TEST(SingleSpring, DampedDecayMatchesAmplificationDeterminant) {
  const double k = 30, m = 1e-3, D = 0.02, dt = 1.0 / 6000;
  const MsmModel model = SingleSpring(k, m, D, dt);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  s.x(0, 1) += 0.001;
  // the amplification matrix has det = 1 - dt D/m, so its eigenvalues have modulus
  // r = sqrt(1 - dt D/m): any quadratic form of (u, v), Q_n = r^(2n) (c0 + c1 cos 2n theta
  // + c2 sin 2n theta), divided by (1 - dt D/m)^n stays bounded and does not drift.
  auto Q = [&](const MsmState& st) {
    const double u = st.x(0, 1) - 0.01, v = st.v(0, 1);
    return k * u * u + m * v * v;  // twice the mechanical energy
  };
  const double q0 = Q(s);
  double lo = 1e300, hi = 0;
  for (int step = 1; step <= 3000; ++step) {  // e^-10: above the rounding floor of x
    ASSERT_TRUE(StepMsm(model, s, nullptr, nullptr, scratch));
    const double ratio = Q(s) / (q0 * std::pow(1 - dt * D / m, step));
    lo = std::min(lo, ratio);
    hi = std::max(hi, ratio);
  }
  EXPECT_GT(lo, 0.9);
  EXPECT_LT(hi, 1.1);
  // and that rate is the continuous energy decay exp(-D t / m) to first order in dt
  EXPECT_NEAR(std::log(1 - dt * D / m) / dt, -D / m, 0.002 * D / m);
}

TEST(SingleSpring, ConvergesToAnalyticSolutionAsDtShrinks) {
  const double k = 30, m = 1e-3, D = 0.05, T = 0.05, a0 = 0.001;
  const double w0 = std::sqrt(k / m), zeta = D / (2 * std::sqrt(k * m));
  const double wd = w0 * std::sqrt(1 - zeta * zeta);
  const double exact = a0 * std::exp(-zeta * w0 * T) * (std::cos(wd * T) + zeta * w0 / wd * std::sin(wd * T));
  std::vector<double> errors;
  for (int steps : {600, 1200, 2400, 4800}) {
    const MsmModel model = SingleSpring(k, m, D, T / steps);
    MsmState s = MakeRestState(model);
    MsmScratch scratch(model);
    s.x(0, 1) += a0;
    for (int i = 0; i < steps; ++i) ASSERT_TRUE(StepMsm(model, s, nullptr, nullptr, scratch));
    errors.push_back(std::abs(s.x(0, 1) - 0.01 - exact));
  }
  for (size_t i = 1; i < errors.size(); ++i) {
    const double ratio = errors[i - 1] / errors[i];
    EXPECT_GT(ratio, 1.7) << "first order convergence expected";
    EXPECT_LT(ratio, 2.3);
  }
}

TEST(Energy, ModifiedEnergyNeverIncreasesWithoutExternalWork) {
  // isotropic springs (the anisotropic force of (2) is not conservative), damping,
  // no gravity, no table; a seeded random initial perturbation.
  const auto lattice = testing::MakeLattice(4, 3, 3, 0.01);
  MsmParams p;
  p.stiffness = Eigen::Vector3d::Constant(30);
  p.node_mass = 1e-3;
  p.damping = 0.01;
  p.table = false;
  const MsmModel model = BuildMsmModelFromSprings(lattice.nodes, lattice.springs, lattice.volume, p,
                                                  NodesBelow(lattice.nodes, 0, 1e-9), {});
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0, 1e-5);  // 0.1 % strain: the linear regime
  for (int i = 0; i < model.num_nodes; ++i)
    if (model.kind[i] == NodeKind::kFree)
      for (int c = 0; c < 3; ++c) s.x(c, i) += noise(rng);
  // Lyapunov function of semi-implicit Euler on the damped linear system (derived with
  // sympy for m u'' = -k u - D u'; a = dt D/m):
  //   2 E~ = m v^2 + k u^2 - dt k (1 - a) u v  =>  E~ = KE + U + dt/2 (1 - a) v . f_s(x)
  // whose one-step change is a negative definite quadratic form for dt^2 k < m.
  auto modified = [&](const MsmState& st) {
    Eigen::Matrix3Xd f(3, model.num_nodes);
    const Eigen::Matrix3Xd zero_v = Eigen::Matrix3Xd::Zero(3, model.num_nodes);
    ComputeForces(model, st.x, zero_v, nullptr, f);
    double vf = 0;
    for (int i = 0; i < model.num_nodes; ++i)
      if (model.kind[i] == NodeKind::kFree) vf += st.v.col(i).dot(f.col(i));
    return ComputeEnergy(model, st).total() +
           0.5 * model.dt * (1 - model.dt * model.damping[0] / model.mass[0]) * vf;
  };
  double e = modified(s);
  const double e0 = e;
  for (int step = 0; step < 3000; ++step) {
    ASSERT_TRUE(StepMsm(model, s, nullptr, nullptr, scratch));
    const double en = modified(s);
    EXPECT_LE(en, e + 1e-12 * e0) << "step " << step;
    e = en;
  }
  EXPECT_LT(e, 0.5 * e0);
}

// two free nodes on one spring: the stretching mode has eigenvalue exactly 2k/m, so
// the per-node Gershgorin bound of CheckStability is tight.
MsmModel FreePair(double dt, bool allow_unstable, double damping) {
  MsmParams p;
  p.stiffness = Eigen::Vector3d::Constant(30);
  p.node_mass = 1e-3;
  p.damping = damping;
  p.dt = dt;
  p.table = false;
  Eigen::Matrix3Xd x(3, 2);
  x << 0, 0.01, 0, 0, 0, 0;
  return BuildMsmModelFromSprings(x, {{0, 1}}, Eigen::VectorXd::Ones(2) * 1e-6, p, {}, {}, allow_unstable);
}

double MaxStableDt(double k, double m, double D) {
  const double L = 2 * k / m, A = D / m;  // dt^2 L + 2 dt A = 4
  return (-A + std::sqrt(A * A + 4 * L)) / L;
}

double AmplitudeAfter(const MsmModel& model, int steps) {
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  s.x(0, 1) += 1e-4;
  for (int i = 0; i < steps; ++i)
    if (!StepMsm(model, s, nullptr, nullptr, scratch)) return std::numeric_limits<double>::infinity();
  return std::abs(s.x(0, 1) - s.x(0, 0) - 0.01);
}

TEST(Stability, RefusesJustOverAcceptsJustUnderAndTheBoundIsReal) {
  for (double D : {0.0, 0.05}) {
    const double dt_max = MaxStableDt(30, 1e-3, D);
    EXPECT_NO_THROW(FreePair(0.995 * dt_max, false, D));
    EXPECT_NEAR(FreePair(0.995 * dt_max, false, D).stability.max_stable_dt, dt_max, 1e-12);
    try {
      FreePair(1.005 * dt_max, false, D);
      ADD_FAILURE() << "over-bound model accepted";
    } catch (const MsmBuildError& e) {
      EXPECT_THAT(e.what(), HasSubstr("unstable"));
      EXPECT_THAT(e.what(), HasSubstr("largest stable dt"));
      EXPECT_THAT(e.what(), HasSubstr("must be < 4"));
      EXPECT_THAT(e.what(), HasSubstr("at node 0"));
    }
    // bypassing the check: over the bound a 1e-4 m perturbation grows until the
    // geometric nonlinearity stops it (a period-2 flip of the size of the spring),
    // under the bound it stays bounded
    EXPECT_GT(AmplitudeAfter(FreePair(1.005 * dt_max, true, D), 20000), 50 * 1e-4) << D;
    // (undamped near the bound the invariant ellipse is elongated: bounded by ~10x)
    EXPECT_LT(AmplitudeAfter(FreePair(0.995 * dt_max, true, D), 20000), 10 * 1e-4) << D;
  }
}

TEST(Stability, PaperParametersReportBothCriteria) {
  const MsmModel model = FourNodeChain(PaperParams(), 0.01);
  EXPECT_TRUE(model.stability.ok);
  EXPECT_TRUE(model.stability.paper_criterion_ok);  // 30 < 1.02e-3 * 600^2 / pi^2 = 37.2
  EXPECT_NEAR(model.stability.paper_k_limit, model.mass[1] * 600.0 * 600.0 / (std::numbers::pi * std::numbers::pi),
              1e-9);
}

TEST(Params, BadParametersAreNamed) {
  MsmParams p = PaperParams();
  p.stiffness[1] = -5;
  try {
    FourNodeChain(p, 0.01);
    ADD_FAILURE();
  } catch (const MsmBuildError& e) {
    EXPECT_THAT(e.what(), HasSubstr("stiffness[1]: expected > 0 N/m, got -5"));
  }
}

TEST(Faults, NonFiniteStateStopsWithRecordedFault) {
  const MsmModel model = FourNodeChain(PaperParams(), 0.01);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  ASSERT_TRUE(StepMsm(model, s, nullptr, nullptr, scratch));
  s.v(1, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(StepMsm(model, s, nullptr, nullptr, scratch));
  EXPECT_EQ(s.fault.kind, FaultKind::kNonFinite);
  EXPECT_EQ(s.fault.step, 2);
  EXPECT_EQ(s.fault.node, 2);
  EXPECT_THAT(s.fault.Describe(), HasSubstr("non-finite at step 2, node 2"));
  const uint64_t h = HashState(s);
  EXPECT_FALSE(StepMsm(model, s, nullptr, nullptr, scratch));  // stays stopped, no silent reset
  EXPECT_EQ(HashState(s), h);
}

TEST(Faults, DivergenceIsDetected) {
  MsmParams p = PaperParams();
  p.divergence_radius = 0.005;
  const MsmModel model = FourNodeChain(p, 0.01);
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  Eigen::Matrix3Xd far(3, 1);
  far.col(0) = Eigen::Vector3d(-0.05, 0, 0);
  SetManipulatedPositions(model, s, far);
  bool ok = true;
  for (int i = 0; i < 10000 && ok; ++i) ok = StepMsm(model, s, &far, nullptr, scratch);
  EXPECT_FALSE(ok);
  EXPECT_EQ(s.fault.kind, FaultKind::kDivergence);
}

uint64_t SettleAndHash() {
  const auto lattice = testing::MakeLattice(6, 4, 3, 0.01);
  MsmParams p;
  p.weight_density = 100;
  p.table = true;
  const MsmModel model = BuildMsmModelFromSprings(lattice.nodes, lattice.springs, lattice.volume, p,
                                                  NodesBelow(lattice.nodes, 0, 1e-9), {});
  MsmState s = MakeRestState(model);
  MsmScratch scratch(model);
  for (int i = 0; i < 3000; ++i) StepMsm(model, s, nullptr, nullptr, scratch);
  return HashState(s);
}

TEST(Determinism, SettlingGivesIdenticalHashesAcrossRunsAndThreads) {
  const uint64_t first = SettleAndHash();
  EXPECT_EQ(SettleAndHash(), first);
  uint64_t a = 0, b = 0;
  std::thread t1([&] { a = SettleAndHash(); });
  std::thread t2([&] { b = SettleAndHash(); });
  t1.join();
  t2.join();
  EXPECT_EQ(a, first) << std::hex << a;
  EXPECT_EQ(b, first) << std::hex << b;
}

}  // namespace
}  // namespace softservo

// The paths of core/model against plain loops written here and against each other: the
// spring kernel of ComputeForces / StepMsm (and its alpha output), PropagateFrame's front
// lists and division-free tangent, the packed AVX2 paths against the plain two-pass /
// StepMsm paths, bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/propagation_detail.h"
#include "core/util/cpu.h"
#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

// plain (2) + external forces, the original loop
int PlainForces(const MsmModel& m, const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& v,
                const Eigen::Matrix3Xd* fc, Eigen::Matrix3Xd& f) {
  for (int i = 0; i < m.num_nodes; ++i)
    for (int c = 0; c < 3; ++c) f(c, i) = m.weight(c, i) - m.damping[i] * v(c, i);
  if (fc) f += *fc;
  if (m.table)
    for (int i = 0; i < m.num_nodes; ++i) {
      const double pen = m.table_z - x(2, i);
      if (pen > 0) f(2, i) += m.table_stiffness * pen;
    }
  int degenerate = -1;
  for (int s = 0; s < m.num_springs; ++s) {
    const int a = m.spring_a[s], b = m.spring_b[s];
    const double dx = x(0, b) - x(0, a), dy = x(1, b) - x(1, a), dz = x(2, b) - x(2, a);
    const double len = std::sqrt(dx * dx + dy * dy + dz * dz);
    if (!(len > 0)) {
      degenerate = s;
      continue;
    }
    const double alpha = (len - m.rest_length[s]) / len;
    const double fs[3] = {m.spring_k(0, s) * alpha * dx, m.spring_k(1, s) * alpha * dy, m.spring_k(2, s) * alpha * dz};
    for (int c = 0; c < 3; ++c) {
      f(c, a) += fs[c];
      f(c, b) -= fs[c];
    }
  }
  return degenerate;
}

// a plain semi-implicit Euler step (3)-(4), manipulated nodes to `next`
void PlainStep(const MsmModel& m, Eigen::Matrix3Xd& x, Eigen::Matrix3Xd& v, const Eigen::Matrix3Xd& next,
               const Eigen::Matrix3Xd* fc) {
  Eigen::Matrix3Xd f(3, m.num_nodes);
  ASSERT_LT(PlainForces(m, x, v, fc, f), 0);
  for (int i = 0; i < m.num_nodes; ++i) {
    if (m.inv_mass[i] == 0.0) continue;
    for (int c = 0; c < 3; ++c) {
      v(c, i) += m.dt * f(c, i) * m.inv_mass[i];
      x(c, i) += m.dt * v(c, i);
    }
  }
  for (size_t k = 0; k < m.manipulated.size(); ++k) {
    const int i = m.manipulated[k];
    v.col(i) = (next.col(k) - x.col(i)) / m.dt;
    x.col(i) = next.col(k);
  }
}

struct RandomSetup {
  MsmModel model;
  Eigen::Matrix3Xd x, v, fc;
};

// lattice with random spring order (and random a/b orientation, so runs of equal a and
// b == a of a neighbouring spring both occur), an odd spring count, non-uniform K,
// weight, table contact, random positions and velocities
RandomSetup MakeRandomSetup(uint32_t seed, bool shuffle, bool uniform_k = false) {
  auto l = testing::MakeLattice(7, 5, 4, 0.01);
  std::mt19937 rng(seed);
  if (shuffle) {
    std::shuffle(l.springs.begin(), l.springs.end(), rng);
    for (auto& s : l.springs)
      if (rng() & 1) std::swap(s[0], s[1]);
  }
  if (l.springs.size() % 2 == 0) l.springs.pop_back();
  std::uniform_real_distribution<double> u(-1.0, 1.0), scale(0.5, 2.0);
  MsmParams p;
  p.table = true;
  p.weight_density = 300;
  for (size_t s = 0; s < l.springs.size(); ++s) {
    const double k = scale(rng);
    if (!uniform_k) p.spring_stiffness_scale.push_back(k);
  }
  RandomSetup st{BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, p, NodesBelow(l.nodes, 0, 1e-9),
                                    {l.Index(6, 2, 3)}),
           {}, {}, {}};
  st.x = st.model.rest_position;
  st.v.resize(3, st.model.num_nodes);
  st.fc.resize(3, st.model.num_nodes);
  for (int i = 0; i < st.model.num_nodes; ++i)
    for (int c = 0; c < 3; ++c) {
      st.x(c, i) += 0.002 * u(rng);
      st.v(c, i) = 0.05 * u(rng);
      st.fc(c, i) = 1e-3 * u(rng);
    }
  return st;
}

TEST(FastForces, BitIdenticalToThePlainLoop) {
  for (uint32_t seed : {1u, 2u, 3u})
    for (bool shuffle : {false, true}) {
      const RandomSetup s = MakeRandomSetup(seed, shuffle);
      ASSERT_EQ(s.model.num_springs % 2, 1);
      int pressing = 0;
      for (int i = 0; i < s.model.num_nodes; ++i) pressing += s.x(2, i) < 0;
      ASSERT_GT(pressing, 0);
      for (const Eigen::Matrix3Xd* fc : {static_cast<const Eigen::Matrix3Xd*>(nullptr), &s.fc}) {
        Eigen::Matrix3Xd plain(3, s.model.num_nodes), fast(3, s.model.num_nodes), fast2(3, s.model.num_nodes);
        EXPECT_EQ(PlainForces(s.model, s.x, s.v, fc, plain), -1);
        EXPECT_EQ(ComputeForces(s.model, s.x, s.v, fc, fast), -1);
        Eigen::VectorXd alpha;
        EXPECT_EQ(ComputeForces(s.model, s.x, s.v, fc, fast2, &alpha), -1);
        EXPECT_EQ(plain, fast) << "seed " << seed << " shuffle " << shuffle;  // bit for bit
        EXPECT_EQ(plain, fast2);
        ASSERT_EQ(alpha.size(), s.model.num_springs);
        for (int sp = 0; sp < s.model.num_springs; ++sp) {
          const Eigen::Vector3d d = s.x.col(s.model.spring_b[sp]) - s.x.col(s.model.spring_a[sp]);
          const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
          EXPECT_EQ(alpha[sp], (len - s.model.rest_length[sp]) / len) << sp;
        }
      }
    }
}

TEST(FastForces, ZeroLengthSpringIsReportedAndSkippedLikeThePlainLoop) {
  RandomSetup s = MakeRandomSetup(4, true);
  // collapse spring 5 and the last spring (the scalar tail)
  for (int sp : {5, s.model.num_springs - 1}) s.x.col(s.model.spring_b[sp]) = s.x.col(s.model.spring_a[sp]);
  Eigen::Matrix3Xd plain(3, s.model.num_nodes), fast(3, s.model.num_nodes);
  const int want = PlainForces(s.model, s.x, s.v, &s.fc, plain);
  ASSERT_GE(want, 0);
  EXPECT_EQ(ComputeForces(s.model, s.x, s.v, &s.fc, fast), want);
  // every spring sharing no node with a collapsed one contributes identically
  for (int i = 0; i < s.model.num_nodes; ++i) {
    if (plain.col(i).allFinite()) {
      EXPECT_EQ(plain.col(i), fast.col(i)) << i;
    }
  }
  MsmState st = MakeRestState(s.model);
  st.x = s.x;
  MsmScratch scratch(s.model);
  EXPECT_FALSE(StepMsm(s.model, st, nullptr, nullptr, scratch));
  EXPECT_EQ(st.fault.kind, FaultKind::kDegenerateSpring);
}

TEST(FastStep, HundredStepsBitIdenticalToAStraightforwardReimplementation) {
  for (bool shuffle : {false, true}) {
    const RandomSetup s = MakeRandomSetup(7, shuffle);
    MsmState st = MakeRestState(s.model);
    st.x = s.x;
    st.v = s.v;
    for (int i = 0; i < s.model.num_nodes; ++i)
      if (s.model.kind[i] == NodeKind::kFixed) st.x.col(i) = s.model.rest_position.col(i), st.v.col(i).setZero();
    Eigen::Matrix3Xd x = st.x, v = st.v;
    MsmScratch scratch(s.model);
    const int m = s.model.manipulated[0];
    for (int k = 0; k < 100; ++k) {
      Eigen::Matrix3Xd next(3, 1);
      next.col(0) = s.model.rest_position.col(m) + Eigen::Vector3d(-1e-4, 5e-5, -8e-5) * (k + 1);
      ASSERT_TRUE(StepMsm(s.model, st, &next, &s.fc, scratch)) << st.fault.Describe();
      PlainStep(s.model, x, v, next, &s.fc);
      ASSERT_EQ(st.x, x) << "step " << k;
      ASSERT_EQ(st.v, v) << "step " << k;
    }
  }
}

// the reference tangent, written out: gamma_s = sum_j J_ij (gamma_j - gamma_i) + C gamma
TEST(FastPropagation, FrontListsAndDivisionFreeTangentMatchTheReference) {
  for (bool shuffle : {false, true})
    for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
      const RandomSetup s = MakeRandomSetup(11, shuffle);
      MsmState start = MakeRestState(s.model);
      start.x = s.x;
      start.v = s.v;
      for (int i = 0; i < s.model.num_nodes; ++i)
        if (s.model.kind[i] == NodeKind::kFixed) start.x.col(i) = s.model.rest_position.col(i), start.v.col(i).setZero();
      EmbeddedPoint feature;
      feature.nodes = {3, 40, 77};
      feature.weights = Eigen::Vector3d(0.2, 0.5, 0.3);
      FrameSpec frame;
      frame.profile = profile;
      frame.substeps = 12;
      frame.constraint_force = &s.fc;
      PropagationState a(s.model), b(s.model);
      // front list: every reachable node once, sorted by level
      ASSERT_EQ(static_cast<int>(b.plan().front_nodes.size()), s.model.num_nodes);
      for (size_t q = 1; q < b.plan().front_nodes.size(); ++q)
        ASSERT_LE(b.plan().hop[b.plan().front_nodes[q - 1]], b.plan().hop[b.plan().front_nodes[q]]);
      ASSERT_EQ(b.plan().node_level_end.back(), s.model.num_nodes);
      const Propagation ref = testing::PropagateFrameReference(s.model, start, feature, frame, a);
      const Propagation fast = PropagateFrame(s.model, start, feature, frame, PropagationMode::kFrame, b);
      EXPECT_EQ(ref.ind_r_f, fast.ind_r_f);
      EXPECT_EQ(a.ind.x, b.ind.x);
      EXPECT_EQ(a.ind.v, b.ind.v);
      ASSERT_GT(ref.gamma_f.norm(), 0.0);
      EXPECT_LT((ref.gamma_f - fast.gamma_f).norm(), 1e-13 * ref.gamma_f.norm());
      for (int i = 0; i < s.model.num_nodes; ++i)
        EXPECT_LT((a.gamma.col(i) - b.gamma.col(i)).norm(), 1e-13 * (1 + a.gamma.col(i).norm())) << i;
      // deterministic: a second call on the same scratch gives the same bits
      const Propagation again = PropagateFrame(s.model, start, feature, frame, PropagationMode::kFrame, b);
      EXPECT_EQ(again.gamma_f, fast.gamma_f);
    }
}

// bitwise equality (distinguishes -0.0 from +0.0 and compares NaN payloads)
template <class A, class B>
bool SameBits(const A& a, const B& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0;
}

MsmState StartOf(const RandomSetup& s) {
  MsmState start = MakeRestState(s.model);
  start.x = s.x;
  start.v = s.v;
  for (int i = 0; i < s.model.num_nodes; ++i)
    if (s.model.kind[i] == NodeKind::kFixed) start.x.col(i) = s.model.rest_position.col(i), start.v.col(i).setZero();
  return start;
}

// A start that faults within a frame: kind 0 a zero-length spring (spring 17), kind 1 a
// free node flung away (divergence).
MsmState FaultedStart(const RandomSetup& s, int kind) {
  MsmState start = StartOf(s);
  if (kind == 0) {
    start.x.col(s.model.spring_b[17]) = start.x.col(s.model.spring_a[17]);
  } else {
    int node = s.model.num_nodes / 2;
    while (s.model.kind[node] != NodeKind::kFree) ++node;
    start.v.col(node) = Eigen::Vector3d(0.0, 2000.0, 0.0);
  }
  return start;
}

// the feature and the 12-substep frame of the propagation tests
EmbeddedPoint TestFeature() {
  EmbeddedPoint feature;
  feature.nodes = {3, 40, 77};
  feature.weights = Eigen::Vector3d(0.2, 0.5, 0.3);
  return feature;
}
FrameSpec TestFrame(ManipulationProfile profile, const Eigen::Matrix3Xd* fc) {
  FrameSpec frame;
  frame.profile = profile;
  frame.substeps = 12;
  frame.constraint_force = fc;
  return frame;
}

// The packed AVX2 path (propagation_packed.cc) against the two-pass path, bit for bit:
// spring orders with runs broken and b < a, an odd spring count (a partial last group
// of four), non-uniform and uniform K, with and without f_c, both profiles, a front
// that grows over the frame, and gamma carried over several accumulated frames.
TEST(PackedPropagation, BitIdenticalToTheTwoPassPath) {
  if (!CpuHasAvx2()) GTEST_SKIP() << "no AVX2: PropagateFrame runs the two-pass path";
  for (bool shuffle : {false, true})
    for (bool uniform_k : {false, true})
      for (bool with_fc : {false, true})
        for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
          RandomSetup s = MakeRandomSetup(21, shuffle);
          if (uniform_k) s.model.spring_k.colwise() = s.model.spring_k.col(0);
          // both weight cases with each K case; uniform: the bits of a weightless model, (0, 0, -0)
          const bool uniform_weight = uniform_k == with_fc;
          if (uniform_weight) s.model.weight.colwise() = 0.0 * Eigen::Vector3d(0.0, 0.0, -9.81);
          else
            for (int i = 0; i < s.model.num_nodes; ++i) s.model.weight(2, i) *= 1.0 + 0.01 * (i % 7);
          ASSERT_NE(s.model.num_springs % 4, 0);
          const MsmState start = StartOf(s);
          const EmbeddedPoint feature = TestFeature();
          FrameSpec frame = TestFrame(profile, with_fc ? &s.fc : nullptr);
          PropagationState a(s.model), b(s.model);
          EXPECT_EQ(b.plan().springs.uniform_k, uniform_k);
          EXPECT_EQ(b.plan().uniform_weight, uniform_weight);
          const std::string where = "shuffle " + std::to_string(shuffle) + " uniform_k " + std::to_string(uniform_k) +
                                    " fc " + std::to_string(with_fc) + " uniform_weight " + std::to_string(uniform_weight) + " profile " + std::to_string(int(profile));
          const Propagation two = detail::PropagateFrameTwoPass(s.model, start, feature, frame, PropagationMode::kFrame, a);
          ASSERT_TRUE(detail::PropagateFramePacked(s.model, start, frame, PropagationMode::kFrame, b)) << where;
          EXPECT_TRUE(SameBits(a.ind.x, b.ind.x)) << where;
          EXPECT_TRUE(SameBits(a.ind.v, b.ind.v)) << where;
          EXPECT_EQ(a.ind.t, b.ind.t);
          EXPECT_EQ(a.ind.step, b.ind.step);
          EXPECT_TRUE(SameBits(a.gamma, b.gamma)) << where;
          EXPECT_TRUE(SameBits(a.gamma_v, b.gamma_v)) << where;
          const Propagation packed = PropagateFrame(s.model, start, feature, frame, PropagationMode::kFrame, b);
          EXPECT_TRUE(SameBits(two.gamma_f, packed.gamma_f)) << where;
          EXPECT_TRUE(SameBits(two.ind_r_f, packed.ind_r_f)) << where;
          // accumulated gamma: three frames on each state, gamma carried over
          const PropagationMode accumulated = PropagationMode::kAccumulated;
          MsmState sa = start, sb = start;
          for (int f = 0; f < 3; ++f) {
            const Propagation pa = detail::PropagateFrameTwoPass(s.model, sa, feature, frame, accumulated, a);
            const Propagation pb = PropagateFrame(s.model, sb, feature, frame, accumulated, b);
            ASSERT_FALSE(pa.fault) << pa.fault.Describe();
            EXPECT_TRUE(SameBits(pa.gamma_f, pb.gamma_f)) << where << " accumulated frame " << f;
            EXPECT_TRUE(SameBits(a.gamma, b.gamma)) << where << " accumulated frame " << f;
            EXPECT_TRUE(SameBits(a.gamma_v, b.gamma_v)) << where << " accumulated frame " << f;
            sa = a.ind;
            sb = b.ind;
          }
        }
}

// A fault of the prediction inside the frame: the packed path gives up and
// PropagateFrame reruns the two-pass path, so the fault and the state are the same.
TEST(PackedPropagation, FaultsAreReportedLikeTheTwoPassPath) {
  for (int kind : {0, 1}) {  // a zero-length spring; a node flung away
    const RandomSetup s = MakeRandomSetup(5, false);
    const MsmState start = FaultedStart(s, kind);
    EmbeddedPoint feature;
    FrameSpec frame;
    frame.profile = ManipulationProfile::kRamp;
    PropagationState a(s.model), b(s.model);
    EXPECT_FALSE(detail::PropagateFramePacked(s.model, start, frame, PropagationMode::kFrame, b));
    const Propagation two = detail::PropagateFrameTwoPass(s.model, start, feature, frame, PropagationMode::kFrame, a);
    const Propagation fast = PropagateFrame(s.model, start, feature, frame, PropagationMode::kFrame, b);
    ASSERT_TRUE(two.fault);
    EXPECT_EQ(fast.fault.kind, two.fault.kind);
    EXPECT_EQ(fast.fault.step, two.fault.step);
    EXPECT_EQ(fast.fault.node, two.fault.node);
    EXPECT_TRUE(SameBits(a.ind.x, b.ind.x));
    EXPECT_TRUE(SameBits(a.gamma, b.gamma));
  }
}

// AdvanceFrame on the packed layout against the StepMsm loop, bit for bit, over several
// frames of both profiles (with f_c and without), and a frame that faults.
// One thread or two (the two-part advance: each part writes its own nodes' forces), with
// springs in mesh order or shuffled (then about half of them cross the parts' cut), a
// uniform K or not: the same bits as the StepMsm loop.
TEST(PackedAdvance, BitIdenticalToTheStepMsmLoop) {
  if (!CpuHasAvx2()) GTEST_SKIP() << "no AVX2: AdvanceFrame runs the StepMsm loop";
  for (int threads : {1, 2})
  for (bool uniform_k : {false, true})
  for (bool shuffle : {false, true})
    for (bool with_fc : {false, true})
      for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
        const RandomSetup s = MakeRandomSetup(31, shuffle, uniform_k);
        SCOPED_TRACE(::testing::Message() << "threads " << threads << " uniform_k " << uniform_k << " shuffle "
                                          << shuffle << " fc " << with_fc);
        MsmState a = StartOf(s), b = StartOf(s);
        MsmScratch msm(s.model);
        PropagationState packed(s.model);
        FrameSpec frame;
        frame.profile = profile;
        frame.substeps = 7;
        frame.threads = threads;
        frame.constraint_force = with_fc ? &s.fc : nullptr;
        for (int f = 0; f < 4; ++f) {
          Eigen::Matrix3Xd d(3, 1);
          d.col(0) = Eigen::Vector3d(-4e-4, 1e-4 * f, 2e-4);
          ASSERT_TRUE(testing::AdvanceFrameByStepMsm(s.model, a, d, frame, msm)) << a.fault.Describe();
          MsmState before = b;
          ASSERT_TRUE(detail::AdvanceFramePacked(s.model, b, d, frame, packed));
          EXPECT_TRUE(SameBits(a.x, b.x)) << "frame " << f;
          EXPECT_TRUE(SameBits(a.v, b.v)) << "frame " << f;
          EXPECT_EQ(a.t, b.t);
          EXPECT_EQ(a.step, b.step);
          ASSERT_TRUE(AdvanceFrame(s.model, before, d, frame, packed));  // the public overload
          EXPECT_TRUE(SameBits(before.x, b.x));
        }
      }
  // a diverging node: the packed path gives up, the overload reproduces the fault
  const RandomSetup s = MakeRandomSetup(5, false);
  MsmState a = FaultedStart(s, 1);
  MsmState b = a;
  MsmScratch msm(s.model);
  PropagationState packed(s.model);
  const Eigen::Matrix3Xd d = Eigen::Matrix3Xd::Zero(3, 1);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  EXPECT_FALSE(detail::AdvanceFramePacked(s.model, b, d, frame, packed));
  EXPECT_TRUE(SameBits(a.x, b.x));  // untouched
  frame.threads = 2;  // both parts stop at the fault
  EXPECT_FALSE(detail::AdvanceFramePacked(s.model, b, d, frame, packed));
  EXPECT_TRUE(SameBits(a.x, b.x));
  frame.threads = 1;
  EXPECT_FALSE(testing::AdvanceFrameByStepMsm(s.model, a, d, frame, msm));
  EXPECT_FALSE(AdvanceFrame(s.model, b, d, frame, packed));
  EXPECT_EQ(a.fault.kind, b.fault.kind);
  EXPECT_EQ(a.fault.step, b.fault.step);
  EXPECT_EQ(a.fault.node, b.fault.node);
  EXPECT_TRUE(SameBits(a.x, b.x));
}

// PropagateFrame's kDrift (the loop's drift with gamma = static) against PropagateFrame's ^ind x:
// the same ind_r_f, x_f_start and ^ind x positions, bit for bit, over frames of both
// profiles with f_c and without (the start has a moving manipulated node), on the
// packed and the two-pass paths alike; and the same fault.
TEST(PropagateDrift, SameBitsAsPropagateFrame) {
  for (bool shuffle : {false, true})
    for (bool with_fc : {false, true})
      for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
        const RandomSetup s = MakeRandomSetup(41, shuffle);
        SCOPED_TRACE(::testing::Message() << "shuffle " << shuffle << " fc " << with_fc << " profile " << int(profile));
        const EmbeddedPoint feature = TestFeature();
        const FrameSpec frame = TestFrame(profile, with_fc ? &s.fc : nullptr);
        PropagationState a(s.model), b(s.model), c(s.model);
        MsmState state = StartOf(s);
        ASSERT_NE(state.v.col(s.model.manipulated[0]).norm(), 0.0);
        for (int f = 0; f < 4; ++f) {
          const Propagation full = PropagateFrame(s.model, state, feature, frame, PropagationMode::kFrame, a);
          const Propagation two = detail::PropagateFrameTwoPass(s.model, state, feature, frame, PropagationMode::kFrame, c);
          const Propagation drift = PropagateFrame(s.model, state, feature, frame, PropagationMode::kDrift, b);
          ASSERT_FALSE(full.fault);
          EXPECT_FALSE(drift.fault);
          EXPECT_TRUE(SameBits(full.ind_r_f, drift.ind_r_f)) << "frame " << f;
          EXPECT_TRUE(SameBits(two.ind_r_f, drift.ind_r_f)) << "frame " << f;
          EXPECT_TRUE(SameBits(full.x_f_start, drift.x_f_start)) << "frame " << f;
          EXPECT_TRUE(SameBits(a.ind.x, b.ind.x)) << "frame " << f;
          EXPECT_EQ(drift.gamma_f, Eigen::Matrix3d::Zero());
          EXPECT_NE(drift.ind_r_f.norm(), 0.0);
          // the next frame starts from a moved state
          Eigen::Matrix3Xd d(3, 1);
          d.col(0) = Eigen::Vector3d(-4e-4, 1e-4 * f, 2e-4);
          ASSERT_TRUE(AdvanceFrame(s.model, state, d, frame, b));
        }
      }
  for (int kind : {0, 1}) {  // a zero-length spring; a node flung away
    const RandomSetup s = MakeRandomSetup(5, false);
    const MsmState start = FaultedStart(s, kind);
    EmbeddedPoint feature;
    FrameSpec frame;
    frame.profile = ManipulationProfile::kRamp;
    PropagationState a(s.model), b(s.model);
    const Propagation full = PropagateFrame(s.model, start, feature, frame, PropagationMode::kFrame, a);
    const Propagation drift = PropagateFrame(s.model, start, feature, frame, PropagationMode::kDrift, b);
    ASSERT_TRUE(full.fault) << kind;
    EXPECT_EQ(drift.fault.kind, full.fault.kind) << kind;
    EXPECT_EQ(drift.fault.step, full.fault.step) << kind;
    EXPECT_EQ(drift.fault.node, full.fault.node) << kind;
  }
}

// Settle on the packed path (50 substeps at a time, 1 or 2 threads) against Settle's
// StepMsm loop: the same step count and bits when it settles, and when it runs out of
// steps (173: not a multiple of the 50-step check); with a manipulated node held still.
TEST(PackedSettle, SameStepsAndBitsAsTheStepMsmLoop) {
  for (int threads : {1, 2})
    for (int64_t max_steps : {int64_t{200000}, int64_t{173}}) {
      RandomSetup s = MakeRandomSetup(51, true);
      SCOPED_TRACE(::testing::Message() << "threads " << threads << " max_steps " << max_steps);
      MsmState a = StartOf(s), b = a;
      MsmScratch msm(s.model);
      PropagationState packed(s.model);
      const double v_tol = max_steps > 1000 ? 1e-6 : 0.0;
      const int64_t na = testing::SettleByStepMsm(s.model, a, v_tol, max_steps, msm);
      const int64_t nb = Settle(s.model, b, v_tol, max_steps, packed, threads);
      EXPECT_EQ(na, nb);
      if (max_steps > 1000) EXPECT_GT(na, 0) << "the lattice must settle";
      else EXPECT_EQ(na, -1);
      EXPECT_TRUE(SameBits(a.x, b.x));
      EXPECT_TRUE(SameBits(a.v, b.v));
      EXPECT_EQ(a.step, b.step);
    }
}

}  // namespace
}  // namespace softservo

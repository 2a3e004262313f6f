// The stacked propagation (core/model/propagation_multi.h) and the stacked gamma^inf
// (core/model/static_gamma_multi.h), docs/multipoint.md (M1)-(M5): every column against
// finite differences of the model itself (the one-frame map; the settled map) and against
// the sparse-LU oracle of the M-tool model; F = M = 1 bit for bit the single-point code.
#include "core/model/propagation_multi.h"
#include "core/model/static_gamma_multi.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "tests/support/lattice.h"
#include "tests/support/model_oracles.h"

namespace softservo {
namespace {

struct MultiSetup {
  testing::Lattice lattice;
  MsmModel model;
  std::vector<EmbeddedPoint> features;
};

// 6 x 4 x 3 lattice floating 0.5 mm above the table (no contact: the maps are smooth),
// x = 0 face fixed, `num_tools` tools on the far face, two features in between.
MultiSetup MakeMultiSetup(int num_tools) {
  MultiSetup s;
  s.lattice = testing::MakeLattice(6, 4, 3, 0.01);
  const testing::Lattice& l = s.lattice;
  Eigen::Matrix3Xd nodes = l.nodes;
  nodes.row(2).array() += 5e-4;
  MsmParams p;  // the paper's K = diag(30, 10, 30), D = 0.35
  p.table = true;
  const std::vector<int32_t> all_tools = {l.Index(5, 0, 2), l.Index(5, 3, 2), l.Index(4, 2, 0)};
  const std::vector<int32_t> tools(all_tools.begin(), all_tools.begin() + num_tools);
  s.model = BuildMsmModelFromSprings(nodes, l.springs, l.volume, p, NodesBelow(nodes, 0, 1e-9), tools);
  EmbeddedPoint a, b;
  a.nodes = {l.Index(3, 1, 2), l.Index(3, 2, 2), l.Index(2, 1, 1)};
  a.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  b.nodes = {l.Index(4, 3, 1), l.Index(4, 2, 2), l.Index(3, 3, 2)};
  b.weights = Eigen::Vector3d(0.6, 0.25, 0.15);
  s.features = {a, b};
  return s;
}

Eigen::VectorXd FeaturePositions(const std::vector<EmbeddedPoint>& features, const Eigen::Matrix3Xd& x) {
  Eigen::VectorXd out(3 * features.size());
  for (size_t p = 0; p < features.size(); ++p) out.segment<3>(3 * p) = features[p].Position(x);
  return out;
}

// the one-frame map Delta (3 x M) -> the features at the frame's end, by the plain StepMsm loop
Eigen::VectorXd FrameMap(const MultiSetup& s, const MsmState& start, const Eigen::Matrix3Xd& delta,
                         const FrameSpec& frame) {
  MsmState st = start;
  MsmScratch scratch(s.model);
  EXPECT_TRUE(testing::AdvanceFrameByStepMsm(s.model, st, delta, frame, scratch));
  return FeaturePositions(s.features, st.x);
}

int NumTools(const MsmModel& m) { return static_cast<int>(m.manipulated.size()); }

// settled with every tool at rest, then three ramp frames of every tool moving
MsmState MidMotion(const MultiSetup& s) {
  MsmState st = MakeRestState(s.model);
  MsmScratch scratch(s.model);
  Eigen::Matrix3Xd d(3, NumTools(s.model));
  for (int k = 0; k < d.cols(); ++k) d.col(k) = Eigen::Vector3d(-0.002 + 0.001 * k, 0.001 - 0.0015 * k, 0.001 + 0.0005 * k);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  for (int f = 0; f < 3; ++f) EXPECT_TRUE(testing::AdvanceFrameByStepMsm(s.model, st, d, frame, scratch));
  return st;
}

TEST(ToolViews, EachViewHoldsOneToolAndTheOthersFixedWhereTheyStand) {
  const MultiSetup s = MakeMultiSetup(3);
  const ToolViews views(s.model);
  ASSERT_EQ(views.num_tools(), 3);
  for (int k = 0; k < 3; ++k) {
    const MsmModel& v = views.view(k);
    ASSERT_EQ(v.manipulated, std::vector<int32_t>{s.model.manipulated[k]});
    EXPECT_EQ(v.fixed.size(), s.model.fixed.size() + 2);
    EXPECT_TRUE(std::is_sorted(v.fixed.begin(), v.fixed.end()));
    for (int l = 0; l < 3; ++l) {
      const int32_t m = s.model.manipulated[l];
      EXPECT_EQ(v.kind[m], l == k ? NodeKind::kManipulated : NodeKind::kFixed);
      EXPECT_EQ(v.inv_mass[m], 0.0);
      EXPECT_EQ(l == k, std::find(v.fixed.begin(), v.fixed.end(), m) == v.fixed.end());
    }
    EXPECT_EQ(v.inv_mass, s.model.inv_mass);
  }
  const MultiSetup one = MakeMultiSetup(1);
  const ToolViews single(one.model);
  EXPECT_EQ(&single.view(0), &one.model) << "one tool: the view is the model itself";
  try {
    MakeToolView(s.model, 3);
    ADD_FAILURE() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "MakeToolView: tool 3 out of range, the model has 3 manipulated nodes");
  }
}

// Every column (tool k, axis c) of the stacked one-frame gamma_f against the central
// difference of the M-tool model's own one-frame map (every tool but k held), both
// profiles, at rest and mid-motion; the drift of every feature is the Delta = 0 frame of
// the M-tool model exactly (kFrame and kDrift); (M3) predicts a move of every tool at once
// up to a remainder quadratic in Delta (superposition).
TEST(StackedPropagation, EveryColumnIsTheFiniteDifferenceOfTheOneFrameMap) {
  for (const int num_tools : {2, 3}) {
    const MultiSetup s = MakeMultiSetup(num_tools);
    const ToolViews views(s.model);
    for (const bool mid : {false, true}) {
      const MsmState start = mid ? MidMotion(s) : MakeRestState(s.model);
      for (const auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
        FrameSpec frame;
        frame.profile = profile;
        StackedPropagationState state(views);
        const StackedPropagation p =
            PropagateFrameStacked(views, start, s.features, frame, PropagationMode::kFrame, state);
        ASSERT_FALSE(p.fault);
        ASSERT_EQ(p.gamma_f.rows(), 6);
        ASSERT_EQ(p.gamma_f.cols(), 3 * num_tools);
        const double h = 1e-6;
        Eigen::MatrixXd fd(6, 3 * num_tools);
        for (int k = 0; k < num_tools; ++k)
          for (int c = 0; c < 3; ++c) {
            Eigen::Matrix3Xd d = Eigen::Matrix3Xd::Zero(3, num_tools);
            d(c, k) = h;
            fd.col(3 * k + c) = (FrameMap(s, start, d, frame) - FrameMap(s, start, -d, frame)) / (2 * h);
          }
        for (int k = 0; k < num_tools; ++k)
          for (int f = 0; f < 2; ++f) {
            const Eigen::Matrix3d block = p.gamma_f.block<3, 3>(3 * f, 3 * k), fd_block = fd.block<3, 3>(3 * f, 3 * k);
            ASSERT_GT(fd_block.norm(), 1e-4) << "feature " << f << " must be reached by tool " << k;
            EXPECT_LT((block - fd_block).norm(), 1e-5 * fd_block.norm())
                << "tools " << num_tools << " feature " << f << " tool " << k << " mid " << mid << "\n"
                << block << "\nfd\n" << fd_block;
          }
        // the drift: the Delta = 0 frame of the M-tool model, bit for bit
        const Eigen::Matrix3Xd zero = Eigen::Matrix3Xd::Zero(3, num_tools);
        const Eigen::VectorXd x0 = FeaturePositions(s.features, start.x);
        EXPECT_EQ(p.x_f_start, x0);
        EXPECT_EQ(p.ind_r_f, FrameMap(s, start, zero, frame) - x0);
        StackedPropagationState drift_state(views);
        const StackedPropagation drift =
            PropagateFrameStacked(views, start, s.features, frame, PropagationMode::kDrift, drift_state);
        EXPECT_EQ(drift.ind_r_f, p.ind_r_f);
        EXPECT_EQ(drift.gamma_f, Eigen::MatrixXd(Eigen::MatrixXd::Zero(6, 3 * num_tools)));
        // every view's ^ind x is the model's on every node but the other tools' velocity
        for (int k = 1; k < num_tools; ++k) EXPECT_EQ(state.per_tool[k].ind.x, state.per_tool[0].ind.x);
        EXPECT_EQ(drift_state.ind().x, state.ind().x);
        // (M3) with every tool moving at once
        auto remainder = [&](const Eigen::Matrix3Xd& delta) {
          const Eigen::VectorXd flat = Eigen::Map<const Eigen::VectorXd>(delta.data(), delta.size());
          return (FrameMap(s, start, delta, frame) - (p.x_f_start + p.gamma_f * flat + p.ind_r_f)).norm();
        };
        Eigen::Matrix3Xd delta(3, num_tools);
        for (int k = 0; k < num_tools; ++k) delta.col(k) = Eigen::Vector3d(0.0005 - 0.0003 * k, -0.0003, 0.0004 * (k + 1));
        const double ratio = remainder(delta) / remainder(delta / 4);
        EXPECT_GT(ratio, 14.0) << num_tools << " " << mid;
        EXPECT_LT(ratio, 18.0) << num_tools << " " << mid;
      }
    }
  }
}

// F = M = 1 (and F = 2, M = 1, feature by feature): the stacked propagation is
// PropagateFrame's, bit for bit, in every mode, over two frames (kAccumulated carries on).
TEST(StackedPropagation, OneToolIsPropagateFrameBitForBit) {
  const MultiSetup s = MakeMultiSetup(1);
  const ToolViews views(s.model);
  const MsmState start = MidMotion(s);
  FrameSpec frame;
  frame.profile = ManipulationProfile::kRamp;
  for (const auto mode : {PropagationMode::kFrame, PropagationMode::kAccumulated, PropagationMode::kDrift}) {
    StackedPropagationState one(views), two(views);
    PropagationState single[2] = {PropagationState(s.model), PropagationState(s.model)};
    MsmState from = start;
    for (int frame_i = 0; frame_i < 2; ++frame_i) {
      const StackedPropagation a = PropagateFrameStacked(views, from, {s.features[0]}, frame, mode, one);
      const StackedPropagation b = PropagateFrameStacked(views, from, s.features, frame, mode, two);
      for (int f = 0; f < 2; ++f) {
        const Propagation ref = PropagateFrame(s.model, from, s.features[f], frame, mode, single[f]);
        const Eigen::Matrix3d gf = b.gamma_f.block<3, 3>(3 * f, 0);
        EXPECT_EQ(gf, ref.gamma_f) << f;
        EXPECT_EQ(Eigen::Vector3d(b.ind_r_f.segment<3>(3 * f)), ref.ind_r_f) << f;
        EXPECT_EQ(Eigen::Vector3d(b.x_f_start.segment<3>(3 * f)), ref.x_f_start) << f;
        if (f == 0) {
          EXPECT_EQ(Eigen::Matrix3d(a.gamma_f), ref.gamma_f);
          EXPECT_EQ(Eigen::Vector3d(a.ind_r_f), ref.ind_r_f);
          EXPECT_EQ(Eigen::Vector3d(a.x_f_start), ref.x_f_start);
        }
        if (mode != PropagationMode::kDrift) {
          EXPECT_GT(ref.gamma_f.norm(), 1e-4);
        }
      }
      EXPECT_EQ(one.ind().x, single[0].ind.x);
      from = one.ind();  // the next frame from the prediction's end
    }
  }
}

// the M-tool model settled with its tools where `x` holds them (StepMsm loop, tight)
void SettleTight(const MsmModel& model, MsmState& st) {
  MsmScratch scratch(model);
  ASSERT_GT(testing::SettleByStepMsm(model, st, 1e-13, 4000000, scratch), 0);
}

// d x_F / d p_(k,c) on the settled map, by central differences: tool k moved by +-h along
// c from the settled `base`, every other tool held, settled again.
Eigen::MatrixXd SettledFiniteDifferences(const MultiSetup& s, const MsmState& base, double h) {
  const int num_tools = NumTools(s.model);
  Eigen::MatrixXd fd(3 * s.features.size(), 3 * num_tools);
  for (int k = 0; k < num_tools; ++k)
    for (int c = 0; c < 3; ++c) {
      Eigen::VectorXd side[2];
      for (int sign = 0; sign < 2; ++sign) {
        MsmState st = base;
        st.x(c, s.model.manipulated[k]) += sign == 0 ? h : -h;
        SettleTight(s.model, st);
        side[sign] = FeaturePositions(s.features, st.x);
      }
      fd.col(3 * k + c) = (side[0] - side[1]) / (2 * h);
    }
  return fd;
}

// A settled deformed state: every tool pushed a few mm from rest, settled.
MsmState Deformed(const MultiSetup& s) {
  MsmState st = MakeRestState(s.model);
  for (int k = 0; k < NumTools(s.model); ++k)
    st.x.col(s.model.manipulated[k]) += Eigen::Vector3d(0.003 - 0.002 * k, 0.002 * k - 0.001, 0.0015 + 0.001 * k);
  SettleTight(s.model, st);
  return st;
}

// Every column of the stacked gamma^inf: against the sparse LU of the M-tool model (the
// oracle's own system, tool by tool, every other tool held) of the projected operator the
// CG solves, to 1e-9; against central differences of the settled map — at rest, where
// P(S) = S (no spring compressed), the CG's columns themselves; on a deformed state the
// exact operator's LU (the settled map's derivative), with the CG's projected columns
// apart from it by what the compressed springs make.
TEST(StackedStaticGamma, EveryColumnIsTheSettledMapsDerivativeAndTheLuOracles) {
  for (const int num_tools : {2, 3}) {
    const MultiSetup s = MakeMultiSetup(num_tools);
    const ToolViews views(s.model);
    const MsmState rest = MakeRestState(s.model);
    const MsmState deformed = Deformed(s);
    for (const MsmState* st : {&rest, &deformed}) {
      StackedStaticGammaSolver cg(num_tools);
      ASSERT_TRUE(SolveStaticGammaCgStacked(views, st->x, cg, 1e-12, 5000));
      EXPECT_TRUE(cg.last_ok());
      const Eigen::MatrixXd stacked = StackedStaticGamma(s.features, cg);
      ASSERT_EQ(stacked.rows(), 6);
      ASSERT_EQ(stacked.cols(), 3 * num_tools);
      std::vector<GammaField> psd, exact;
      for (int k = 0; k < num_tools; ++k) {
        psd.push_back(testing::StaticGammaForTool(s.model, st->x, testing::SpringOperator::kPsdProjection, k));
        exact.push_back(testing::StaticGammaForTool(s.model, st->x, testing::SpringOperator::kExact, k));
        const double scale = psd.back().cwiseAbs().maxCoeff();
        EXPECT_LT((cg.per_tool[k].gamma - psd.back()).cwiseAbs().maxCoeff(), 1e-9 * scale) << "tool " << k;
      }
      std::vector<const GammaField*> psd_ptr, exact_ptr;
      for (int k = 0; k < num_tools; ++k) psd_ptr.push_back(&psd[k]), exact_ptr.push_back(&exact[k]);
      const Eigen::MatrixXd lu_psd = StackFeatureGammas(s.features, psd_ptr);
      const Eigen::MatrixXd lu_exact = StackFeatureGammas(s.features, exact_ptr);
      const Eigen::MatrixXd fd = SettledFiniteDifferences(s, *st, 1e-5);
      int compressed = 0;
      double worst_fd = 0;  // max over columns of |LU exact - FD| / |FD|
      for (int k = 0; k < num_tools; ++k) compressed = std::max(compressed, cg.per_tool[k].last_compressed);
      for (int col = 0; col < 3 * num_tools; ++col) {
        const double n = fd.col(col).norm();
        ASSERT_GT(n, 1e-3) << "column " << col;
        EXPECT_LT((lu_exact.col(col) - fd.col(col)).norm(), 1e-5 * n) << "column " << col << " tools " << num_tools;
        EXPECT_LT((lu_psd.col(col) - stacked.col(col)).norm(), 1e-9 * n) << "column " << col;
        if (st == &rest) {
          EXPECT_LT((stacked.col(col) - fd.col(col)).norm(), 1e-5 * n) << "column " << col;
        }
        worst_fd = std::max(worst_fd, (lu_exact.col(col) - fd.col(col)).norm() / n);
      }
      if (st == &rest) {
        EXPECT_EQ(compressed, 0);
      } else {
        ASSERT_GT(compressed, 0) << "the deformed state must compress springs";
        std::printf("tools %d deformed: %d springs compressed, |CG - FD| / |FD| = %.2e\n", num_tools, compressed,
                    (stacked - fd).norm() / fd.norm());
      }
      std::printf("tools %d %s: |LU exact - FD| / |FD| <= %.2e per column\n", num_tools,
                  st == &rest ? "rest" : "deformed", worst_fd);
    }
  }
}

// The one-frame recursion never reset (kAccumulated), run frame after frame at rest with
// every tool held, tends to the static solve's stacked gamma^inf (III-A: the settled
// response), tool by tool: the two stacked paths agree with each other.
TEST(StackedStaticGamma, AccumulatedPropagationTendsToTheStaticSolve) {
  const MultiSetup s = MakeMultiSetup(2);
  const ToolViews views(s.model);
  const MsmState rest = MakeRestState(s.model);
  StackedStaticGammaSolver cg(2);
  ASSERT_TRUE(SolveStaticGammaCgStacked(views, rest.x, cg, 1e-12, 5000));
  const Eigen::MatrixXd stat = StackedStaticGamma(s.features, cg);
  StackedPropagationState state(views);
  FrameSpec frame;
  StackedPropagation p;
  double early = 0;
  for (int f = 0; f < 900; ++f) {
    p = PropagateFrameStacked(views, rest, s.features, frame, PropagationMode::kAccumulated, state);
    if (f == 30) early = (p.gamma_f - stat).norm();
  }
  EXPECT_GT(early, 1e-3 * stat.norm()) << "one second in, the response has not settled yet";
  EXPECT_LT((p.gamma_f - stat).norm(), 1e-8 * stat.norm()) << p.gamma_f << "\nstatic\n" << stat;
}

// F = M = 1 (and F = 2): the stacked solve is SolveStaticGammaCg on the model itself, bit
// for bit (warm start and the next solve included).
TEST(StackedStaticGamma, OneToolIsSolveStaticGammaCgBitForBit) {
  const MultiSetup s = MakeMultiSetup(1);
  const ToolViews views(s.model);
  StackedStaticGammaSolver stacked(1);
  StaticGammaSolver single;
  for (const MsmState& st : {MakeRestState(s.model), MidMotion(s)}) {
    ASSERT_TRUE(SolveStaticGammaCgStacked(views, st.x, stacked, 1e-10, 5000));
    ASSERT_TRUE(SolveStaticGammaCg(s.model, st.x, single, 1e-10, 5000));
    EXPECT_EQ(stacked.per_tool[0].gamma, single.gamma);
    EXPECT_EQ(stacked.per_tool[0].last_iterations, single.last_iterations);
    const Eigen::MatrixXd g = StackedStaticGamma(s.features, stacked);
    for (int f = 0; f < 2; ++f) EXPECT_EQ(Eigen::Matrix3d(g.block<3, 3>(3 * f, 0)), s.features[f].Gamma(single.gamma));
  }
}

// The spread stacked solve gives the whole stacked solve's bits, on the call fixed by the
// tools' iteration counts (one tool per call: sum over tools of ceil(iterations / budget)).
TEST(StackedStaticGamma, SpreadSolveGivesTheWholeSolvesBits) {
  const MultiSetup s = MakeMultiSetup(2);
  const ToolViews views(s.model);
  const MsmState st = MidMotion(s);
  for (const int budget : {1, 7, 1000000}) {
    StackedStaticGammaSolver whole(2), spread(2);
    ASSERT_TRUE(SolveStaticGammaCgStacked(views, st.x, whole, 1e-8, 5000));
    Eigen::Matrix3Xd x = st.x;
    BeginStaticGammaCgStacked(views, x, spread, 1e-8, 5000);
    x.setZero();  // copied
    EXPECT_TRUE(spread.solving());
    int calls = 0;
    while (!ContinueStaticGammaCgStacked(views, spread, budget)) ASSERT_LT(++calls, 100000);
    ++calls;
    EXPECT_FALSE(spread.solving());
    EXPECT_TRUE(spread.last_ok());
    int expected = 0;
    for (int k = 0; k < 2; ++k) {
      EXPECT_EQ(spread.per_tool[k].gamma, whole.per_tool[k].gamma) << "tool " << k << " budget " << budget;
      expected += std::max(1, (whole.per_tool[k].last_iterations + budget - 1) / budget);
    }
    EXPECT_EQ(calls, expected) << budget;
  }
  StackedStaticGammaSolver wrong(3);
  EXPECT_THROW(SolveStaticGammaCgStacked(views, st.x, wrong), std::invalid_argument);
}

}  // namespace
}  // namespace softservo

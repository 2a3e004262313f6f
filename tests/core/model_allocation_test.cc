// No allocation inside a frame: PropagateFrame (every mode), AdvanceFrame (one and two
// threads) and the static gamma solve (one and two threads) allocate nothing after a
// warm-up call. Counted: operator new (tests/support/count_allocations.cc), aligned
// operator new and malloc (Eigen allocates with malloc), defined below for this test.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/static_gamma.h"
#include "tests/support/count_allocations.h"
#include "tests/support/lattice.h"

namespace {
std::atomic<bool> g_counting_raw{false};
std::atomic<int64_t> g_raw{0};
}  // namespace

extern "C" void* __libc_malloc(std::size_t size);
extern "C" void* malloc(std::size_t size) {
  if (g_counting_raw.load(std::memory_order_relaxed)) g_raw.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
void* operator new(std::size_t size, std::align_val_t align) {
  if (g_counting_raw.load(std::memory_order_relaxed)) g_raw.fetch_add(1, std::memory_order_relaxed);
  const std::size_t a = static_cast<std::size_t>(align);
  if (void* p = std::aligned_alloc(a, (size + a - 1) / a * a)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace softservo {
namespace {

// allocations (operator new, aligned new, malloc) made by fn
template <class Fn>
int64_t CountAllocations(Fn&& fn) {
  g_raw = 0;
  g_counting_raw = true;
  testing::AllocationCounter counter;
  fn();
  g_counting_raw = false;
  return counter.count() + g_raw.load();
}

TEST(ModelAllocations, NoneInsideAFrameAfterAWarmUp) {
  auto l = testing::MakeLattice(6, 4, 3, 0.01);
  MsmParams p;
  p.table = true;
  p.weight_density = 200;
  const MsmModel model =
      BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, p, NodesBelow(l.nodes, 0, 1e-9), {l.Index(5, 2, 2)});
  EmbeddedPoint feature;
  feature.nodes = {l.Index(3, 1, 2), l.Index(3, 2, 2), l.Index(2, 1, 1)};
  feature.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  MsmState state = MakeRestState(model);
  PropagationState prop(model);
  StaticGammaSolver solver;
  const Eigen::Matrix3Xd fc = Eigen::Matrix3Xd::Constant(3, model.num_nodes, 1e-4);
  Eigen::Matrix3Xd delta(3, 1);
  delta.col(0) = Eigen::Vector3d(-0.001, 0.0005, -0.0008);
  // every case twice: the first pass is the warm-up (the second thread starts, the
  // solver's workspace is made), the second must allocate nothing
  for (int pass = 0; pass < 2; ++pass)
    for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp})
      for (int threads : {1, 2}) {
        SCOPED_TRACE(::testing::Message() << "profile " << int(profile) << " threads " << threads);
        FrameSpec frame;
        frame.profile = profile;
        frame.threads = threads;
        frame.constraint_force = &fc;
        for (auto mode : {PropagationMode::kFrame, PropagationMode::kAccumulated, PropagationMode::kDrift}) {
          const int64_t n = CountAllocations([&] { EXPECT_FALSE(PropagateFrame(model, state, feature, frame, mode, prop).fault); });
          if (pass == 1) {
            EXPECT_EQ(n, 0) << "PropagateFrame, mode " << int(mode);
          }
        }
        const int64_t advance = CountAllocations([&] { EXPECT_TRUE(AdvanceFrame(model, state, delta, frame, prop)); });
        if (pass == 1) {
          EXPECT_EQ(advance, 0) << "AdvanceFrame";
        }
        const int64_t solve =
            CountAllocations([&] { EXPECT_TRUE(SolveStaticGammaCg(model, state.x, solver, 1e-4, 1500, true, threads)); });
        if (pass == 1) {
          EXPECT_EQ(solve, 0) << "SolveStaticGammaCg";
        }
      }
  // the counter sees allocations
  EXPECT_GT(CountAllocations([] {
              Eigen::VectorXd v(100);
              v.setZero();
              EXPECT_EQ(v.sum(), 0.0);
            }),
            0);
  EXPECT_GT(CountAllocations([] { ::operator delete(::operator new(16)); }), 0);
}

}  // namespace
}  // namespace softservo

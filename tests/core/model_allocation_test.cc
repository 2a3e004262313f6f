// No allocation inside a frame: PropagateFrame (every mode), AdvanceFrame (one and two
// threads) and the static gamma solve (one and two threads) allocate nothing after a
// warm-up call. Counted: operator new (tests/support/count_allocations.cc), aligned
// operator new and malloc (Eigen allocates with malloc), defined below for this test.
// No thread started inside a frame once PropagationState and StaticGammaSolver are made
// with threads = 2 (threads counted in /proc/self/task), and the second thread of a
// two-thread job allocates nothing, even in the first frame (it must not throw: its
// halves wait on each other). And the checks of the model a state or solver is used with.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <new>
#include <stdexcept>
#include <thread>

#include "core/model/msm.h"
#include "core/model/propagation.h"
#include "core/model/static_gamma.h"
#include "core/util/cpu.h"
#include "tests/support/count_allocations.h"
#include "tests/support/lattice.h"

namespace {
std::atomic<bool> g_counting_raw{false};
std::atomic<int64_t> g_raw{0};
// allocations made on another thread than g_main_thread while g_counting_other is set
std::atomic<bool> g_counting_other{false};
std::atomic<int64_t> g_other{0};
std::thread::id g_main_thread;

void CountRaw() {
  if (g_counting_raw.load(std::memory_order_relaxed)) g_raw.fetch_add(1, std::memory_order_relaxed);
  if (g_counting_other.load(std::memory_order_relaxed) && std::this_thread::get_id() != g_main_thread)
    g_other.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

extern "C" void* __libc_malloc(std::size_t size);
extern "C" void* malloc(std::size_t size) {
  CountRaw();
  return __libc_malloc(size);
}
void* operator new(std::size_t size, std::align_val_t align) {
  CountRaw();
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

// allocations made by fn on threads other than the calling one
template <class Fn>
int64_t CountOtherThreadAllocations(Fn&& fn) {
  g_main_thread = std::this_thread::get_id();
  g_other = 0;
  g_counting_other = true;
  fn();
  g_counting_other = false;
  return g_other.load();
}

// threads of this process
int CountThreads() {
  const std::filesystem::directory_iterator tasks("/proc/self/task");
  return static_cast<int>(std::distance(begin(tasks), end(tasks)));
}

// a lattice on a table, fixed at its base, manipulated at a top corner
MsmModel MakeModel(int nx, int ny, int nz) {
  auto l = testing::MakeLattice(nx, ny, nz, 0.01);
  MsmParams p;
  p.table = true;
  p.weight_density = 200;
  return BuildMsmModelFromSprings(l.nodes, l.springs, l.volume, p, NodesBelow(l.nodes, 0, 1e-9),
                                  {l.Index(nx - 1, ny / 2, nz - 1)});
}

EmbeddedPoint MakeFeature() {
  const auto l = testing::MakeLattice(6, 4, 3, 0.01);
  EmbeddedPoint feature;
  feature.nodes = {l.Index(3, 1, 2), l.Index(3, 2, 2), l.Index(2, 1, 1)};
  feature.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  return feature;
}

TEST(ModelAllocations, NoneInsideAFrameAfterAWarmUp) {
  const MsmModel model = MakeModel(6, 4, 3);
  const EmbeddedPoint feature = MakeFeature();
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
            CountAllocations([&] { EXPECT_TRUE(SolveStaticGammaCg(model, state.x, solver, 1e-4, 1500, threads)); });
        if (pass == 1) {
          EXPECT_EQ(solve, 0) << "SolveStaticGammaCg";
        }
        const int64_t spread = CountAllocations([&] {
          BeginStaticGammaCg(model, state.x, solver, 1e-6, 1500, threads);
          for (int call = 0; call < 10000 && !ContinueStaticGammaCg(model, solver, 3); ++call) {
          }
          EXPECT_TRUE(solver.last_ok);
        });
        if (pass == 1) {
          EXPECT_EQ(spread, 0) << "BeginStaticGammaCg, ContinueStaticGammaCg";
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

// Made with threads = 2, PropagationState and StaticGammaSolver start their second
// threads before any frame: the first frames (cold: PropagateFrame in every mode,
// AdvanceFrame, Settle, the static solve, all on two threads) start none, and the second
// thread allocates nothing in them (the solve's column buffers are sized before the
// threaded part).
TEST(ModelThreads, NoneStartedInsideAFrameAfterConstruction) {
  const MsmModel model = MakeModel(6, 4, 3);
  const EmbeddedPoint feature = MakeFeature();
  MsmState state = MakeRestState(model);
  const Eigen::Matrix3Xd fc = Eigen::Matrix3Xd::Constant(3, model.num_nodes, 1e-4);
  Eigen::Matrix3Xd delta(3, 1);
  delta.col(0) = Eigen::Vector3d(-0.001, 0.0005, -0.0008);
  const int before = CountThreads();
  PropagationState prop(model, 2);
  StaticGammaSolver solver;
  solver.Reserve(model, 2);
  const int after = CountThreads();
  // the solver's second thread; the advance's where it runs on the packed layout (AVX2)
  EXPECT_EQ(after, before + 1 + (CpuHasAvx2() ? 1 : 0));
  for (auto profile : {ManipulationProfile::kStep, ManipulationProfile::kRamp}) {
    SCOPED_TRACE(::testing::Message() << "profile " << int(profile));
    FrameSpec frame;
    frame.profile = profile;
    frame.threads = 2;
    frame.constraint_force = &fc;
    const int64_t other = CountOtherThreadAllocations([&] {
      for (auto mode : {PropagationMode::kFrame, PropagationMode::kAccumulated, PropagationMode::kDrift})
        EXPECT_FALSE(PropagateFrame(model, state, feature, frame, mode, prop).fault) << int(mode);
      EXPECT_TRUE(AdvanceFrame(model, state, delta, frame, prop));
      EXPECT_TRUE(SolveStaticGammaCg(model, state.x, solver, 1e-4, 1500, 2));
      BeginStaticGammaCg(model, state.x, solver, 1e-6, 1500, 2);
      for (int call = 0; call < 10000 && !ContinueStaticGammaCg(model, solver, 3); ++call) {
      }
      EXPECT_EQ(Settle(model, state, 1e-12, 2 * kSettleCheckSteps, prop, 2), -1);
    });
    EXPECT_EQ(other, 0) << "allocations on the second threads";
    EXPECT_EQ(CountThreads(), after) << "a thread was started inside a frame";
  }
  // the check sees threads
  {
    std::atomic<bool> counted{false};  // (the thread must not end before it is counted)
    std::thread t([&counted] {
      while (!counted.load()) std::this_thread::yield();
    });
    EXPECT_EQ(CountThreads(), after + 1);
    counted.store(true);
    t.join();
  }
}

// A solver reused on another model (another size) drops the warm start and the
// workspace of the first: it reads nothing out of bounds (asan/valgrind would see it;
// here the results) and gives a fresh solver's result, bit for bit.
TEST(StaticGammaSolverReuse, AnotherModelGivesAFreshSolversResult) {
  const MsmModel a = MakeModel(6, 4, 3), b = MakeModel(5, 3, 3);
  const MsmState sa = MakeRestState(a), sb = MakeRestState(b);
  auto same = [](const StaticGammaSolver& x, const StaticGammaSolver& y) {
    return x.last_iterations == y.last_iterations && x.last_residual == y.last_residual && x.last_ok == y.last_ok &&
           x.gamma.rows() == y.gamma.rows() && x.gamma.cols() == y.gamma.cols() && x.gamma == y.gamma;
  };
  for (int threads : {1, 2}) {
    SCOPED_TRACE(::testing::Message() << "threads " << threads);
    StaticGammaSolver reused, fresh_a, fresh_b;
    ASSERT_TRUE(SolveStaticGammaCg(a, sa.x, reused, 1e-8, 2000, threads));
    ASSERT_TRUE(SolveStaticGammaCg(b, sb.x, reused, 1e-8, 2000, threads));
    ASSERT_TRUE(SolveStaticGammaCg(b, sb.x, fresh_b, 1e-8, 2000, threads));
    EXPECT_EQ(reused.gamma.cols(), b.num_nodes);
    EXPECT_TRUE(same(reused, fresh_b));
    ASSERT_TRUE(SolveStaticGammaCg(a, sa.x, reused, 1e-8, 2000, threads));  // and back
    ASSERT_TRUE(SolveStaticGammaCg(a, sa.x, fresh_a, 1e-8, 2000, threads));
    EXPECT_TRUE(same(reused, fresh_a));
  }
}

// A move takes the workspace and the thread along (the moved-to solver starts no thread
// and allocates nothing); the moved-from one solves again as a fresh solver.
TEST(StaticGammaSolverReuse, AMoveKeepsTheWorkspace) {
  const MsmModel model = MakeModel(6, 4, 3);
  const MsmState st = MakeRestState(model);
  StaticGammaSolver first, fresh;
  ASSERT_TRUE(SolveStaticGammaCg(model, st.x, first, 1e-8, 2000, 2));
  const StaticGammaSolver copy = first;  // (a copy: the warm start, no workspace)
  EXPECT_EQ(copy.gamma, first.gamma);
  EXPECT_EQ(copy.workspace.p, nullptr);
  const int threads = CountThreads();
  StaticGammaSolver moved = std::move(first);
  EXPECT_NE(moved.workspace.p, nullptr);
  const int64_t n = CountAllocations([&] { EXPECT_TRUE(SolveStaticGammaCg(model, st.x, moved, 1e-8, 2000, 2)); });
  EXPECT_EQ(n, 0);
  EXPECT_EQ(CountThreads(), threads);
  StaticGammaSolver assigned;
  assigned = std::move(moved);
  EXPECT_NE(assigned.workspace.p, nullptr);
  ASSERT_TRUE(SolveStaticGammaCg(model, st.x, first, 1e-8, 2000, 2));  // moved from
  ASSERT_TRUE(SolveStaticGammaCg(model, st.x, fresh, 1e-8, 2000, 2));
  EXPECT_EQ(first.gamma, fresh.gamma);
  EXPECT_EQ(first.last_iterations, fresh.last_iterations);
}

// A PropagationState is used only with a model of its node and spring counts, and not
// after a move.
TEST(PropagationStateChecks, AnotherModelOrAMovedFromStateThrows) {
  const MsmModel a = MakeModel(6, 4, 3), b = MakeModel(5, 3, 3);
  const EmbeddedPoint feature = MakeFeature();
  MsmState sb = MakeRestState(b);
  PropagationState prop(a);
  FrameSpec frame;
  Eigen::Matrix3Xd delta = Eigen::Matrix3Xd::Zero(3, 1);
  EmbeddedPoint on_b;
  on_b.nodes = {0, 1, 2};
  on_b.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  for (auto mode : {PropagationMode::kFrame, PropagationMode::kAccumulated, PropagationMode::kDrift})
    EXPECT_THROW(PropagateFrame(b, sb, on_b, frame, mode, prop), std::invalid_argument) << int(mode);
  EXPECT_THROW(AdvanceFrame(b, sb, delta, frame, prop), std::invalid_argument);
  EXPECT_THROW(Settle(b, sb, 1e-9, 100, prop), std::invalid_argument);
  MsmState sa = MakeRestState(a);
  EXPECT_TRUE(AdvanceFrame(a, sa, delta, frame, prop));  // its own model
  PropagationState moved = std::move(prop);
  EXPECT_TRUE(AdvanceFrame(a, sa, delta, frame, moved));
  EXPECT_THROW(AdvanceFrame(a, sa, delta, frame, prop), std::invalid_argument);
  EXPECT_THROW(PropagateFrame(a, sa, feature, frame, PropagationMode::kFrame, prop), std::invalid_argument);
  EXPECT_THROW(Settle(a, sa, 1e-9, 100, prop), std::invalid_argument);
}

}  // namespace
}  // namespace softservo

// core/util/two_threads.h: the barrier orders two threads' phases; WorkerPair runs both
// halves of each job, makes the worker's writes visible, passes exceptions on, survives
// them and shuts down.
#include "core/util/two_threads.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <vector>

namespace softservo {
namespace {

// Each phase a thread writes its slot, then after the barrier reads the other's: a
// missing wait or release would let one thread see the previous phase's value.
TEST(SpinBarrier, OrdersThePhasesOfTwoThreads) {
  SpinBarrier barrier;
  constexpr int kPhases = 20000;
  std::vector<int> slot(2, -1);
  int mismatches[2] = {0, 0};
  auto work = [&](int me) {
    for (int k = 0; k < kPhases; ++k) {
      slot[me] = k;
      barrier.Wait();
      mismatches[me] += slot[1 - me] != k;
      barrier.Wait();  // nobody writes the next phase before both have read
    }
  };
  std::thread other(work, 1);
  work(0);
  other.join();
  EXPECT_EQ(mismatches[0], 0);
  EXPECT_EQ(mismatches[1], 0);
}

TEST(WorkerPair, RunsBothHalvesAndPassesExceptionsOn) {
  WorkerPair pair;
  std::vector<int> out(2, 0);
  for (int job = 1; job <= 1000; ++job) {
    pair.Run([&](int half) { out[half] = job * (half + 1); });
    ASSERT_EQ(out[0], job);
    ASSERT_EQ(out[1], 2 * job) << "the worker's write must be visible when Run returns";
  }
  for (int thrower : {0, 1}) {
    EXPECT_THROW(pair.Run([&](int half) {
                   if (half == thrower) throw std::runtime_error("half " + std::to_string(half));
                   out[half] = -1;
                 }),
                 std::runtime_error)
        << thrower;
    EXPECT_EQ(out[1 - thrower], -1) << "the other half still ran";
    pair.Run([&](int half) { out[half] = 7; });  // and the pair still works
    EXPECT_EQ(out[0] + out[1], 14);
  }
  // both throw: fn(0)'s exception wins
  try {
    pair.Run([](int half) { throw std::runtime_error(half == 0 ? "zero" : "one"); });
    ADD_FAILURE() << "expected an exception";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "zero");
  }
}  // destruction: the worker is told to quit and joined (a hang here fails by timeout)

}  // namespace
}  // namespace softservo

// The per-pixel random numbers of the sensor model: ziggurat normals and the rounded
// Gaussian table have the right distribution; generators are deterministic.
#include "sim/fast_random.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace softservo::sim {
namespace {

TEST(Xoshiro256, SameSeedSameStreamDifferentSeedDifferentStream) {
  Xoshiro256 a(42), b(42), c(43);
  bool differs = false;
  for (int i = 0; i < 1000; ++i) {
    const uint64_t x = a(), y = b(), z = c();
    ASSERT_EQ(x, y);
    differs |= x != z;
  }
  EXPECT_TRUE(differs);
}

// 4 M samples: mean 0 +- 0.003 (std error 5e-4), variance 1 +- 0.005 (7e-4), fourth
// moment 3 +- 0.03 (~3.5e-3), tail probabilities within 5 % of Phi's, including
// beyond r = 3.44 where the ziggurat switches to its tail algorithm.
TEST(ZigguratNormal, MomentsAndTailsOfAStandardNormal) {
  const ZigguratNormal normal;
  Xoshiro256 rng(7);
  const int n = 4'000'000;
  double s1 = 0, s2 = 0, s4 = 0;
  int beyond1 = 0, beyond2 = 0, beyond3_5 = 0, positive = 0;
  for (int i = 0; i < n; ++i) {
    const double x = normal(rng);
    s1 += x;
    s2 += x * x;
    s4 += x * x * x * x;
    beyond1 += std::abs(x) > 1;
    beyond2 += std::abs(x) > 2;
    beyond3_5 += std::abs(x) > 3.5;
    positive += x > 0;
  }
  EXPECT_NEAR(s1 / n, 0.0, 0.003);
  EXPECT_NEAR(s2 / n, 1.0, 0.005);
  EXPECT_NEAR(s4 / n, 3.0, 0.03);
  EXPECT_NEAR(positive / double(n), 0.5, 0.002);
  EXPECT_NEAR(beyond1 / double(n), std::erfc(1 / std::sqrt(2.0)), 0.05 * std::erfc(1 / std::sqrt(2.0)));
  EXPECT_NEAR(beyond2 / double(n), std::erfc(2 / std::sqrt(2.0)), 0.05 * std::erfc(2 / std::sqrt(2.0)));
  const double p35 = std::erfc(3.5 / std::sqrt(2.0));  // 4.65e-4: ~1860 samples
  EXPECT_NEAR(beyond3_5 / double(n), p35, 0.1 * p35);
}

// The quantile table: entry u is Phi^-1((u + 1/2) / 2^16): Phi(entry) within 1e-7 of
// that probability; symmetric; moments over all entries: mean 0, variance 1 - 6e-4
// (tails beyond 4.33 cut), fourth moment 3 - 0.02.
TEST(QuantileNormalTable, EntriesAreNormalQuantiles) {
  const QuantileNormalTable table;
  double s2 = 0, s4 = 0;
  for (uint32_t u = 0; u < 65536; ++u) {
    const double x = table[u];
    const double p = 0.5 * std::erfc(-x / std::sqrt(2.0));
    ASSERT_NEAR(p, (u + 0.5) / 65536, 1e-7 + 1e-6 * p) << u;  // float rounding of x
    ASSERT_EQ(table[u], -table[65535 - u]);
    s2 += x * x;
    s4 += x * x * x * x;
  }
  EXPECT_NEAR(s2 / 65536, 1.0, 1e-3);
  EXPECT_NEAR(s4 / 65536, 3.0, 0.05);
  EXPECT_GT(table[65535], 4.3f);  // Phi^-1(1 - 2^-17) = 4.325
  EXPECT_LT(table[65535], 4.35f);
}

// The table's distribution is that of round(sigma Z): compare its probabilities with
// Phi((k + 1/2)/sigma) - Phi((k - 1/2)/sigma) to 2^-16 (one entry) each.
TEST(RoundedGaussianTable, HoldsTheDistributionOfRoundedGaussian) {
  for (double sigma : {0.5, 2.0, 7.0}) {
    const RoundedGaussianTable table(sigma);
    std::vector<int> count(256, 0);
    for (uint32_t u = 0; u < 65536; ++u) ++count[table[u] + 128];
    for (int k = -20; k <= 20; ++k) {
      const double phi_hi = 0.5 * std::erfc(-(k + 0.5) / (sigma * std::sqrt(2.0)));
      const double phi_lo = 0.5 * std::erfc(-(k - 0.5) / (sigma * std::sqrt(2.0)));
      EXPECT_NEAR(count[k + 128] / 65536.0, phi_hi - phi_lo, 1.5 / 65536) << "sigma " << sigma << " k " << k;
    }
  }
  const RoundedGaussianTable zero(0.0);
  for (uint32_t u = 0; u < 65536; u += 97) EXPECT_EQ(zero[u], 0);
  EXPECT_THROW(RoundedGaussianTable(-1.0), std::invalid_argument);
}

}  // namespace
}  // namespace softservo::sim

// Fast, seeded random numbers for the per-pixel sensor model (a 640 x 480 frame needs
// ~0.3 M Gaussian depth draws and ~0.9 M colour draws in a few ms; std::normal_distribution
// costs ~20 ns a draw). Every generator here is deterministic from its seed and portable
// (no implementation-defined std:: distributions).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace softservo::sim {

// xoshiro256++ (Blackman & Vigna 2019), seeded through SplitMix64.
class Xoshiro256 {
 public:
  using result_type = uint64_t;
  explicit Xoshiro256(uint64_t seed = 0) { Seed(seed); }
  void Seed(uint64_t seed) {
    for (auto& s : s_) {
      seed += 0x9E3779B97F4A7C15ull;  // SplitMix64
      uint64_t z = seed;
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
      s = z ^ (z >> 31);
    }
  }
  static constexpr uint64_t min() { return 0; }
  static constexpr uint64_t max() { return ~uint64_t{0}; }
  uint64_t operator()() {
    const uint64_t result = Rotl(s_[0] + s_[3], 23) + s_[0];
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<uint64_t, 4> s_{};
};

// Uniform in the open interval (0, 1) from the top 53 bits of one draw.
inline double UniformOpen01(uint64_t bits) { return (static_cast<double>(bits >> 11) + 0.5) * 0x1.0p-53; }

// Standard normal by the ziggurat method of Marsaglia & Tsang (J. Stat. Softw. 5(8),
// 2000; 128 layers, tables as in their rnorrexp.c). One 64-bit draw per sample in
// ~98.8 % of cases: the low 7 bits pick the layer, the high 32 bits the abscissa
// (separate bits, avoiding the layer/value correlation Doornik (2005) pointed out in
// the original). Exact in distribution (tail by Marsaglia's exponential method).
// Exact, untruncated alternative to QuantileNormalTable (which the camera uses: ~4x
// cheaper); ~6 ns a sample on the 2-core CI machine.
class ZigguratNormal {
 public:
  ZigguratNormal() {
    const double m1 = 2147483648.0;  // 2^31
    double dn = kR, tn = dn;
    const double vn = 9.91256303526217e-3;  // area of each layer
    const double q = vn / std::exp(-0.5 * dn * dn);
    kn_[0] = static_cast<uint32_t>((dn / q) * m1);
    kn_[1] = 0;
    wn_[0] = q / m1;
    wn_[127] = dn / m1;
    fn_[0] = 1.0;
    fn_[127] = std::exp(-0.5 * dn * dn);
    for (int i = 126; i >= 1; --i) {
      dn = std::sqrt(-2.0 * std::log(vn / dn + std::exp(-0.5 * dn * dn)));
      kn_[i + 1] = static_cast<uint32_t>((dn / tn) * m1);
      tn = dn;
      fn_[i] = std::exp(-0.5 * dn * dn);
      wn_[i] = dn / m1;
    }
  }

  template <class Rng>
  double operator()(Rng& rng) const {
    for (;;) {
      const uint64_t bits = rng();
      const int32_t hz = static_cast<int32_t>(static_cast<uint32_t>(bits >> 32));
      const int iz = static_cast<int>(bits & 127u);
      const uint32_t abs_hz = hz < 0 ? static_cast<uint32_t>(-static_cast<int64_t>(hz)) : static_cast<uint32_t>(hz);
      const double x = hz * wn_[iz];
      if (abs_hz < kn_[iz]) return x;  // inside the layer's rectangle
      if (iz == 0) {                    // base layer: the tail beyond r
        double xt, y;
        do {
          xt = -std::log(UniformOpen01(rng())) / kR;
          y = -std::log(UniformOpen01(rng()));
        } while (y + y < xt * xt);
        return hz > 0 ? kR + xt : -kR - xt;
      }
      // wedge: accept under the density
      if (fn_[iz] + UniformOpen01(rng()) * (fn_[iz - 1] - fn_[iz]) < std::exp(-0.5 * x * x)) return x;
    }
  }

 private:
  static constexpr double kR = 3.442619855899;  // start of the tail
  std::array<uint32_t, 128> kn_{};
  std::array<double, 128> wn_{}, fn_{};
};

// Standard normal by inversion, four samples per 64-bit draw: entry u of the table is
// the quantile Phi^-1((u + 1/2) / 2^16), so a uniform 16-bit index gives the normal
// distribution exactly to 2^-16 in probability, with the tails beyond the extreme
// entries (|z| > 4.33) cut. About 4x cheaper than the
// ziggurat (one random draw per four samples, one L2-resident lookup each); used for
// the per-pixel depth noise. Built once (Newton on erfc, ~10 ms), then immutable.
class QuantileNormalTable {
 public:
  QuantileNormalTable() {
    const double sqrt2 = std::sqrt(2.0), inv_sqrt_2pi = 0.3989422804014327;
    double x = 0;
    for (int u = 32768; u < 65536; ++u) {  // upper half; the lower half by symmetry
      const double p = (u + 0.5) / 65536.0;
      for (int it = 0; it < 50; ++it) {  // Newton from the previous quantile: monotone, fast
        const double cdf = 0.5 * std::erfc(-x / sqrt2);
        const double step = (cdf - p) / (inv_sqrt_2pi * std::exp(-0.5 * x * x));
        x -= step;
        if (std::abs(step) < 1e-13) break;
      }
      table_[u] = static_cast<float>(x);
      table_[65535 - u] = static_cast<float>(-x);
    }
  }
  float operator[](uint32_t bits16) const { return table_[bits16 & 0xFFFFu]; }

 private:
  std::array<float, 65536> table_{};
};

// round(sigma Z), Z standard normal, as a lookup of 16 random bits: entry u is the
// quantile at probability (u + 1/2) / 2^16 of the discrete distribution
// P(k) = Phi((k + 1/2)/sigma) - Phi((k - 1/2)/sigma), so the distribution is exact to
// 2^-16 in probability (values beyond the 1.5e-5 quantiles, |k| > ~4.3 sigma, are cut).
// Used for the colour noise (integer levels), four samples per 64-bit draw.
class RoundedGaussianTable {
 public:
  explicit RoundedGaussianTable(double sigma = 0) {
    if (!(sigma >= 0 && sigma <= 25))
      throw std::invalid_argument("RoundedGaussianTable: sigma expected in [0, 25] levels, got " +
                                  std::to_string(sigma));
    if (sigma == 0) {
      table_.fill(0);
      return;
    }
    int k = -127;
    auto cdf = [&](int kk) { return 0.5 * std::erfc(-(kk + 0.5) / (sigma * std::sqrt(2.0))); };
    for (int u = 0; u < 65536; ++u) {
      const double p = (u + 0.5) / 65536.0;
      while (k < 127 && cdf(k) < p) ++k;
      table_[u] = static_cast<int8_t>(k);
    }
  }
  int8_t operator[](uint32_t bits16) const { return table_[bits16 & 0xFFFFu]; }

 private:
  std::array<int8_t, 65536> table_{};
};

}  // namespace softservo::sim

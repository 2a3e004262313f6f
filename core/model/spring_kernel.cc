#include "core/model/spring_kernel.h"

#include <algorithm>
#include <cmath>
#include <limits>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define SOFTSERVO_SPRING_AVX2 1
#define SOFTSERVO_TARGET_AVX2 __attribute__((target("avx2")))
#endif

namespace softservo {
namespace detail {

// ---------------------------------------------------------------- plain reference

namespace {

// the per-spring step of (2): f_a += f_s, f_b -= f_s; returns false (nothing added) for
// a zero-length spring
inline bool AddSpringForce(const MsmModel& m, const double* __restrict xp, double* __restrict fp,
                           double* __restrict alpha_out, int s) {
  const int a = m.spring_a[s], b = m.spring_b[s];
  const double dx = xp[3 * b] - xp[3 * a];
  const double dy = xp[3 * b + 1] - xp[3 * a + 1];
  const double dz = xp[3 * b + 2] - xp[3 * a + 2];
  const double len = std::sqrt(dx * dx + dy * dy + dz * dz);
  const double alpha = (len - m.rest_length[s]) / len;
  if (alpha_out) alpha_out[s] = alpha;
  if (!(len > 0)) return false;
  const double* k = m.spring_k.data() + 3 * s;
  const double fx = k[0] * alpha * dx;
  const double fy = k[1] * alpha * dy;
  const double fz = k[2] * alpha * dz;
  fp[3 * a] += fx;
  fp[3 * a + 1] += fy;
  fp[3 * a + 2] += fz;
  fp[3 * b] -= fx;
  fp[3 * b + 1] -= fy;
  fp[3 * b + 2] -= fz;
  return true;
}

}  // namespace

int AddSpringForces(const MsmModel& m, const double* __restrict xp, double* __restrict fp,
                    double* __restrict alpha_out) {
  int degenerate = -1;
  for (int s = 0; s < m.num_springs; ++s)
    if (!AddSpringForce(m, xp, fp, alpha_out, s)) degenerate = s;
  return degenerate;
}

void AddSpringTangents(const MsmModel& m, const double* __restrict xp, const double* __restrict alpha,
                       const double* __restrict inv_l0, const double* __restrict gp, double* __restrict gsp,
                       const int32_t* order, int count) {
  const int32_t* A = m.spring_a.data();
  const int32_t* B = m.spring_b.data();
  const double* L0 = m.rest_length.data();
  const double* K = m.spring_k.data();
  double acc[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  int cur = -1;
  for (int q = 0; q < count; ++q) {
    const int sp = order ? order[q] : q;
    const int a = A[sp], b = B[sp];
    if (a != cur) {
      if (cur >= 0)
        for (int e = 0; e < 9; ++e) gsp[9 * cur + e] = acc[e];
      cur = a;
      for (int e = 0; e < 9; ++e) acc[e] = gsp[9 * a + e];
    }
    const double dx = xp[3 * b] - xp[3 * a];
    const double dy = xp[3 * b + 1] - xp[3 * a + 1];
    const double dz = xp[3 * b + 2] - xp[3 * a + 2];
    const double l0 = L0[sp];
    const double c1 = alpha[sp];
    const double inv_len = (1.0 - c1) * inv_l0[sp];
    const double c2 = l0 * inv_len * inv_len * inv_len;
    const double k0 = K[3 * sp], k1 = K[3 * sp + 1], k2 = K[3 * sp + 2];
    const double* ga = gp + 9 * a;
    const double* gb = gp + 9 * b;
    double* gsb = gsp + 9 * b;  // b != a: not the node held in acc
    for (int c = 0; c < 3; ++c) {
      const double g0 = gb[3 * c] - ga[3 * c];
      const double g1 = gb[3 * c + 1] - ga[3 * c + 1];
      const double g2 = gb[3 * c + 2] - ga[3 * c + 2];
      const double dg = c2 * (dx * g0 + dy * g1 + dz * g2);
      const double r0 = k0 * (c1 * g0 + dx * dg);
      const double r1 = k1 * (c1 * g1 + dy * dg);
      const double r2 = k2 * (c1 * g2 + dz * dg);
      acc[3 * c] += r0;
      acc[3 * c + 1] += r1;
      acc[3 * c + 2] += r2;
      gsb[3 * c] -= r0;
      gsb[3 * c + 1] -= r1;
      gsb[3 * c + 2] -= r2;
    }
  }
  if (cur >= 0)
    for (int e = 0; e < 9; ++e) gsp[9 * cur + e] = acc[e];
}

Eigen::Matrix3d SpringS(const MsmModel& m, const Eigen::Matrix3Xd& x, int s, bool project) {
  const Eigen::Vector3d d = x.col(m.spring_b[s]) - x.col(m.spring_a[s]);
  const double len = d.norm(), l0 = m.rest_length[s];
  const double c1 = 1.0 - l0 / len;
  if (project && !(c1 >= 0)) return (1.0 / (len * len)) * d * d.transpose();  // (S2), compressed: n n^T
  return c1 * Eigen::Matrix3d::Identity() + (l0 / (len * len * len)) * d * d.transpose();  // (S1)
}

// ---------------------------------------------------------------- packed layout

namespace {

// The part lists of the two-thread force pass (PackedSprings::Part).
void BuildParts(const MsmModel& m, PackedSprings& p) {
  const int n = m.num_nodes, ns = m.num_springs;
  p.part_begin[0] = 0;
  p.part_begin[1] = n / 2;
  p.part_begin[2] = n;
  auto owner = [&](int i) { return i < p.part_begin[1] ? 0 : 1; };
  for (int part = 0; part < 2; ++part) {
    PackedSprings::Part& l = p.parts[part];
    std::vector<int> springs;
    for (int s = 0; s < ns; ++s)
      if (owner(m.spring_a[s]) == part || owner(m.spring_b[s]) == part) springs.push_back(s);
    l.count = static_cast<int>(springs.size());
    const int c4 = (l.count + 3) / 4 * 4;
    l.a4.assign(c4, 0);
    l.b4.assign(c4, 0);
    l.fa4.assign(c4, 8u * static_cast<uint32_t>(n + part));
    l.fb4.assign(c4, 8u * static_cast<uint32_t>(n + part));
    l.hop.assign(c4, std::numeric_limits<int32_t>::max());
    l.l0.assign(c4, 1.0);
    l.k.assign(3 * static_cast<size_t>(c4), 0.0);
    for (int j = 0; j < c4 && l.count > 0; ++j) {
      const int s = springs[std::min(j, l.count - 1)];  // padding repeats the last spring
      const int a = m.spring_a[s], b = m.spring_b[s];
      l.a4[j] = 8u * static_cast<uint32_t>(a);
      l.b4[j] = 8u * static_cast<uint32_t>(b);
      if (owner(a) == part) l.fa4[j] = l.a4[j];
      if (owner(b) == part) l.fb4[j] = l.b4[j];
      l.l0[j] = m.rest_length[s];
      for (int c = 0; c < 3; ++c) l.k[static_cast<size_t>(c) * c4 + j] = m.spring_k(c, s);
    }
  }
}

}  // namespace

PackedSprings BuildPackedSprings(const MsmModel& m, const std::vector<int32_t>& spring_hop) {
  PackedSprings p;
  const int ns = m.num_springs;
  const int ns4 = (ns + 3) / 4 * 4;
  p.num_springs = ns;
  p.num_springs4 = ns4;
  p.a4.assign(ns4, 0);
  p.b4.assign(ns4, 0);
  p.hop.assign(ns4, std::numeric_limits<int32_t>::max());
  p.l0.assign(ns4, 1.0);
  p.inv_l0.assign(ns4, 1.0);
  p.k.assign(3 * static_cast<size_t>(ns4), 0.0);
  for (int sp = 0; sp < ns4 && ns > 0; ++sp) {
    const int src = std::min(sp, ns - 1);  // padding repeats the last spring (finite |d| > 0)
    p.a4[sp] = 8u * static_cast<uint32_t>(m.spring_a[src]);
    p.b4[sp] = 8u * static_cast<uint32_t>(m.spring_b[src]);
    if (sp < ns) p.hop[sp] = spring_hop[sp];
    p.l0[sp] = m.rest_length[src];
    p.inv_l0[sp] = 1.0 / m.rest_length[src];  // the bits of rest_length.cwiseInverse()
    for (int c = 0; c < 3; ++c) p.k[static_cast<size_t>(c) * ns4 + sp] = m.spring_k(c, src);
  }
  p.uniform_k = ns > 0;
  for (int sp = 1; sp < ns && p.uniform_k; ++sp) p.uniform_k = m.spring_k.col(sp) == m.spring_k.col(0);
  BuildParts(m, p);
  return p;
}

// ---------------------------------------------------------------- fast path (AVX2)

#if defined(SOFTSERVO_SPRING_AVX2)
namespace {

// (x, y, z, *) of springs 0..3 -> lanes x = (x0, x1, x2, x3), y, z
SOFTSERVO_TARGET_AVX2 inline void ToLanes(__m256d r0, __m256d r1, __m256d r2, __m256d r3, __m256d& x,
                                          __m256d& y, __m256d& z) {
  const __m256d t0 = _mm256_unpacklo_pd(r0, r1);  // x0 x1 z0 z1
  const __m256d t1 = _mm256_unpackhi_pd(r0, r1);  // y0 y1 *0 *1
  const __m256d t2 = _mm256_unpacklo_pd(r2, r3);  // x2 x3 z2 z3
  const __m256d t3 = _mm256_unpackhi_pd(r2, r3);  // y2 y3 *2 *3
  x = _mm256_permute2f128_pd(t0, t2, 0x20);
  y = _mm256_permute2f128_pd(t1, t3, 0x20);
  z = _mm256_permute2f128_pd(t0, t2, 0x31);
}

// lanes x, y, z -> r[j] = (x_j, y_j, z_j, 0)
SOFTSERVO_TARGET_AVX2 inline void FromLanes(__m256d x, __m256d y, __m256d z, __m256d* r) {
  const __m256d zero = _mm256_setzero_pd();
  const __m256d t0 = _mm256_unpacklo_pd(x, y);     // x0 y0 x2 y2
  const __m256d t1 = _mm256_unpackhi_pd(x, y);     // x1 y1 x3 y3
  const __m256d t2 = _mm256_unpacklo_pd(z, zero);  // z0 0 z2 0
  const __m256d t3 = _mm256_unpackhi_pd(z, zero);  // z1 0 z3 0
  r[0] = _mm256_permute2f128_pd(t0, t2, 0x20);
  r[1] = _mm256_permute2f128_pd(t1, t3, 0x20);
  r[2] = _mm256_permute2f128_pd(t0, t2, 0x31);
  r[3] = _mm256_permute2f128_pd(t1, t3, 0x31);
}

// One pass over the springs at substep k: f += spring forces (2) of every spring, and
// gamma_s += J (gamma_b - gamma_a) (12) of the springs with hop <= lim. Each lane
// reproduces the scalar expressions of the plain reference above (AddSpringForce,
// AddSpringTangents), listed in spring_kernel.h. Springs go four at a time (one per lane); `valid` masks the lanes of the last,
// partial group. The running sums of node a (f and the three gamma_s columns) stay in
// registers over a run of springs with the same a; gamma_s is scattered column by
// column (each element belongs to one column, so its order of additions is unchanged).
struct SpringPassState {
  uint32_t cur_f = ~0u;  // offset (4 x node) of the node held in acc_f
  uint32_t cur_g = ~0u;  // offset (12 x node) of the node held in acc_g
  __m256d acc_f, acc_g[3];
};

// The lanes of a group of four springs that the tangent reuses from the force part.
struct SpringLanes {
  __m256d dx, dy, dz, alpha, l0;
};

// Tangent (12) of the front lanes of group q, scattered into gamma_s. Kept out of line
// so that the force loop (every spring, every substep) keeps its registers.
template <bool kUniformK>
SOFTSERVO_TARGET_AVX2 __attribute__((noinline)) void TangentGroup(const PackedSprings& p, int q, int front,
                                                                  const SpringLanes& lanes,
                                                                  const double* __restrict G, double* __restrict GS,
                                                                  SpringPassState& st) {
  const int ns4 = p.num_springs4;
  const uint32_t* A = p.a4.data() + q;
  const uint32_t* B = p.b4.data() + q;
  // gamma offsets: 12 doubles per node = 3 x the x offset
  const uint32_t a[4] = {(3 * A[0]) >> 1, (3 * A[1]) >> 1, (3 * A[2]) >> 1, (3 * A[3]) >> 1};
  const uint32_t b[4] = {(3 * B[0]) >> 1, (3 * B[1]) >> 1, (3 * B[2]) >> 1, (3 * B[3]) >> 1};
  const double* K = p.k.data();
  const __m256d kx = kUniformK ? _mm256_broadcast_sd(K) : _mm256_load_pd(K + q);
  const __m256d ky = kUniformK ? _mm256_broadcast_sd(K + ns4) : _mm256_load_pd(K + ns4 + q);
  const __m256d kz = kUniformK ? _mm256_broadcast_sd(K + 2 * ns4) : _mm256_load_pd(K + 2 * ns4 + q);
  const __m256d dx = lanes.dx, dy = lanes.dy, dz = lanes.dz, l0 = lanes.l0;
  const __m256d c1 = lanes.alpha;
  const __m256d inv_len = _mm256_mul_pd(_mm256_sub_pd(_mm256_set1_pd(1.0), c1), _mm256_load_pd(p.inv_l0.data() + q));
  const __m256d c2 = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(l0, inv_len), inv_len), inv_len);
  __m256d r[3][4];  // r[c][j]: column c of J G of spring j, (r0, r1, r2, 0)
#pragma GCC unroll 3
  for (int c = 0; c < 3; ++c) {
    const int o = 4 * c;
    __m256d g0, g1, g2;
    ToLanes(_mm256_sub_pd(_mm256_load_pd(G + b[0] + o), _mm256_load_pd(G + a[0] + o)),
            _mm256_sub_pd(_mm256_load_pd(G + b[1] + o), _mm256_load_pd(G + a[1] + o)),
            _mm256_sub_pd(_mm256_load_pd(G + b[2] + o), _mm256_load_pd(G + a[2] + o)),
            _mm256_sub_pd(_mm256_load_pd(G + b[3] + o), _mm256_load_pd(G + a[3] + o)), g0, g1, g2);
    const __m256d dg = _mm256_mul_pd(
        c2, _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, g0), _mm256_mul_pd(dy, g1)), _mm256_mul_pd(dz, g2)));
    FromLanes(_mm256_mul_pd(kx, _mm256_add_pd(_mm256_mul_pd(c1, g0), _mm256_mul_pd(dx, dg))),
              _mm256_mul_pd(ky, _mm256_add_pd(_mm256_mul_pd(c1, g1), _mm256_mul_pd(dy, dg))),
              _mm256_mul_pd(kz, _mm256_add_pd(_mm256_mul_pd(c1, g2), _mm256_mul_pd(dz, dg))), r[c]);
  }
  for (int j = 0; j < 4; ++j) {
    if (!(front >> j & 1)) continue;
    if (a[j] != st.cur_g) {
      if (st.cur_g != ~0u) {
        double* ga = GS + st.cur_g;
        _mm256_store_pd(ga, st.acc_g[0]);
        _mm256_store_pd(ga + 4, st.acc_g[1]);
        _mm256_store_pd(ga + 8, st.acc_g[2]);
      }
      st.cur_g = a[j];
      const double* ga = GS + a[j];
      st.acc_g[0] = _mm256_load_pd(ga);
      st.acc_g[1] = _mm256_load_pd(ga + 4);
      st.acc_g[2] = _mm256_load_pd(ga + 8);
    }
    st.acc_g[0] = _mm256_add_pd(st.acc_g[0], r[0][j]);
    st.acc_g[1] = _mm256_add_pd(st.acc_g[1], r[1][j]);
    st.acc_g[2] = _mm256_add_pd(st.acc_g[2], r[2][j]);
    double* gb = GS + b[j];  // b != a: not the node held in acc_g
    _mm256_store_pd(gb, _mm256_sub_pd(_mm256_load_pd(gb), r[0][j]));
    _mm256_store_pd(gb + 4, _mm256_sub_pd(_mm256_load_pd(gb + 4), r[1][j]));
    _mm256_store_pd(gb + 8, _mm256_sub_pd(_mm256_load_pd(gb + 8), r[2][j]));
  }
}

// The springs a pass goes over, padded to a multiple of 4: the offsets in xf of the ends'
// positions (A, B) and forces (FA, FB: the same as A, B except in a part list of the
// two-part advance), rest lengths, K (SoA, kx | ky | kz with stride k_stride) and hops.
struct SpringStream {
  const uint32_t *A, *B, *FA, *FB;
  const double *L0, *K;
  int k_stride;
  const int32_t* hop;
};

SpringStream AllSprings(const PackedSprings& p) {
  return {p.a4.data(), p.b4.data(), p.a4.data(), p.b4.data(), p.l0.data(), p.k.data(), p.num_springs4,
          p.hop.data()};
}

SpringStream PartSprings(const PackedSprings& p, int part) {
  const PackedSprings::Part& l = p.parts[part];
  return {l.a4.data(), l.b4.data(), l.fa4.data(), l.fb4.data(), l.l0.data(),
          p.uniform_k ? p.k.data() : l.k.data(), p.uniform_k ? p.num_springs4 : (l.count + 3) / 4 * 4, l.hop.data()};
}

// kTangent = false: the force part only (lim < 0: no spring is in the front), for a
// stream that is not the full one (TangentGroup indexes the full arrays).
template <bool kUniformK, bool kTail, bool kTangent = true>
SOFTSERVO_TARGET_AVX2 inline bool SpringGroup(const PackedSprings& p, const SpringStream& ss, int q, int valid,
                                              __m128i lim1, const double* __restrict X, double* __restrict F,
                                              const double* __restrict G, double* __restrict GS,
                                              SpringPassState& st) {
  const int ns4 = ss.k_stride;
  const uint32_t* A = ss.A + q;
  const uint32_t* B = ss.B + q;
  const uint32_t* FA = ss.FA + q;
  const uint32_t* FB = ss.FB + q;
  const __m256d zero = _mm256_setzero_pd();
  SpringLanes lanes;
  ToLanes(_mm256_sub_pd(_mm256_load_pd(X + B[0]), _mm256_load_pd(X + A[0])),
          _mm256_sub_pd(_mm256_load_pd(X + B[1]), _mm256_load_pd(X + A[1])),
          _mm256_sub_pd(_mm256_load_pd(X + B[2]), _mm256_load_pd(X + A[2])),
          _mm256_sub_pd(_mm256_load_pd(X + B[3]), _mm256_load_pd(X + A[3])), lanes.dx, lanes.dy, lanes.dz);
  const __m256d dx = lanes.dx, dy = lanes.dy, dz = lanes.dz;
  const __m256d len2 =
      _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz));
  const __m256d len = _mm256_sqrt_pd(len2);
  lanes.l0 = _mm256_load_pd(ss.L0 + q);
  lanes.alpha = _mm256_div_pd(_mm256_sub_pd(len, lanes.l0), len);
  const __m256d alpha = lanes.alpha;
  const int positive = _mm256_movemask_pd(_mm256_cmp_pd(len, zero, _CMP_GT_OQ));
  if (kTail ? (positive & valid) != valid : positive != 0xF) return false;
  const double* K = ss.K;
  const __m256d kx = kUniformK ? _mm256_broadcast_sd(K) : _mm256_load_pd(K + q);
  const __m256d ky = kUniformK ? _mm256_broadcast_sd(K + ns4) : _mm256_load_pd(K + ns4 + q);
  const __m256d kz = kUniformK ? _mm256_broadcast_sd(K + 2 * ns4) : _mm256_load_pd(K + 2 * ns4 + q);
  __m256d fs[4];
  FromLanes(_mm256_mul_pd(_mm256_mul_pd(kx, alpha), dx), _mm256_mul_pd(_mm256_mul_pd(ky, alpha), dy),
            _mm256_mul_pd(_mm256_mul_pd(kz, alpha), dz), fs);
  for (int j = 0; j < 4; ++j) {
    if (kTail && !(valid >> j & 1)) break;
    const uint32_t a = FA[j], b = FB[j];
    if (a != st.cur_f) {
      if (st.cur_f != ~0u) _mm256_store_pd(F + st.cur_f, st.acc_f);
      st.cur_f = a;
      st.acc_f = _mm256_load_pd(F + a);
    }
    st.acc_f = _mm256_add_pd(st.acc_f, fs[j]);
    double* fb = F + b;  // b != a: not the node held in acc_f (in a part list, at most one
                         // end is the scratch slot)
    _mm256_store_pd(fb, _mm256_sub_pd(_mm256_load_pd(fb), fs[j]));
  }
  if constexpr (kTangent) {
    const int front =
        _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(lim1, _mm_loadu_si128(reinterpret_cast<const __m128i*>(ss.hop + q))))) &
        valid;
    if (front) TangentGroup<kUniformK>(p, q, front, lanes, G, GS, st);
  }
  return true;
}

// Returns false (state partly updated, to be discarded) on a spring with !(len > 0).
template <bool kUniformK, bool kTangent = true>
SOFTSERVO_TARGET_AVX2 bool SpringPassT(const PackedSprings& p, const SpringStream& ss, int num_springs,
                                       int32_t lim, const double* __restrict X, double* __restrict F,
                                       const double* __restrict G, double* __restrict GS) {
  const __m128i lim1 = _mm_set1_epi32(lim + 1);  // hop <= lim  <=>  lim + 1 > hop
  SpringPassState st;
  st.acc_f = st.acc_g[0] = st.acc_g[1] = st.acc_g[2] = _mm256_setzero_pd();
  const int full = num_springs / 4 * 4;
  for (int q = 0; q < full; q += 4)
    if (!SpringGroup<kUniformK, false, kTangent>(p, ss, q, 0xF, lim1, X, F, G, GS, st)) return false;
  if (full < num_springs &&
      !SpringGroup<kUniformK, true, kTangent>(p, ss, full, (1 << (num_springs - full)) - 1, lim1, X, F, G, GS, st))
    return false;
  if (st.cur_f != ~0u) _mm256_store_pd(F + st.cur_f, st.acc_f);
  if (st.cur_g != ~0u)
    for (int c = 0; c < 3; ++c) _mm256_store_pd(GS + st.cur_g + 4 * c, st.acc_g[c]);
  return true;
}

}  // namespace

SOFTSERVO_TARGET_AVX2 bool SpringPassAvx2(const PackedSprings& p, int32_t lim, const double* __restrict X,
                                          double* __restrict F, const double* __restrict G, double* __restrict GS) {
  const SpringStream ss = AllSprings(p);
  return p.uniform_k ? SpringPassT<true>(p, ss, p.num_springs, lim, X, F, G, GS)
                     : SpringPassT<false>(p, ss, p.num_springs, lim, X, F, G, GS);
}

SOFTSERVO_TARGET_AVX2 bool SpringPassPartAvx2(const PackedSprings& p, int part, double* X) {
  const SpringStream ss = PartSprings(p, part);
  const int count = p.parts[part].count;
  return p.uniform_k ? SpringPassT<true, false>(p, ss, count, -1, X, X + 4, nullptr, nullptr)
                     : SpringPassT<false, false>(p, ss, count, -1, X, X + 4, nullptr, nullptr);
}
#else
bool SpringPassAvx2(const PackedSprings&, int32_t, const double*, double*, const double*, double*) { return false; }
bool SpringPassPartAvx2(const PackedSprings&, int, double*) { return false; }
#endif

}  // namespace detail

Eigen::Vector3d SpringForceOnNode(const MsmModel& m, const Eigen::Matrix3Xd& x, int node,
                                  const std::vector<int32_t>& springs) {
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  for (int s : springs) {
    const int other = m.spring_a[s] == node ? m.spring_b[s] : m.spring_a[s];
    const Eigen::Vector3d d = x.col(other) - x.col(node);
    const double len = d.norm();
    f += m.spring_k.col(s).cwiseProduct(d * ((len - m.rest_length[s]) / len));
  }
  return f;
}

}  // namespace softservo

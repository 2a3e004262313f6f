// The packed AVX2 path of PropagateFrame (and of AdvanceFrame's PropagationScratch
// overload): the same arithmetic as the two-pass path (ComputeForces + IntegrateStep for
// ^ind x, FrontTangent + the tangent integration for gamma, see propagation.h and
// propagation.cc), reorganised. Bit-identical to the two-pass path on x, v and gamma
// (tests/core/msm_fast_test.cc PackedPropagation.*, PackedAdvance.*).
//
// Measured (bench/bench_msm, 7103-node half ball, 20 substeps, one frame, callgrind):
// PropagateFrame 116.5 M -> 74.0 M instructions, simulated 2 MB-L2 misses 1.56 M ->
// 0.97 M; AdvanceFrame 70.0 M -> 34.4 M instructions.
//
// Why it is faster:
//  - one pass over the springs per substep computes the spring force (2) and, for the
//    springs in the gamma front, the tangent J (gamma_b - gamma_a) of (12) together:
//    d = x_b - x_a, |d| and alpha = (|d| - l0)/|d| are formed once and the tangent
//    takes c1 = alpha and 1/|d| = (1 - alpha)/l0 from registers instead of memory;
//  - one pass over the nodes per substep does what four passes did: the table tangent
//    (at x^k), the tangent integration, the position integration with the fault
//    checks, and the external forces (weight, damping, f_c, table) of the next
//    substep at x^{k+1}, v^{k+1};
//  - node vectors are padded to (x, y, z, 0) and gamma to three padded columns, so a
//    gather or scatter is one aligned 32-byte load/store, and four springs are
//    transposed into lanes with 7-8 shuffles instead of scalar gathers;
//  - a uniform K (every spring the same, the paper's coarse model) is broadcast,
//    which removes 24 bytes per spring from the stream.
//
// Why it is bit-identical: no FMA can be formed (target "avx2" only, -ffp-contract=off;
// vsqrtpd / vdivpd are correctly rounded), every lane computes exactly the expression
// of the scalar code in the same order (written next to each line below), and every
// accumulated element (f_i, gamma_s,i) receives its spring terms in spring index
// order, as in the plain loop "f_a += f_s; f_b -= f_s for s = 0 .. num_springs-1":
// node a's running sum is held in a register over a run of springs with the same a
// and written back before any other spring could touch it (b != a within a spring).
// Padding lanes are 0 and stay 0 (0 - d*0 = 0, 0 + 0 = 0), so a full-width update of
// a node never changes another node's value. The per-node updates are independent of
// one another, so doing them in one pass instead of four changes no bits. The signed
// zeros are preserved too because the front limit is the same: the tangent is
// computed and scattered only for springs with hop <= k at substep k (four springs at
// a time, the lanes outside the front masked out of the scatter), and nodes with hop
// <= k + 1 are integrated, as in the two-pass path.
//
// Faults are not handled here: on a zero-length spring or a non-finite / diverging
// node the frame is abandoned (scratch.ind / gamma untouched) and PropagateFrame
// reruns it with the two-pass path, which records the fault exactly as before.
#include "core/model/propagation_packed.h"
#include "core/util/two_threads.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <atomic>
#include <limits>
#include <thread>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define SOFTSERVO_PACKED_AVX2 1
#define SOFTSERVO_TARGET_AVX2 __attribute__((target("avx2")))
#endif

namespace softservo::detail {

void BuildPackedPropagationData(const MsmModel& model, PropagationScratch& s) {
  PackedPropagationData& p = s.packed;
  const int ns = model.num_springs, n = model.num_nodes;
  const int ns4 = (ns + 3) / 4 * 4;
  p.num_springs4 = ns4;
  p.parts_built = false;  // the two-part lists are rebuilt from this model on first use
  p.a4.assign(ns4, 0);
  p.b4.assign(ns4, 0);
  p.spring_hop.assign(ns4, std::numeric_limits<int32_t>::max());
  p.l0.assign(ns4, 1.0);
  p.inv_l0.assign(ns4, 1.0);
  p.k.assign(3 * static_cast<size_t>(ns4), 0.0);
  for (int sp = 0; sp < ns4; ++sp) {
    const int src = std::min(sp, ns - 1);  // padding repeats the last spring (finite |d| > 0)
    p.a4[sp] = 8u * static_cast<uint32_t>(model.spring_a[src]);
    p.b4[sp] = 8u * static_cast<uint32_t>(model.spring_b[src]);
    if (sp < ns) p.spring_hop[sp] = s.spring_hop[sp];
    p.l0[sp] = model.rest_length[src];
    p.inv_l0[sp] = s.spring_inv_rest_length[src];
    for (int c = 0; c < 3; ++c) p.k[static_cast<size_t>(c) * ns4 + sp] = model.spring_k(c, src);
  }
  p.uniform_k = ns > 0;
  for (int sp = 1; sp < ns && p.uniform_k; ++sp)
    p.uniform_k = model.spring_k.col(sp) == model.spring_k.col(0);
  p.uniform_weight = n > 0;
  for (int i = 1; i < n && p.uniform_weight; ++i)
    p.uniform_weight = std::memcmp(model.weight.col(i).data(), model.weight.col(0).data(), 3 * sizeof(double)) == 0;
  const size_t n4 = 4 * static_cast<size_t>(n), n12 = 12 * static_cast<size_t>(n);
  p.xf.assign(2 * n4 + 16, 0.0);  // + the scratch slots (nodes n, n + 1) of the two-part advance
  for (auto* a : {&p.v, &p.weight, &p.rest, &p.fc}) a->assign(n4, 0.0);
  for (auto* a : {&p.g, &p.gv, &p.gs}) a->assign(n12, 0.0);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      p.weight[4 * i + c] = model.weight(c, i);
      p.rest[4 * i + c] = model.rest_position(c, i);
    }
}

#if defined(SOFTSERVO_PACKED_AVX2)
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
// gamma_s += J (gamma_b - gamma_a) (12) of the springs with hop <= lim. The scalar
// expressions each lane reproduces (two-pass path: SpringForces in msm.cc and
// FrontTangentRange / FrontTangentAvx2 in propagation.cc):
//   d = x_b - x_a;  len = sqrt((dx*dx + dy*dy) + dz*dz);  alpha = (len - l0) / len
//   f_s = ((k0*alpha)*dx, (k1*alpha)*dy, (k2*alpha)*dz);  f_a += f_s;  f_b -= f_s
//   c1 = alpha;  inv_len = (1 - c1) * (1/l0);  c2 = ((l0*inv_len)*inv_len)*inv_len
//   per column c of G = gamma_b - gamma_a:  dg = c2 * ((dx*g0 + dy*g1) + dz*g2)
//     r_r = k_r * (c1*g_r + d_r*dg);  gamma_s,a += r;  gamma_s,b -= r
// Springs go four at a time (one per lane); `valid` masks the lanes of the last,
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
SOFTSERVO_TARGET_AVX2 __attribute__((noinline)) void TangentGroup(const PackedPropagationData& p, int q, int front,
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

SpringStream AllSprings(const PackedPropagationData& p) {
  return {p.a4.data(), p.b4.data(), p.a4.data(), p.b4.data(), p.l0.data(), p.k.data(), p.num_springs4,
          p.spring_hop.data()};
}

SpringStream PartSprings(const PackedPropagationData& p, int part) {
  const PackedPropagationData::SpringList& l = p.parts[part];
  return {l.a4.data(), l.b4.data(), l.fa4.data(), l.fb4.data(), l.l0.data(),
          p.uniform_k ? p.k.data() : l.k.data(), p.uniform_k ? p.num_springs4 : (l.count + 3) / 4 * 4, l.hop.data()};
}

// kTangent = false: the force part only (lim < 0: no spring is in the front), for a
// stream that is not the full one (TangentGroup indexes the full arrays).
template <bool kUniformK, bool kTail, bool kTangent = true>
SOFTSERVO_TARGET_AVX2 inline bool SpringGroup(const PackedPropagationData& p, const SpringStream& ss, int q, int valid,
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
SOFTSERVO_TARGET_AVX2 bool SpringPassT(const PackedPropagationData& p, const SpringStream& ss, int num_springs,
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

SOFTSERVO_TARGET_AVX2 bool SpringPass(const PackedPropagationData& p, int num_springs, int32_t lim,
                                      const double* __restrict X, double* __restrict F,
                                      const double* __restrict G, double* __restrict GS) {
  const SpringStream ss = AllSprings(p);
  return p.uniform_k ? SpringPassT<true>(p, ss, num_springs, lim, X, F, G, GS)
                     : SpringPassT<false>(p, ss, num_springs, lim, X, F, G, GS);
}

// The force pass of part `part` of the two-part advance (no tangent).
SOFTSERVO_TARGET_AVX2 bool SpringPassPart(const PackedPropagationData& p, int part, double* X) {
  const SpringStream ss = PartSprings(p, part);
  const int count = p.parts[part].count;
  return p.uniform_k ? SpringPassT<true, false>(p, ss, count, -1, X, X + 4, nullptr, nullptr)
                     : SpringPassT<false, false>(p, ss, count, -1, X, X + 4, nullptr, nullptr);
}

// Constants of the node pass, hoisted out of the model.
struct NodeConstants {
  bool table;
  double table_z, table_stiffness;  // [m], [N/m]
  double dt, r2;                     // [s], divergence radius^2 [m^2]
  explicit NodeConstants(const MsmModel& m)
      : table(m.table),
        table_z(m.table_z),
        table_stiffness(m.table_stiffness),
        dt(m.dt),
        r2(m.divergence_radius * m.divergence_radius) {}
};

// External forces at (x, v) into f, per element as ExternalForces in msm.cc:
//   f = w - D v;  f = f + f_c;  pen = table_z - x_z;  if (pen > 0) f_z += k_table pen
// (uniform weight: W points to node 0's, read for every node.)
template <bool kFc>
SOFTSERVO_TARGET_AVX2 inline void NodeExternalForce(const NodeConstants& nc, int i, const double* __restrict x,
                                                    const __m256d v, const __m256d vd, const double* __restrict W,
                                                    int w_stride, const double* __restrict FC, double* __restrict f) {
  const __m256d w = _mm256_load_pd(W + w_stride * i);
  __m256d fi = _mm256_sub_pd(w, _mm256_mul_pd(vd, v));
  if (kFc) fi = _mm256_add_pd(fi, _mm256_load_pd(FC + 4 * i));
  _mm256_store_pd(f, fi);
  if (nc.table) {
    const double pen = nc.table_z - x[2];
    if (pen > 0) f[2] += nc.table_stiffness * pen;
  }
}

// One pass over the nodes closing substep k (two-pass path: the table tangent and the
// tangent integration in PropagateFrame, IntegrateStep in msm.cc), per node i:
//   if hop_i <= node_lim:  gamma_s,z -= k_table gamma_z  if pressing at x^k,
//                          Gv += ((dt (gamma_s - D Gv)) / m);  gamma += dt Gv  (free i),
//                          gamma_s = 0 (ready for the next substep)
//   if free:               v += (dt f) / m;  x += dt v;  fault checks
//   f = external forces at x^{k+1}, v^{k+1} (the next substep's start)
// ("/ m" is "* inv_mass" everywhere.) Fault checks: IntegrateStep faults when v is not
// finite, dist2 = |x - rest|^2 is not finite or dist2 > r^2. With x^k finite (it was
// checked, or dist2 at the start would not be), a non-finite v makes x^{k+1} and dist2
// non-finite, so "dist2 < inf and dist2 <= r^2" (false for NaN) is the same test.
// Returns false on a fault.
template <bool kFc, bool kTangent>
SOFTSERVO_TARGET_AVX2 bool NodePassT(const MsmModel& m, const int32_t* __restrict hop, int32_t node_lim,
                                     PackedPropagationData& p, const double* __restrict FC, int begin, int end) {
  const NodeConstants nc(m);
  double* __restrict X = p.xf.data();
  double* __restrict V = p.v.data();
  double* __restrict F = p.xf.data() + 4;
  double* __restrict G = p.g.data();
  double* __restrict GV = p.gv.data();
  double* __restrict GS = p.gs.data();
  const double* __restrict W = p.weight.data();
  const int w_stride = p.uniform_weight ? 0 : 4;
  const double* __restrict R = p.rest.data();
  const double* __restrict inv_mass = m.inv_mass.data();
  const double* __restrict damping = m.damping.data();
  const __m256d vdt = _mm256_set1_pd(nc.dt), zero = _mm256_setzero_pd();
  const double inf = std::numeric_limits<double>::infinity();
  bool ok = true;
  for (int i = begin; i < end; ++i) {
    double* x = X + 8 * i;
    const double im = inv_mass[i];
    const __m256d vd = _mm256_set1_pd(damping[i]), vim = _mm256_set1_pd(im);
    if (kTangent && hop[i] <= node_lim) {
      double* gs = GS + 12 * i;
      double* g = G + 12 * i;
      double* gv = GV + 12 * i;
      if (nc.table && !(nc.table_z - x[2] <= 0))
        for (int c = 0; c < 3; ++c) gs[4 * c + 2] -= nc.table_stiffness * g[4 * c + 2];
      if (im != 0.0)
        for (int c = 0; c < 12; c += 4) {
          const __m256d v0 = _mm256_load_pd(gv + c);
          const __m256d v1 = _mm256_add_pd(
              v0, _mm256_mul_pd(_mm256_mul_pd(vdt, _mm256_sub_pd(_mm256_load_pd(gs + c), _mm256_mul_pd(vd, v0))), vim));
          _mm256_store_pd(gv + c, v1);
          _mm256_store_pd(g + c, _mm256_add_pd(_mm256_load_pd(g + c), _mm256_mul_pd(vdt, v1)));
        }
      _mm256_store_pd(gs, zero);
      _mm256_store_pd(gs + 4, zero);
      _mm256_store_pd(gs + 8, zero);
    }
    __m256d v = _mm256_load_pd(V + 4 * i);
    if (im != 0.0) {
      v = _mm256_add_pd(v, _mm256_mul_pd(_mm256_mul_pd(vdt, _mm256_load_pd(F + 8 * i)), vim));
      const __m256d xn = _mm256_add_pd(_mm256_load_pd(x), _mm256_mul_pd(vdt, v));
      _mm256_store_pd(V + 4 * i, v);
      _mm256_store_pd(x, xn);
      // dist2 = ((0 + d0 d0) + d1 d1) + d2 d2, and 0 + d0 d0 = d0 d0 exactly
      const __m256d dd = _mm256_sub_pd(xn, _mm256_load_pd(R + 4 * i));
      const __m256d sq = _mm256_mul_pd(dd, dd);
      const __m128d lo = _mm256_castpd256_pd128(sq);
      const __m128d s01 = _mm_add_sd(lo, _mm_unpackhi_pd(lo, lo));
      const double dist2 = _mm_cvtsd_f64(_mm_add_sd(s01, _mm256_extractf128_pd(sq, 1)));
      ok = ok && dist2 < inf && dist2 <= nc.r2;
    }
    NodeExternalForce<kFc>(nc, i, x, v, vd, W, w_stride, FC, F + 8 * i);
  }
  return ok;
}

SOFTSERVO_TARGET_AVX2 bool NodePass(const MsmModel& m, const int32_t* hop, int32_t node_lim,
                                    PackedPropagationData& p, const double* FC, bool tangent, int begin = 0,
                                    int end = -1) {
  if (end < 0) end = m.num_nodes;
  if (tangent)
    return FC ? NodePassT<true, true>(m, hop, node_lim, p, FC, begin, end)
              : NodePassT<false, true>(m, hop, node_lim, p, FC, begin, end);
  return FC ? NodePassT<true, false>(m, hop, node_lim, p, FC, begin, end)
            : NodePassT<false, false>(m, hop, node_lim, p, FC, begin, end);
}

SOFTSERVO_TARGET_AVX2 void SetManipulatedGamma(double* G, int m, double scale) {
  double* g = G + 12 * m;
  for (int e = 0; e < 12; ++e) g[e] = 0.0;
  g[0] = g[5] = g[10] = scale;
}

SOFTSERVO_TARGET_AVX2 bool Run(const MsmModel& model, const MsmState& start, const FrameSpec& frame, int m,
                               PropagationScratch& s) {
  PackedPropagationData& p = s.packed;
  const int n = model.num_nodes;
  if (static_cast<int>(p.xf.size()) != 8 * (n + 2) || static_cast<int>(p.a4.size()) != p.num_springs4) return false;
  // start state into the padded layout
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      p.xf[8 * i + c] = start.x(c, i);
      p.v[4 * i + c] = start.v(c, i);
    }
  const double* FC = nullptr;
  if (frame.constraint_force) {
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) p.fc[4 * i + c] = (*frame.constraint_force)(c, i);
    FC = p.fc.data();
  }
  const bool reset = frame.reset_gamma || !s.accumulated_valid;
  if (reset) {
    std::fill(p.g.begin(), p.g.end(), 0.0);
    std::fill(p.gv.begin(), p.gv.end(), 0.0);
  } else {
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c)
        for (int r = 0; r < 3; ++r) {
          p.g[12 * i + 4 * c + r] = s.gamma(3 * c + r, i);
          p.gv[12 * i + 4 * c + r] = s.gamma_v(3 * c + r, i);
        }
  }
  if (!p.gs_zero) std::fill(p.gs.begin(), p.gs.end(), 0.0);
  p.gs_zero = false;  // until this frame completes (the node pass zeroes what the springs scattered to)
  auto scale = [&](int k) {
    if (!frame.reset_gamma) return 1.0;
    return frame.profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / frame.substeps;
  };
  SetManipulatedGamma(p.g.data(), m, scale(0));
  // external forces of substep 0
  const NodeConstants nc(model);
  const double* W = p.weight.data();
  const int w_stride = p.uniform_weight ? 0 : 4;
  for (int i = 0; i < n; ++i) {
    const __m256d v = _mm256_load_pd(p.v.data() + 4 * i), vd = _mm256_set1_pd(model.damping[i]);
    if (FC)
      NodeExternalForce<true>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
    else
      NodeExternalForce<false>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
  }
  // accumulated: gamma is nonzero everywhere, the front does not limit anything
  const int32_t front = frame.reset_gamma ? 0 : std::numeric_limits<int32_t>::max() / 4;
  double t = start.t;
  int64_t step = start.step;
  for (int k = 0; k < frame.substeps; ++k) {
    if (!SpringPass(p, model.num_springs, front + k, p.xf.data(), p.xf.data() + 4, p.g.data(), p.gs.data())) return false;
    for (int c = 0; c < 3; ++c) p.v[4 * m + c] = 0.0;  // the manipulated node is held still (its v after the step)
    if (!NodePass(model, s.hop.data(), front + k + 1, p, FC, true)) return false;
    t += model.dt;
    ++step;
    SetManipulatedGamma(p.g.data(), m, scale(k + 1));
  }
  // back to the public layout
  s.ind.x.resize(3, n);
  s.ind.v.resize(3, n);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      s.ind.x(c, i) = p.xf[8 * i + c];
      s.ind.v(c, i) = p.v[4 * i + c];
    }
  s.ind.t = t;
  s.ind.step = step;
  s.ind.fault = Fault{};
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) {
        s.gamma(3 * c + r, i) = p.g[12 * i + 4 * c + r];
        s.gamma_v(3 * c + r, i) = p.gv[12 * i + 4 * c + r];
      }
  s.accumulated_valid = !frame.reset_gamma;
  p.gs_zero = true;
  return true;
}

// The two parts of the two-thread advance (PackedPropagationData::parts): nodes split in
// half by index (the meshes are renumbered for locality, so few springs cross the cut).
void BuildAdvanceParts(const MsmModel& m, PackedPropagationData& p) {
  const int n = m.num_nodes, ns = m.num_springs;
  p.part_begin[0] = 0;
  p.part_begin[1] = n / 2;
  p.part_begin[2] = n;
  auto owner = [&](int i) { return i < p.part_begin[1] ? 0 : 1; };
  for (int part = 0; part < 2; ++part) {
    PackedPropagationData::SpringList& l = p.parts[part];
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
  p.parts_built = true;
}

// AdvanceFrame on the packed layout: the substeps of StepMsm (the spring pass with no
// tangent, the node pass without gamma), the manipulated nodes moved after each one as
// IntegrateStep does: v_m = (next - x_m) / dt, x_m = next.
SOFTSERVO_TARGET_AVX2 bool RunAdvance(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                                      const FrameSpec& frame, PropagationScratch& s) {
  PackedPropagationData& p = s.packed;
  const int n = model.num_nodes;
  if (static_cast<int>(p.xf.size()) != 8 * (n + 2) || static_cast<int>(p.a4.size()) != p.num_springs4) return false;
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      p.xf[8 * i + c] = state.x(c, i);
      p.v[4 * i + c] = state.v(c, i);
    }
  const double* FC = nullptr;
  if (frame.constraint_force) {
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) p.fc[4 * i + c] = (*frame.constraint_force)(c, i);
    FC = p.fc.data();
  }
  // the manipulated positions, computed as AdvanceFrame computes them
  const int num_m = static_cast<int>(model.manipulated.size());
  Eigen::Matrix3Xd start(3, num_m), next(3, num_m);
  for (int k = 0; k < num_m; ++k) start.col(k) = state.x.col(model.manipulated[k]);
  auto place = [&]() {  // SetManipulatedPositions
    for (int k = 0; k < num_m; ++k)
      for (int c = 0; c < 3; ++c) p.xf[8 * model.manipulated[k] + c] = next(c, k);
  };
  if (frame.profile == ManipulationProfile::kStep) {
    next = start + delta;
    place();
  }
  const NodeConstants nc(model);
  const double* W = p.weight.data();
  const int w_stride = p.uniform_weight ? 0 : 4;
  for (int i = 0; i < n; ++i) {
    const __m256d v = _mm256_load_pd(p.v.data() + 4 * i), vd = _mm256_set1_pd(model.damping[i]);
    if (FC)
      NodeExternalForce<true>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
    else
      NodeExternalForce<false>(nc, i, p.xf.data() + 8 * i, v, vd, W, w_stride, FC, p.xf.data() + 8 * i + 4);
  }
  const double dt = model.dt;
  double t = state.t;
  int64_t step = state.step;
  // the manipulated nodes in [begin, end) moved after a substep's node pass
  auto move_manipulated = [&](const Eigen::Matrix3Xd& to, int begin, int end) {
    for (int km = 0; km < num_m; ++km) {
      const int i = model.manipulated[km];
      if (i < begin || i >= end) continue;
      for (int c = 0; c < 3; ++c) {
        p.v[4 * i + c] = (to(c, km) - p.xf[8 * i + c]) / dt;
        p.xf[8 * i + c] = to(c, km);
      }
    }
  };
  if (frame.threads >= 2 && n >= 2) {
    // two parts, one thread each: part P's spring pass writes the forces of P's nodes
    // only (reading the positions of both), then P's node pass moves P's nodes; the
    // barriers keep a pass from reading what the other part is still writing
    if (!p.parts_built) BuildAdvanceParts(model, p);
    // A fault flag per pass: a flag is read after the barrier that closes its pass, and
    // the other thread cannot set it again before passing the next barrier, so both
    // threads read the same value and stop at the same barrier.
    SpinBarrier barrier;
    std::atomic<bool> spring_fault{false}, node_fault{false};
    auto work = [&](int part) {
      Eigen::Matrix3Xd to = next;
      const int begin = p.part_begin[part], end = p.part_begin[part + 1];
      for (int k = 0; k < frame.substeps; ++k) {
        if (frame.profile == ManipulationProfile::kRamp) to = start + delta * (static_cast<double>(k + 1) / frame.substeps);
        if (!SpringPassPart(p, part, p.xf.data())) spring_fault.store(true, std::memory_order_relaxed);
        barrier.Wait();
        if (spring_fault.load(std::memory_order_relaxed)) return;
        if (!NodePass(model, s.hop.data(), -1, p, FC, false, begin, end)) node_fault.store(true, std::memory_order_relaxed);
        move_manipulated(to, begin, end);
        barrier.Wait();
        if (node_fault.load(std::memory_order_relaxed)) return;
      }
    };
    std::thread second(work, 1);
    work(0);
    second.join();
    if (spring_fault.load() || node_fault.load()) return false;
  } else {
    for (int k = 0; k < frame.substeps; ++k) {
      if (frame.profile == ManipulationProfile::kRamp) next = start + delta * (static_cast<double>(k + 1) / frame.substeps);
      if (!SpringPass(p, model.num_springs, -1, p.xf.data(), p.xf.data() + 4, p.g.data(), p.gs.data())) return false;
      if (!NodePass(model, s.hop.data(), -1, p, FC, false)) return false;
      move_manipulated(next, 0, n);
    }
  }
  for (int k = 0; k < frame.substeps; ++k) {  // substep by substep, as StepMsm advances them
    t += dt;
    ++step;
  }
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      state.x(c, i) = p.xf[8 * i + c];
      state.v(c, i) = p.v[4 * i + c];
    }
  state.t = t;
  state.step = step;
  return true;
}

}  // namespace
#endif

bool CpuHasAvx2() {
#if defined(SOFTSERVO_PACKED_AVX2)
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
#else
  return false;
#endif
}

bool AdvanceFramePacked(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                        const FrameSpec& frame, PropagationScratch& scratch) {
#if defined(SOFTSERVO_PACKED_AVX2)
  if (!CpuHasAvx2() || state.fault || state.x.cols() != model.num_nodes) return false;
  return RunAdvance(model, state, delta, frame, scratch);
#else
  (void)model, (void)state, (void)delta, (void)frame, (void)scratch;
  return false;
#endif
}

bool PropagateFramePacked(const MsmModel& model, const MsmState& start, const FrameSpec& frame,
                          int manipulated, PropagationScratch& scratch) {
#if defined(SOFTSERVO_PACKED_AVX2)
  if (!CpuHasAvx2() || start.fault) return false;
  return Run(model, start, frame, manipulated, scratch);
#else
  (void)model, (void)start, (void)frame, (void)manipulated, (void)scratch;
  return false;
#endif
}

}  // namespace softservo::detail

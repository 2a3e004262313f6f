#include "core/model/propagation.h"

#include "core/model/propagation_packed.h"

#include <Eigen/Sparse>
#include <Eigen/SparseLU>
#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <stdexcept>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>  // AVX2 kernel only, compiled with target("avx2") and dispatched at run time
#endif

namespace softservo {
namespace {

int SingleManipulated(const MsmModel& m) {
  if (m.manipulated.size() != 1)
    throw std::invalid_argument("propagation: expected exactly 1 manipulated node, model has " +
                                std::to_string(m.manipulated.size()));
  return m.manipulated[0];
}

// r = J (g_b - g_a) for one spring, J = K [(1 - l0/l) I + l0 d d^T / l^3]   (12)
// added to gs_a, subtracted from gs_b (J_ba = J_ab).
inline void AccumulateSpringTangent(const double* k, double l0, double dx, double dy, double dz,
                                    double len, const double* ga, const double* gb, double* gsa,
                                    double* gsb) {
  const double inv_len = 1.0 / len;
  const double c1 = 1.0 - l0 * inv_len;
  const double c2 = l0 * inv_len * inv_len * inv_len;
  for (int c = 0; c < 3; ++c) {
    const double g0 = gb[3 * c] - ga[3 * c];
    const double g1 = gb[3 * c + 1] - ga[3 * c + 1];
    const double g2 = gb[3 * c + 2] - ga[3 * c + 2];
    const double dg = c2 * (dx * g0 + dy * g1 + dz * g2);
    const double r0 = k[0] * (c1 * g0 + dx * dg);
    const double r1 = k[1] * (c1 * g1 + dy * dg);
    const double r2 = k[2] * (c1 * g2 + dz * dg);
    gsa[3 * c] += r0;
    gsa[3 * c + 1] += r1;
    gsa[3 * c + 2] += r2;
    gsb[3 * c] -= r0;
    gsb[3 * c + 1] -= r1;
    gsb[3 * c + 2] -= r2;
  }
}

double ProfileScale(ManipulationProfile profile, int k, int substeps) {
  return profile == ManipulationProfile::kStep ? 1.0 : static_cast<double>(k) / substeps;
}

void SetManipulatedGamma(GammaField& gamma, int m, double scale) {
  gamma.col(m).setZero();
  gamma(0, m) = gamma(4, m) = gamma(8, m) = scale;
}

// Tangent of the integration: Gv += dt/m (gs - D Gv); gamma += dt Gv, on free nodes
// whose hop <= max_hop.
void IntegrateTangent(const MsmModel& model, PropagationScratch& s, int max_hop) {
  const double dt = model.dt;
  for (int i = 0; i < model.num_nodes; ++i) {
    const double im = model.inv_mass[i];
    if (im == 0.0 || s.hop[i] > max_hop) continue;
    const double d = model.damping[i];
    double* g = s.gamma.col(i).data();
    double* gv = s.gamma_v.col(i).data();
    const double* gs = s.gamma_s.col(i).data();
    for (int e = 0; e < 9; ++e) {
      gv[e] += dt * (gs[e] - d * gv[e]) * im;
      g[e] += dt * gv[e];
    }
  }
}

// table contact tangent: d f_z / d z = -k_table where a node presses on the table
void AccumulateTableTangent(const MsmModel& model, const Eigen::Matrix3Xd& x, PropagationScratch& s) {
  if (!model.table) return;
  for (int i = 0; i < model.num_nodes; ++i) {
    if (model.table_z - x(2, i) <= 0) continue;
    for (int c = 0; c < 3; ++c) s.gamma_s(3 * c + 2, i) -= model.table_stiffness * s.gamma(3 * c + 2, i);
  }
}

Propagation Finish(const MsmState& ind, const EmbeddedPoint& feature, const GammaField& gamma,
                   const Eigen::Vector3d& x_f_start) {
  Propagation p;
  p.gamma_f = feature.Gamma(gamma);
  p.x_f_start = x_f_start;
  p.ind_r_f = feature.Position(ind.x) - x_f_start;  // (22) summed = difference of ^ind x_f
  p.fault = ind.fault;
  return p;
}

}  // namespace

PropagationScratch::PropagationScratch(const MsmModel& model)
    : msm(model),
      gamma(9, model.num_nodes),
      gamma_v(9, model.num_nodes),
      gamma_s(9, model.num_nodes),
      hop(model.num_nodes, std::numeric_limits<int32_t>::max() / 2),
      spring_hop(model.num_springs) {
  // breadth-first hop distance from the manipulated node(s): gamma_i^k = 0 for hop_i > k
  std::vector<std::vector<int32_t>> adjacency(model.num_nodes);
  for (int s = 0; s < model.num_springs; ++s) {
    adjacency[model.spring_a[s]].push_back(model.spring_b[s]);
    adjacency[model.spring_b[s]].push_back(model.spring_a[s]);
  }
  std::deque<int32_t> queue;
  for (int m : model.manipulated) {
    hop[m] = 0;
    queue.push_back(m);
  }
  while (!queue.empty()) {
    const int i = queue.front();
    queue.pop_front();
    for (int j : adjacency[i])
      if (hop[j] > hop[i] + 1) {
        hop[j] = hop[i] + 1;
        queue.push_back(j);
      }
  }
  for (int s = 0; s < model.num_springs; ++s)
    spring_hop[s] = std::min(hop[model.spring_a[s]], hop[model.spring_b[s]]);
  // front lists: reachable nodes / springs by (hop, index), and level ends
  const int32_t unreachable = std::numeric_limits<int32_t>::max() / 2;
  auto build = [unreachable](const std::vector<int32_t>& level, std::vector<int32_t>& order,
                             std::vector<int32_t>& level_end) {
    int32_t max_level = -1;
    for (int32_t h : level)
      if (h < unreachable) max_level = std::max(max_level, h);
    level_end.assign(max_level + 1, 0);
    for (int32_t h : level)
      if (h < unreachable) ++level_end[h];
    for (int32_t h = 1; h <= max_level; ++h) level_end[h] += level_end[h - 1];
    order.resize(max_level >= 0 ? level_end[max_level] : 0);
    std::vector<int32_t> next(max_level + 1, 0);
    for (int32_t h = 1; h <= max_level; ++h) next[h] = level_end[h - 1];
    for (int32_t i = 0; i < static_cast<int32_t>(level.size()); ++i)
      if (level[i] < unreachable) order[next[level[i]]++] = i;
  };
  build(hop, front_nodes, node_level_end);
  std::vector<int32_t> spring_order;
  build(spring_hop, spring_order, spring_level_end);
  front_springs.resize(model.num_springs);
  const int num_levels = static_cast<int>(spring_level_end.size());
  spring_run_start.assign(1, 0);
  for (int h = 0; h < num_levels; ++h) {
    for (int sp = 0; sp < model.num_springs;) {
      if (spring_hop[sp] > h) {
        ++sp;
        continue;
      }
      const int begin = sp;
      while (sp < model.num_springs && spring_hop[sp] <= h) ++sp;
      spring_runs.push_back(begin);
      spring_runs.push_back(sp);
    }
    spring_run_start.push_back(static_cast<int32_t>(spring_runs.size() / 2));
  }
  spring_alpha.resize(model.num_springs);
  spring_inv_rest_length = model.rest_length.cwiseInverse();
  detail::BuildPackedPropagationData(model, *this);
}

Propagation PropagateFrameReference(const MsmModel& model, const MsmState& start,
                                    const EmbeddedPoint& feature, const FrameSpec& frame,
                                    PropagationScratch& s) {
  const int m = SingleManipulated(model);
  s.ind = start;
  s.gamma.setZero();
  s.gamma_v.setZero();
  SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, 0, frame.substeps));
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  const int all = std::numeric_limits<int32_t>::max();
  for (int k = 0; k < frame.substeps; ++k) {
    // gamma_s^k = sum_j J_ij(^ind x^k) (gamma_j - gamma_i) + C_i gamma_i
    s.gamma_s.setZero();
    for (int sp = 0; sp < model.num_springs; ++sp) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const Eigen::Vector3d d = s.ind.x.col(b) - s.ind.x.col(a);
      AccumulateSpringTangent(model.spring_k.col(sp).data(), model.rest_length[sp], d[0], d[1], d[2],
                              d.norm(), s.gamma.col(a).data(), s.gamma.col(b).data(),
                              s.gamma_s.col(a).data(), s.gamma_s.col(b).data());
    }
    AccumulateTableTangent(model, s.ind.x, s);
    // ^ind x: manipulated node held still
    if (!StepMsm(model, s.ind, nullptr, frame.constraint_force, s.msm)) break;
    IntegrateTangent(model, s, all);
    SetManipulatedGamma(s.gamma, m, ProfileScale(frame.profile, k + 1, frame.substeps));
  }
  return Finish(s.ind, feature, s.gamma, x_f_start);
}

namespace {

// how many entries of a front list have level <= lim
inline int FrontCount(const std::vector<int32_t>& level_end, int64_t lim) {
  if (level_end.empty() || lim < 0) return 0;
  return level_end[static_cast<size_t>(std::min<int64_t>(lim, static_cast<int64_t>(level_end.size()) - 1))];
}

// Tangent (12) of the springs `order[0 .. count)` (or 0 .. count-1 if order is null)
// at x, from the alpha of the force pass: c1 = 1 - l0/|d| = alpha, 1/|d| = (1 - alpha)/l0,
// c2 = l0/|d|^3: no sqrt, no division. Same formula as AccumulateSpringTangent up to
// rounding (~1e-16 relative). While consecutive springs share node a (meshes: sorted by
// (a, b)), its 9 entries of gamma_s are accumulated in registers (a != b, so exact).
//
// Per spring, with G = gamma_b - gamma_a (3x3, column-major: e = 3 c + r) and per column
//   dg_c = c2 ((d_x G_0c + d_y G_1c) + d_z G_2c),  R_rc = k_r (c1 G_rc + d_r dg_c),
//   gamma_s,a += R, gamma_s,b -= R.
// The SSE2 path holds the 9 entries as pairs (0,1) (2,3) (4,5) (6,7) (8): the per-entry
// factors d_r, k_r are the fixed patterns (x,y) (z,x) (y,z) (x,y) (z), and every entry
// sees exactly the operations, in the order, of the scalar expressions (no FMA:
// -ffp-contract=off), so both paths give the same bits.
void FrontTangentRange(const MsmModel& model, const double* __restrict xp, PropagationScratch& s,
                       const int32_t* order, int begin, int count) {
  const int32_t* A = model.spring_a.data();
  const int32_t* B = model.spring_b.data();
  const double* L0 = model.rest_length.data();
  const double* IL0 = s.spring_inv_rest_length.data();
  const double* AL = s.spring_alpha.data();
  const double* K = model.spring_k.data();
  const double* __restrict gp = s.gamma.data();
  double* __restrict gsp = s.gamma_s.data();
  int cur = -1;
#if defined(__SSE2__)
  __m128d acc0 = _mm_setzero_pd(), acc1 = acc0, acc2 = acc0, acc3 = acc0, acc4 = acc0;
  for (int q = begin; q < count; ++q) {
    const int sp = order ? order[q] : q;
    const int a = A[sp], b = B[sp];
    if (a != cur) {
      if (cur >= 0) {
        double* p = gsp + 9 * cur;
        _mm_storeu_pd(p, acc0);
        _mm_storeu_pd(p + 2, acc1);
        _mm_storeu_pd(p + 4, acc2);
        _mm_storeu_pd(p + 6, acc3);
        _mm_store_sd(p + 8, acc4);
      }
      cur = a;
      const double* p = gsp + 9 * a;
      acc0 = _mm_loadu_pd(p);
      acc1 = _mm_loadu_pd(p + 2);
      acc2 = _mm_loadu_pd(p + 4);
      acc3 = _mm_loadu_pd(p + 6);
      acc4 = _mm_load_sd(p + 8);
    }
    const __m128d dxy = _mm_sub_pd(_mm_loadu_pd(xp + 3 * b), _mm_loadu_pd(xp + 3 * a));
    const __m128d dz = _mm_sub_sd(_mm_load_sd(xp + 3 * b + 2), _mm_load_sd(xp + 3 * a + 2));
    const __m128d dzx = _mm_unpacklo_pd(dz, dxy);      // (dz, dx)
    const __m128d dyz = _mm_shuffle_pd(dxy, dz, 1);    // (dy, dz)
    const __m128d k01 = _mm_loadu_pd(K + 3 * sp);
    const __m128d k2 = _mm_load_sd(K + 3 * sp + 2);
    const __m128d k20 = _mm_unpacklo_pd(k2, k01);      // (k2, k0)
    const __m128d k12 = _mm_shuffle_pd(k01, k2, 1);    // (k1, k2)
    const double c1s = AL[sp];
    const double inv_len = (1.0 - c1s) * IL0[sp];
    const double c2s = L0[sp] * inv_len * inv_len * inv_len;
    const __m128d c1 = _mm_set1_pd(c1s);
    const __m128d c2 = _mm_set1_pd(c2s);
    const double* ga = gp + 9 * a;
    const double* gb = gp + 9 * b;
    const __m128d g0 = _mm_sub_pd(_mm_loadu_pd(gb), _mm_loadu_pd(ga));          // G00 G10
    const __m128d g1 = _mm_sub_pd(_mm_loadu_pd(gb + 2), _mm_loadu_pd(ga + 2));  // G20 G01
    const __m128d g2 = _mm_sub_pd(_mm_loadu_pd(gb + 4), _mm_loadu_pd(ga + 4));  // G11 G21
    const __m128d g3 = _mm_sub_pd(_mm_loadu_pd(gb + 6), _mm_loadu_pd(ga + 6));  // G02 G12
    const __m128d g4 = _mm_sub_sd(_mm_load_sd(gb + 8), _mm_load_sd(ga + 8));    // G22
    const __m128d p0 = _mm_mul_pd(dxy, g0);
    const __m128d p1 = _mm_mul_pd(dzx, g1);
    const __m128d p2 = _mm_mul_pd(dyz, g2);
    const __m128d p3 = _mm_mul_pd(dxy, g3);
    const __m128d p4 = _mm_mul_sd(dz, g4);
    // (dg0, dg1) = c2 ((x + y) + z) with x = (p0[0], p1[1]), y = (p0[1], p2[0]), z = (p1[0], p2[1])
    const __m128d sx = _mm_shuffle_pd(p0, p1, 2);
    const __m128d sy = _mm_shuffle_pd(p0, p2, 1);
    const __m128d sz = _mm_shuffle_pd(p1, p2, 2);
    const __m128d dg01 = _mm_mul_pd(c2, _mm_add_pd(_mm_add_pd(sx, sy), sz));
    const __m128d dg2 = _mm_mul_sd(c2, _mm_add_sd(_mm_add_sd(p3, _mm_unpackhi_pd(p3, p3)), p4));
    const __m128d dg00 = _mm_unpacklo_pd(dg01, dg01);
    const __m128d dg11 = _mm_unpackhi_pd(dg01, dg01);
    const __m128d dg22 = _mm_unpacklo_pd(dg2, dg2);
    const __m128d r0 = _mm_mul_pd(k01, _mm_add_pd(_mm_mul_pd(c1, g0), _mm_mul_pd(dxy, dg00)));
    const __m128d r1 = _mm_mul_pd(k20, _mm_add_pd(_mm_mul_pd(c1, g1), _mm_mul_pd(dzx, dg01)));
    const __m128d r2 = _mm_mul_pd(k12, _mm_add_pd(_mm_mul_pd(c1, g2), _mm_mul_pd(dyz, dg11)));
    const __m128d r3 = _mm_mul_pd(k01, _mm_add_pd(_mm_mul_pd(c1, g3), _mm_mul_pd(dxy, dg22)));
    const __m128d r4 = _mm_mul_sd(k2, _mm_add_sd(_mm_mul_sd(c1, g4), _mm_mul_sd(dz, dg2)));
    acc0 = _mm_add_pd(acc0, r0);
    acc1 = _mm_add_pd(acc1, r1);
    acc2 = _mm_add_pd(acc2, r2);
    acc3 = _mm_add_pd(acc3, r3);
    acc4 = _mm_add_sd(acc4, r4);
    double* gsb = gsp + 9 * b;  // b != a: not the node held in acc
    _mm_storeu_pd(gsb, _mm_sub_pd(_mm_loadu_pd(gsb), r0));
    _mm_storeu_pd(gsb + 2, _mm_sub_pd(_mm_loadu_pd(gsb + 2), r1));
    _mm_storeu_pd(gsb + 4, _mm_sub_pd(_mm_loadu_pd(gsb + 4), r2));
    _mm_storeu_pd(gsb + 6, _mm_sub_pd(_mm_loadu_pd(gsb + 6), r3));
    _mm_store_sd(gsb + 8, _mm_sub_sd(_mm_load_sd(gsb + 8), r4));
  }
  if (cur >= 0) {
    double* p = gsp + 9 * cur;
    _mm_storeu_pd(p, acc0);
    _mm_storeu_pd(p + 2, acc1);
    _mm_storeu_pd(p + 4, acc2);
    _mm_storeu_pd(p + 6, acc3);
    _mm_store_sd(p + 8, acc4);
  }
#else
  double acc[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  for (int q = begin; q < count; ++q) {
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
    const double c1 = AL[sp];
    const double inv_len = (1.0 - c1) * IL0[sp];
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
#endif
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define SOFTSERVO_HAVE_AVX2_KERNEL 1

// 4x4 transpose: r[j] = entries 0..3 of spring j  <->  e[i] = entry i of springs 0..3
__attribute__((target("avx2"))) inline void Transpose4(const __m256d* r, __m256d* e) {
  const __m256d t0 = _mm256_unpacklo_pd(r[0], r[1]);  // r0e0 r1e0 r0e2 r1e2
  const __m256d t1 = _mm256_unpackhi_pd(r[0], r[1]);  // r0e1 r1e1 r0e3 r1e3
  const __m256d t2 = _mm256_unpacklo_pd(r[2], r[3]);
  const __m256d t3 = _mm256_unpackhi_pd(r[2], r[3]);
  e[0] = _mm256_permute2f128_pd(t0, t2, 0x20);
  e[1] = _mm256_permute2f128_pd(t1, t3, 0x20);
  e[2] = _mm256_permute2f128_pd(t0, t2, 0x31);
  e[3] = _mm256_permute2f128_pd(t1, t3, 0x31);
}

// Four springs at once, one per lane of AVX2 registers (no FMA: the target is "avx2"
// only and -ffp-contract=off): G of each spring is formed in its natural layout and
// transposed to (spring 0..3) lanes, the per-column expressions of FrontTangentRange run
// on the lanes, R is transposed back and scattered spring by spring in order, with the
// same register accumulation of node a. Every entry sees the same operations in the same
// order as the scalar/SSE2 path: identical bits. Processes the first count / 4 * 4
// springs, returns how many.
__attribute__((target("avx2"))) int FrontTangentAvx2(const MsmModel& model, const double* __restrict xp,
                                                      PropagationScratch& s, const int32_t* order,
                                                      int count) {
  const int32_t* A = model.spring_a.data();
  const int32_t* B = model.spring_b.data();
  const double* L0 = model.rest_length.data();
  const double* IL0 = s.spring_inv_rest_length.data();
  const double* AL = s.spring_alpha.data();
  const double* K = model.spring_k.data();
  const double* __restrict gp = s.gamma.data();
  double* __restrict gsp = s.gamma_s.data();
  const int end = count / 4 * 4;
  int cur = -1;
  __m256d acc_lo = _mm256_setzero_pd(), acc_hi = acc_lo;
  double acc8 = 0.0;
  const __m256d one = _mm256_set1_pd(1.0);
  for (int q = 0; q < end; q += 4) {
    int sp[4], a[4], b[4];
    for (int j = 0; j < 4; ++j) {
      sp[j] = order ? order[q + j] : q + j;
      a[j] = A[sp[j]];
      b[j] = B[sp[j]];
    }
    // d = x_b - x_a per spring, to lanes
    __m128d dxy[4], dz1[4];
    for (int j = 0; j < 4; ++j) {
      dxy[j] = _mm_sub_pd(_mm_loadu_pd(xp + 3 * b[j]), _mm_loadu_pd(xp + 3 * a[j]));
      dz1[j] = _mm_sub_sd(_mm_load_sd(xp + 3 * b[j] + 2), _mm_load_sd(xp + 3 * a[j] + 2));
    }
    const __m256d dx = _mm256_set_m128d(_mm_unpacklo_pd(dxy[2], dxy[3]), _mm_unpacklo_pd(dxy[0], dxy[1]));
    const __m256d dy = _mm256_set_m128d(_mm_unpackhi_pd(dxy[2], dxy[3]), _mm_unpackhi_pd(dxy[0], dxy[1]));
    const __m256d dz = _mm256_set_m128d(_mm_unpacklo_pd(dz1[2], dz1[3]), _mm_unpacklo_pd(dz1[0], dz1[1]));
    const __m256d k0 = _mm256_set_pd(K[3 * sp[3]], K[3 * sp[2]], K[3 * sp[1]], K[3 * sp[0]]);
    const __m256d k1 = _mm256_set_pd(K[3 * sp[3] + 1], K[3 * sp[2] + 1], K[3 * sp[1] + 1], K[3 * sp[0] + 1]);
    const __m256d k2 = _mm256_set_pd(K[3 * sp[3] + 2], K[3 * sp[2] + 2], K[3 * sp[1] + 2], K[3 * sp[0] + 2]);
    const __m256d c1 = _mm256_set_pd(AL[sp[3]], AL[sp[2]], AL[sp[1]], AL[sp[0]]);
    const __m256d il0 = _mm256_set_pd(IL0[sp[3]], IL0[sp[2]], IL0[sp[1]], IL0[sp[0]]);
    const __m256d l0 = _mm256_set_pd(L0[sp[3]], L0[sp[2]], L0[sp[1]], L0[sp[0]]);
    const __m256d inv_len = _mm256_mul_pd(_mm256_sub_pd(one, c1), il0);
    const __m256d c2 = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(l0, inv_len), inv_len), inv_len);
    // G = gamma_b - gamma_a, entries 0..3 and 4..7 per spring, then to lanes
    __m256d lo[4], hi[4];
    double g8[4];
    for (int j = 0; j < 4; ++j) {
      const double* ga = gp + 9 * a[j];
      const double* gb = gp + 9 * b[j];
      lo[j] = _mm256_sub_pd(_mm256_loadu_pd(gb), _mm256_loadu_pd(ga));
      hi[j] = _mm256_sub_pd(_mm256_loadu_pd(gb + 4), _mm256_loadu_pd(ga + 4));
      g8[j] = gb[8] - ga[8];
    }
    __m256d g[9], r[9];
    Transpose4(lo, g);
    Transpose4(hi, g + 4);
    g[8] = _mm256_loadu_pd(g8);
    for (int c = 0; c < 3; ++c) {
      const __m256d g0 = g[3 * c], g1 = g[3 * c + 1], g2 = g[3 * c + 2];
      const __m256d dg = _mm256_mul_pd(
          c2, _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, g0), _mm256_mul_pd(dy, g1)), _mm256_mul_pd(dz, g2)));
      r[3 * c] = _mm256_mul_pd(k0, _mm256_add_pd(_mm256_mul_pd(c1, g0), _mm256_mul_pd(dx, dg)));
      r[3 * c + 1] = _mm256_mul_pd(k1, _mm256_add_pd(_mm256_mul_pd(c1, g1), _mm256_mul_pd(dy, dg)));
      r[3 * c + 2] = _mm256_mul_pd(k2, _mm256_add_pd(_mm256_mul_pd(c1, g2), _mm256_mul_pd(dz, dg)));
    }
    // back to one row per spring (the transpose is its own inverse on 4x4 blocks)
    Transpose4(r, lo);
    Transpose4(r + 4, hi);
    _mm256_storeu_pd(g8, r[8]);
    for (int j = 0; j < 4; ++j) {
      if (a[j] != cur) {
        if (cur >= 0) {
          double* p = gsp + 9 * cur;
          _mm256_storeu_pd(p, acc_lo);
          _mm256_storeu_pd(p + 4, acc_hi);
          p[8] = acc8;
        }
        cur = a[j];
        const double* p = gsp + 9 * cur;
        acc_lo = _mm256_loadu_pd(p);
        acc_hi = _mm256_loadu_pd(p + 4);
        acc8 = p[8];
      }
      acc_lo = _mm256_add_pd(acc_lo, lo[j]);
      acc_hi = _mm256_add_pd(acc_hi, hi[j]);
      acc8 += g8[j];
      double* gsb = gsp + 9 * b[j];  // b != a: not the node held in acc
      _mm256_storeu_pd(gsb, _mm256_sub_pd(_mm256_loadu_pd(gsb), lo[j]));
      _mm256_storeu_pd(gsb + 4, _mm256_sub_pd(_mm256_loadu_pd(gsb + 4), hi[j]));
      gsb[8] -= g8[j];
    }
  }
  if (cur >= 0) {
    double* p = gsp + 9 * cur;
    _mm256_storeu_pd(p, acc_lo);
    _mm256_storeu_pd(p + 4, acc_hi);
    p[8] = acc8;
  }
  return end;
}
#endif

// Dispatch: the AVX2 kernel where the CPU has it (same bits), then the remainder.
void FrontTangent(const MsmModel& model, const double* xp, PropagationScratch& s, const int32_t* order,
                  int count) {
  int done = 0;
#if defined(SOFTSERVO_HAVE_AVX2_KERNEL)
  static const bool avx2 = __builtin_cpu_supports("avx2");
  if (avx2) done = FrontTangentAvx2(model, xp, s, order, count);
#endif
  FrontTangentRange(model, xp, s, order, done, count);
}

}  // namespace

Propagation PropagateFrame(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationScratch& s) {
  const int m = SingleManipulated(model);
  // the packed AVX2 path (propagation_packed.cc), bit-identical to the two-pass path,
  // which runs without AVX2 and reproduces a fault of the prediction exactly
  if (detail::PropagateFramePacked(model, start, frame, m, s))
    return Finish(s.ind, feature, s.gamma, feature.Position(start.x));
  return PropagateFrameTwoPass(model, start, feature, frame, s);
}

Propagation PropagateDrift(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                           const FrameSpec& frame, PropagationScratch& s) {
  SingleManipulated(model);
  s.ind = start;
  // x_m + 0 = x_m: the manipulated node stays where it is, as in ^ind x
  AdvanceFrame(model, s.ind, Eigen::Matrix3Xd::Zero(3, 1), frame, s);
  Propagation p;
  p.x_f_start = feature.Position(start.x);
  p.ind_r_f = feature.Position(s.ind.x) - p.x_f_start;
  p.fault = s.ind.fault;
  return p;
}
Propagation PropagateFrameTwoPass(const MsmModel& model, const MsmState& start, const EmbeddedPoint& feature,
                                  const FrameSpec& frame, PropagationScratch& s) {
  const int m = SingleManipulated(model);
  const Eigen::Vector3d x_f_start = feature.Position(start.x);
  s.ind = start;
  const bool reset = frame.reset_gamma || !s.accumulated_valid;
  if (reset) {
    s.gamma.setZero();
    s.gamma_v.setZero();
  }
  s.accumulated_valid = !frame.reset_gamma;
  // accumulated: gamma is nonzero everywhere, the front does not limit anything
  const int64_t front = frame.reset_gamma ? 0 : std::numeric_limits<int32_t>::max() / 4;
  const double scale0 = frame.reset_gamma ? ProfileScale(frame.profile, 0, frame.substeps) : 1.0;
  SetManipulatedGamma(s.gamma, m, scale0);
  Eigen::Matrix3Xd& f = s.msm.force;
  const double dt = model.dt;
  for (int k = 0; k < frame.substeps; ++k) {
    // ^ind x: the same force kernel as StepMsm (bit-identical), also giving alpha
    const int degenerate = ComputeForces(model, s.ind.x, s.ind.v, frame.constraint_force, f, s.spring_alpha);
    if (degenerate >= 0) {
      s.ind.fault = {FaultKind::kDegenerateSpring, s.ind.step, degenerate};
      break;
    }
    // gamma_s on the front: springs with hop <= front + k, nodes with hop <= front + k + 1
    const int num_nodes = FrontCount(s.node_level_end, front + k + 1);
    const int32_t* nodes = s.front_nodes.data();
    double* gsp = s.gamma_s.data();
    for (int q = 0; q < num_nodes; ++q) std::fill_n(gsp + 9 * nodes[q], 9, 0.0);
    // springs with hop <= front + k, in index order (the order of the reference sums)
    if (FrontCount(s.spring_level_end, front + k) == model.num_springs) {  // all: no list
      FrontTangent(model, s.ind.x.data(), s, nullptr, model.num_springs);
    } else {
      // expand the precomputed index runs of this level into the list
      const int levels = static_cast<int>(s.spring_level_end.size());
      const int h = static_cast<int>(std::min<int64_t>(front + k, levels - 1));
      int32_t* list = s.front_springs.data();
      int count = 0;
      for (int r = s.spring_run_start[h]; r < s.spring_run_start[h + 1]; ++r)
        for (int32_t sp = s.spring_runs[2 * r]; sp < s.spring_runs[2 * r + 1]; ++sp) list[count++] = sp;
      FrontTangent(model, s.ind.x.data(), s, list, count);
    }
    const double* xp = s.ind.x.data();
    const double* gp = s.gamma.data();
    if (model.table)  // table contact tangent (only front nodes are integrated)
      for (int q = 0; q < num_nodes; ++q) {
        const int i = nodes[q];
        if (model.table_z - xp[3 * i + 2] <= 0) continue;
        for (int c = 0; c < 3; ++c) gsp[9 * i + 3 * c + 2] -= model.table_stiffness * gp[9 * i + 3 * c + 2];
      }
    if (!IntegrateStep(model, s.ind, f, nullptr)) break;
    // tangent of the integration on the front nodes
    double* g = s.gamma.data();
    double* gv = s.gamma_v.data();
    for (int q = 0; q < num_nodes; ++q) {
      const int i = nodes[q];
      const double im = model.inv_mass[i];
      if (im == 0.0) continue;
      const double d = model.damping[i];
#if defined(__SSE2__)  // the same expressions, two entries at a time
      const __m128d vdt = _mm_set1_pd(dt), vd = _mm_set1_pd(d), vim = _mm_set1_pd(im);
      for (int e = 0; e < 8; e += 2) {
        double* gve = gv + 9 * i + e;
        double* ge = g + 9 * i + e;
        const __m128d v0 = _mm_loadu_pd(gve);
        const __m128d v1 = _mm_add_pd(
            v0, _mm_mul_pd(_mm_mul_pd(vdt, _mm_sub_pd(_mm_loadu_pd(gsp + 9 * i + e), _mm_mul_pd(vd, v0))), vim));
        _mm_storeu_pd(gve, v1);
        _mm_storeu_pd(ge, _mm_add_pd(_mm_loadu_pd(ge), _mm_mul_pd(vdt, v1)));
      }
      gv[9 * i + 8] += dt * (gsp[9 * i + 8] - d * gv[9 * i + 8]) * im;
      g[9 * i + 8] += dt * gv[9 * i + 8];
#else
      for (int e = 0; e < 9; ++e) {
        gv[9 * i + e] += dt * (gsp[9 * i + e] - d * gv[9 * i + e]) * im;
        g[9 * i + e] += dt * gv[9 * i + e];
      }
#endif
    }
    SetManipulatedGamma(s.gamma, m, frame.reset_gamma ? ProfileScale(frame.profile, k + 1, frame.substeps) : 1.0);
  }
  return Finish(s.ind, feature, s.gamma, x_f_start);
}

bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, MsmScratch& scratch) {
  const int num_m = static_cast<int>(model.manipulated.size());
  if (delta.cols() != num_m)
    throw std::invalid_argument("AdvanceFrame: delta has " + std::to_string(delta.cols()) +
                                " columns, model has " + std::to_string(num_m) + " manipulated nodes");
  Eigen::Matrix3Xd start(3, num_m), next(3, num_m);
  for (int k = 0; k < num_m; ++k) start.col(k) = state.x.col(model.manipulated[k]);
  if (frame.profile == ManipulationProfile::kStep) {
    next = start + delta;
    SetManipulatedPositions(model, state, next);
  }
  for (int k = 0; k < frame.substeps; ++k) {
    if (frame.profile == ManipulationProfile::kRamp)
      next = start + delta * (static_cast<double>(k + 1) / frame.substeps);
    if (!StepMsm(model, state, &next, frame.constraint_force, scratch)) return false;
  }
  return true;
}

bool AdvanceFrame(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& delta,
                  const FrameSpec& frame, PropagationScratch& scratch) {
  if (delta.cols() == static_cast<int>(model.manipulated.size()) &&
      detail::AdvanceFramePacked(model, state, delta, frame, scratch))
    return true;
  return AdvanceFrame(model, state, delta, frame, scratch.msm);
}

int64_t Settle(const MsmModel& model, MsmState& state, double v_tol, int64_t max_steps,
               PropagationScratch& scratch, int threads) {
  // as Settle (msm.cc): the speed is checked after every kSettleCheckSteps-th step
  constexpr int kChunk = kSettleCheckSteps;
  FrameSpec chunk;
  chunk.substeps = kChunk;
  chunk.profile = ManipulationProfile::kStep;
  chunk.threads = threads;
  const Eigen::Matrix3Xd hold = Eigen::Matrix3Xd::Zero(3, static_cast<Eigen::Index>(model.manipulated.size()));
  int64_t done = 0;
  for (; done + kChunk <= max_steps; done += kChunk) {
    if (!AdvanceFrame(model, state, hold, chunk, scratch)) return -1;
    if (SettledAt(state, v_tol)) return done + kChunk;
  }
  if (done < max_steps) {  // the last steps: no check falls in them
    chunk.substeps = static_cast<int>(max_steps - done);
    if (!AdvanceFrame(model, state, hold, chunk, scratch)) return -1;
  }
  return -1;
}

GammaField StaticGamma(const MsmModel& model, const Eigen::Matrix3Xd& x) {
  const int m = SingleManipulated(model);
  // unknowns: gamma of free nodes, one 3x3 block each; solve A G = B for 3 columns
  std::vector<int> index(model.num_nodes, -1);
  int num_free = 0;
  for (int i = 0; i < model.num_nodes; ++i)
    if (model.kind[i] == NodeKind::kFree) index[i] = num_free++;
  std::vector<Eigen::Triplet<double>> triplets;
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(3 * num_free, 3);
  auto jacobian = [&](int sp) {
    const Eigen::Vector3d d = x.col(model.spring_b[sp]) - x.col(model.spring_a[sp]);
    const double len = d.norm(), l0 = model.rest_length[sp];
    const Eigen::Matrix3d S = (1.0 - l0 / len) * Eigen::Matrix3d::Identity() + (l0 / (len * len * len)) * d * d.transpose();
    return Eigen::Matrix3d(model.spring_k.col(sp).asDiagonal() * S);
  };
  auto add_block = [&](int row, int col, const Eigen::Matrix3d& block) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) triplets.emplace_back(3 * row + r, 3 * col + c, block(r, c));
  };
  for (int sp = 0; sp < model.num_springs; ++sp) {
    const Eigen::Matrix3d J = jacobian(sp);
    const int ends[2] = {model.spring_a[sp], model.spring_b[sp]};
    for (int e = 0; e < 2; ++e) {
      const int i = ends[e], j = ends[1 - e];
      if (index[i] < 0) continue;
      add_block(index[i], index[i], -J);  // -J gamma_i
      if (index[j] >= 0) add_block(index[i], index[j], J);
      else if (j == m) rhs.block(3 * index[i], 0, 3, 3) -= J;  // J * I moved to the right
    }
  }
  if (model.table)
    for (int i = 0; i < model.num_nodes; ++i)
      if (index[i] >= 0 && model.table_z - x(2, i) > 0)
        triplets.emplace_back(3 * index[i] + 2, 3 * index[i] + 2, -model.table_stiffness);
  Eigen::SparseMatrix<double> A(3 * num_free, 3 * num_free);
  A.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
  lu.compute(A);
  if (lu.info() != Eigen::Success)
    throw std::runtime_error("StaticGamma: the static problem is singular (is any node fixed?)");
  const Eigen::MatrixXd sol = lu.solve(rhs);
  GammaField gamma = GammaField::Zero(9, model.num_nodes);
  SetManipulatedGamma(gamma, m, 1.0);
  for (int i = 0; i < model.num_nodes; ++i)
    if (index[i] >= 0)
      Eigen::Map<Eigen::Matrix3d>(gamma.col(i).data()) = sol.block(3 * index[i], 0, 3, 3);
  return gamma;
}

GammaField StaticGammaByRecursion(const MsmModel& model, const MsmState& state, double tol,
                                  int64_t max_substeps, int64_t* substeps_taken) {
  const int m = SingleManipulated(model);
  PropagationScratch s(model);
  s.gamma.setZero();
  s.gamma_v.setZero();
  SetManipulatedGamma(s.gamma, m, 1.0);
  const int all = std::numeric_limits<int32_t>::max();
  int64_t k = 0;
  for (; k < max_substeps; ++k) {
    // J at the (fixed) state: the model is at equilibrium and held still
    s.gamma_s.setZero();
    for (int sp = 0; sp < model.num_springs; ++sp) {
      const int a = model.spring_a[sp], b = model.spring_b[sp];
      const Eigen::Vector3d d = state.x.col(b) - state.x.col(a);
      AccumulateSpringTangent(model.spring_k.col(sp).data(), model.rest_length[sp], d[0], d[1], d[2],
                              d.norm(), s.gamma.col(a).data(), s.gamma.col(b).data(),
                              s.gamma_s.col(a).data(), s.gamma_s.col(b).data());
    }
    AccumulateTableTangent(model, state.x, s);
    const GammaField before = s.gamma;  // allocation is fine here: not a hot path
    IntegrateTangent(model, s, all);
    if ((s.gamma - before).cwiseAbs().maxCoeff() < tol && k > 10) {
      ++k;
      break;
    }
  }
  if (substeps_taken) *substeps_taken = k;
  return s.gamma;
}

}  // namespace softservo

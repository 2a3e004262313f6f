// Internal to core/model (and its tests and benches): the spring force (2) and its
// tangent (12), written once.
//
//   (2)  f_s = K alpha d,   d = x_b - x_a,  alpha = (|d| - l0) / |d|;   f_a += f_s, f_b -= f_s
//   (12) J   = K [(1 - l0/|d|) I + l0 d d^T / |d|^3];  R = J (gamma_b - gamma_a);
//        gamma_s,a += R, gamma_s,b -= R   (J_ba = J_ab)
//
// One plain reference (scalar) and one fast path (AVX2 on the packed layout, force and
// tangent in one pass over the springs), nothing in between. Callers dispatch with
// CpuHasAvx2() (core/util/cpu.h): the AVX2 functions are compiled with
// __attribute__((target("avx2"))), never with -march. Both compute, per element and in
// this order (no FMA: -ffp-contract=off; sqrt and division are correctly rounded):
//   len = sqrt((dx*dx + dy*dy) + dz*dz);  alpha = (len - l0) / len
//   f_r = (k_r*alpha)*d_r                                                  (2)
//   c1 = alpha;  inv_len = (1 - c1) * (1/l0);  c2 = ((l0*inv_len)*inv_len)*inv_len
//   per column c of G = gamma_b - gamma_a:  dg = c2 * ((dx*g0 + dy*g1) + dz*g2),
//   R_r = k_r * (c1*g_r + d_r*dg)                                          (12)
// and every accumulated element (f_i, gamma_s,i) receives its spring terms in spring
// index order, so the two give the same bits (tests/core/msm_fast_test.cc). The tangent
// takes c1 = alpha and 1/|d| = (1 - alpha)/l0 from the force pass: no sqrt, no division.
//
// Two other roundings of the same formulas live here, each for the bits of results
// that have always used it: SpringS, the matrix S of (12) formed in Eigen for the
// static gamma^inf (static_gamma.cc) and its LU oracle; SpringForceOnNode, the truth's
// force sensor (sim/world.cc), K (d alpha) with Eigen's norm.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <new>
#include <vector>

#include "core/model/msm.h"

namespace softservo::detail {

// ---------------------------------------------------------------- plain reference
// (2) of every spring added to f (3 x num_nodes, holding the external forces); writes
// alpha of every spring to alpha_out (may be null). A zero-length spring adds nothing.
// Returns the index of the last zero-length spring, or -1.
int AddSpringForces(const MsmModel& m, const double* __restrict x, double* __restrict f,
                    double* __restrict alpha_out);

// (12) of the springs order[0 .. count) (0 .. count-1 if order is null) added to
// gamma_s (9 x num_nodes, column i = vec(gamma_s,i)), from the alpha of the force pass
// at the same x and inv_l0 = 1/l0 per spring. Consecutive springs sharing node a (the
// meshes are sorted by (a, b)) accumulate a's sum in a local (a != b: exact).
void AddSpringTangents(const MsmModel& m, const double* __restrict x, const double* __restrict alpha,
                       const double* __restrict inv_l0, const double* __restrict gamma,
                       double* __restrict gamma_s, const int32_t* order, int count);

// S of spring s at x (J = K S), with n = d/|d| and c = 1 - l0/|d|:
//   (S1) S    = c I + (l0/|d|) n n^T = n n^T + c (I - n n^T)   eigenvalues 1 (n), c, c
//   (S2) P(S) = n n^T + max(0, c) (I - n n^T)                  its positive semi-definite
//        projection (negative eigenvalues set to 0): S itself on a stretched spring
//        (c >= 0), n n^T = d d^T / |d|^2 on a compressed one.
// `project`: P(S) (the static gamma^inf's operator), else S (the tangent (12)).
Eigen::Matrix3d SpringS(const MsmModel& m, const Eigen::Matrix3Xd& x, int s, bool project);

// ---------------------------------------------------------------- packed layout
// Minimal 64-byte aligned allocator (cache-line aligned node arrays of the packed path).
template <class T>
struct CacheAlignedAllocator {
  using value_type = T;
  CacheAlignedAllocator() = default;
  template <class U>
  CacheAlignedAllocator(const CacheAlignedAllocator<U>&) {}
  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(64))); }
  void deallocate(T* p, std::size_t) { ::operator delete(p, std::align_val_t(64)); }
  template <class U>
  bool operator==(const CacheAlignedAllocator<U>&) const { return true; }
};
using AlignedVector = std::vector<double, CacheAlignedAllocator<double>>;

// The springs of a model in the packed layout (constant). Node vectors are padded to 4
// doubles and x and f interleaved, 8 doubles per node (x, y, z, 0, fx, fy, fz, 0), gamma
// to three padded columns (12 doubles per node); spring arrays are padded to a multiple
// of 4 springs (the padding repeats the last spring and is never in the front nor
// scattered).
struct PackedSprings {
  int num_springs = 0;
  int num_springs4 = 0;               // num_springs rounded up to a multiple of 4
  std::vector<uint32_t> a4, b4;       // 8 x the spring end nodes (offsets of x_a, x_b in xf) (num_springs4)
  std::vector<int32_t> hop;           // min hop of the ends (num_springs4); padding: unreachable
  AlignedVector l0, inv_l0;           // [m], [1/m] rest length and its inverse (num_springs4)
  AlignedVector k;                    // [N/m] kx (num_springs4) | ky | kz: K of every spring, SoA
  bool uniform_k = false;             // every spring has the K of spring 0 (then k is read at 0 only)
  // The two parts of a two-thread force pass: part P owns the nodes [part_begin[P],
  // part_begin[P + 1]) (split in half by index: the meshes are renumbered for locality,
  // so few springs cross the cut) and its list holds, in spring index order, every
  // spring with an end in P. The force offsets fa4 / fb4 of an end outside P point to a
  // scratch slot (node num_nodes + P of xf), so that each part writes only its own
  // nodes' forces, each receiving its terms in the order of the one-thread pass.
  struct Part {
    int count = 0;                            // springs in the list (arrays padded to 4)
    std::vector<uint32_t> a4, b4, fa4, fb4;   // position / force offsets in xf
    std::vector<int32_t> hop;                 // unreachable (the advance has no gamma front)
    AlignedVector l0, k;                      // as l0 and k above (k: stride count rounded up to 4)
  };
  Part parts[2];
  int part_begin[3] = {0, 0, 0};
};

// spring_hop: min hop of each spring's ends from the manipulated node (unreachable: a
// large value); it limits the tangent to the gamma front.
PackedSprings BuildPackedSprings(const MsmModel& m, const std::vector<int32_t>& spring_hop);

// ---------------------------------------------------------------- fast path (AVX2)
// Only where CpuHasAvx2(). One pass over the springs: F += (2) of every spring (X, F:
// the interleaved xf array and xf + 4), and GS += (12) of the springs with hop <= lim
// (lim < 0: none; G, GS: 12 doubles per node). Returns false (F, GS partly updated, to
// be discarded) on a spring with !(|d| > 0).
bool SpringPassAvx2(const PackedSprings& p, int32_t lim, const double* __restrict X, double* __restrict F,
                    const double* __restrict G, double* __restrict GS);
// The force pass of part `part` of a two-thread advance (no tangent); X = xf.
bool SpringPassPartAvx2(const PackedSprings& p, int part, double* X);

}  // namespace softservo::detail

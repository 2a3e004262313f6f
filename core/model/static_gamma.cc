#include "core/model/static_gamma.h"

#include "core/model/spring_kernel.h"  // SpringS, CacheAlignedAllocator
#include "core/model/static_gamma_detail.h"
#include "core/util/cpu.h"
#include "core/util/two_threads.h"

#include <Eigen/Dense>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>

#if defined(__x86_64__)
#include <immintrin.h>
#define SOFTSERVO_TARGET_AVX2 __attribute__((target("avx2")))
#endif

namespace softservo {
namespace {

// One column's CG (the right-hand side of column c of gamma, its iterate and residuals).
struct ColumnCg {
  int c = 0;
  Eigen::Matrix3Xd u, b, r, z, p, q;
  double rz = 0, res = 0, bnorm = 1;
  int it = 0;
  bool running = true, negative_curvature = false;
  bool abandoned = false;  // stopped because a column before it failed (its result is not used)
  std::vector<double> alpha, beta;  // CG's step and direction coefficients of iterations 0 .. it-1 (max_iter)
};

// The smallest eigenvalue of the Lanczos matrix T of a preconditioned CG's first k
// iterations (alpha_j, beta_j: the step and direction coefficients of iteration j):
//   T_00 = 1/alpha_0,  T_jj = 1/alpha_j + beta_j-1/alpha_j-1,  T_j,j+1 = sqrt(beta_j)/alpha_j,
// by bisection on Sturm counts inside Gershgorin's interval (to 1e-12 of its width).
// 0 when k = 0 (not used: Commit skips a column without iterations).
double SmallestRitzValue(const std::vector<double>& alpha, const std::vector<double>& beta, int k) {
  if (k <= 0) return 0;
  auto diag = [&](int j) { return 1.0 / alpha[j] + (j > 0 ? beta[j - 1] / alpha[j - 1] : 0.0); };
  auto off2 = [&](int j) { return beta[j] / (alpha[j] * alpha[j]); };  // T_j,j+1^2
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (int j = 0; j < k; ++j) {
    const double r = (j > 0 ? std::sqrt(off2(j - 1)) : 0.0) + (j + 1 < k ? std::sqrt(off2(j)) : 0.0);
    lo = std::min(lo, diag(j) - r);
    hi = std::max(hi, diag(j) + r);
  }
  // the number of eigenvalues below t (the signs of the LDL^T pivots of T - t I)
  auto below = [&](double t) {
    int count = 0;
    double q = 1;
    for (int j = 0; j < k; ++j) {
      q = diag(j) - t - (j > 0 ? off2(j - 1) / q : 0.0);
      if (q == 0) q = -1e-300;
      count += q < 0;
    }
    return count;
  };
  const double width = hi - lo;
  for (int step = 0; step < 200 && hi - lo > 1e-12 * width; ++step) {
    const double mid = 0.5 * (lo + hi);
    (below(mid) >= 1 ? hi : lo) = mid;
  }
  return 0.5 * (lo + hi);
}

// Block-Jacobi preconditioning z = D^-1 r.
void Precondition(const std::vector<Eigen::Matrix3d>& block_inverse, const Eigen::Matrix3Xd& r, Eigen::Matrix3Xd& z) {
  for (int i = 0; i < static_cast<int>(block_inverse.size()); ++i) z.col(i) = block_inverse[i] * r.col(i);
}

// The 4-lane spring pass (AVX2): the three columns side by side, lane c = column c, 12
// doubles per node ((x, y, z) x 4 lanes, lane 3 unused). Each part P (one, or two for
// two threads) lists, in spring index order, the springs with a free end in its nodes
// [begin, end), with S row-major and the offsets 12 i of their ends:
// read offsets point a non-free end to the zero node n (u = 0 there); write offsets point
// an end that is not free, or not in P, to P's scratch node n + 1 + P. So every node
// receives its terms from its own part only, in spring order, as in the plain pass.
struct LanePass {
  struct Part {
    int count = 0;
    std::vector<int32_t> read4, write4;  // a, b per spring
    std::vector<int32_t> spring;         // the spring of each entry
    std::vector<double> s;               // 9 per spring
    int begin = 0, end = 0;              // its nodes
  };
  std::vector<Part> parts;
  std::vector<double, detail::CacheAlignedAllocator<double>> w, y;  // 12 (n + 3): lanes of u and of A u
};

// The parts' lists (they depend on the model only), S left to FillLanePass.
LanePass BuildLanePass(const MsmModel& m, int num_parts) {
  LanePass pass;
  const int n = m.num_nodes;
  pass.parts.resize(num_parts);
  for (int P = 0; P < num_parts; ++P) {
    LanePass::Part& part = pass.parts[P];
    part.begin = static_cast<int>(static_cast<int64_t>(n) * P / num_parts);
    part.end = static_cast<int>(static_cast<int64_t>(n) * (P + 1) / num_parts);
    for (int s = 0; s < m.num_springs; ++s) {
      const int ends[2] = {m.spring_a[s], m.spring_b[s]};
      bool free[2], mine[2];
      for (int e = 0; e < 2; ++e) {
        free[e] = m.kind[ends[e]] == NodeKind::kFree;
        mine[e] = free[e] && ends[e] >= part.begin && ends[e] < part.end;
      }
      if (!mine[0] && !mine[1]) continue;  // (also every spring with no free end)
      for (int e = 0; e < 2; ++e) {
        part.read4.push_back(12 * (free[e] ? ends[e] : n));
        part.write4.push_back(12 * (mine[e] ? ends[e] : n + 1 + P));
      }
      part.spring.push_back(s);
      ++part.count;
    }
    part.s.resize(9 * static_cast<size_t>(part.count));
  }
  pass.w.assign(12 * (n + 3), 0.0);
  pass.y.assign(12 * (n + 3), 0.0);
  return pass;
}

// S of every spring of the parts at this solve's x (row-major), and the lanes from 0.
void FillLanePass(const std::vector<Eigen::Matrix3d>& springs_s, LanePass& pass) {
  for (LanePass::Part& part : pass.parts)
    for (int t = 0; t < part.count; ++t)
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) part.s[9 * static_cast<size_t>(t) + 3 * r + c] = springs_s[part.spring[t]](r, c);
  std::fill(pass.w.begin(), pass.w.end(), 0.0);
  std::fill(pass.y.begin(), pass.y.end(), 0.0);
}

#if defined(__x86_64__)
// y += / -= S (w_a - w_b) over one part's springs, all lanes: every lane does the plain
// pass's operations in its order (no FMA), so each column gets the plain pass's bits. The
// sums of S d are those of Eigen's 3x3 * 3 product in this build, which the plain pass
// uses: (S_r0 d0 + S_r1 d1) + S_r2 d2 for rows 0 and 1, S_20 d0 + (S_21 d1 + S_22 d2)
// for row 2 (a test holds the two passes to the same bits).
SOFTSERVO_TARGET_AVX2 void LanePassPart(const LanePass::Part& part, const double* w, double* y) {
  const int32_t* rd = part.read4.data();
  const int32_t* wr = part.write4.data();
  const double* S = part.s.data();
  for (int t = 0; t < part.count; ++t, S += 9) {
    const double* wa = w + rd[2 * t];
    const double* wb = w + rd[2 * t + 1];
    const __m256d d0 = _mm256_sub_pd(_mm256_load_pd(wa), _mm256_load_pd(wb));
    const __m256d d1 = _mm256_sub_pd(_mm256_load_pd(wa + 4), _mm256_load_pd(wb + 4));
    const __m256d d2 = _mm256_sub_pd(_mm256_load_pd(wa + 8), _mm256_load_pd(wb + 8));
    const __m256d r0 = _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(S + 0), d0), _mm256_mul_pd(_mm256_broadcast_sd(S + 1), d1)),
        _mm256_mul_pd(_mm256_broadcast_sd(S + 2), d2));
    const __m256d r1 = _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(S + 3), d0), _mm256_mul_pd(_mm256_broadcast_sd(S + 4), d1)),
        _mm256_mul_pd(_mm256_broadcast_sd(S + 5), d2));
    const __m256d r2 = _mm256_add_pd(
        _mm256_mul_pd(_mm256_broadcast_sd(S + 6), d0),
        _mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(S + 7), d1), _mm256_mul_pd(_mm256_broadcast_sd(S + 8), d2)));
    double* ya = y + wr[2 * t];
    double* yb = y + wr[2 * t + 1];
    _mm256_store_pd(ya, _mm256_add_pd(_mm256_load_pd(ya), r0));
    _mm256_store_pd(ya + 4, _mm256_add_pd(_mm256_load_pd(ya + 4), r1));
    _mm256_store_pd(ya + 8, _mm256_add_pd(_mm256_load_pd(ya + 8), r2));
    _mm256_store_pd(yb, _mm256_sub_pd(_mm256_load_pd(yb), r0));
    _mm256_store_pd(yb + 4, _mm256_sub_pd(_mm256_load_pd(yb + 4), r1));
    _mm256_store_pd(yb + 8, _mm256_sub_pd(_mm256_load_pd(yb + 8), r2));
  }
}

// Iterate's vector updates of one column in the lane mode, four doubles at a time, each
// element with the operations of the Eigen expressions of the plain mode in their order
// (no FMA): u + (alpha p), r - (alpha q), then z = D^-1 r node by node as Eigen's 3x3 * 3
// product in this build computes it (the order LanePassPart documents: (B_r0 r0 + B_r1 r1)
// + B_r2 r2 for rows 0 and 1, B_20 r0 + (B_21 r1 + B_22 r2) for row 2); the tests of the
// lane solve against the reference (tests/core/propagation_test.cc) hold the bits.
SOFTSERVO_TARGET_AVX2 void StepAndPreconditionAvx2(double alpha, const double* p, const double* q,
                                                   const Eigen::Matrix3d* block_inverse, int n, double* u,
                                                   double* r, double* z) {
  const int m = 3 * n;
  const __m256d a = _mm256_set1_pd(alpha);
  int j = 0;
  for (; j + 4 <= m; j += 4) {
    _mm256_storeu_pd(u + j, _mm256_add_pd(_mm256_loadu_pd(u + j), _mm256_mul_pd(_mm256_loadu_pd(p + j), a)));
    _mm256_storeu_pd(r + j, _mm256_sub_pd(_mm256_loadu_pd(r + j), _mm256_mul_pd(_mm256_loadu_pd(q + j), a)));
  }
  for (; j < m; ++j) {
    u[j] += alpha * p[j];
    r[j] -= alpha * q[j];
  }
  const __m256i three = _mm256_set_epi64x(0, -1, -1, -1);
  for (int i = 0; i < n; ++i) {
    const double* B = block_inverse[i].data();  // column-major
    const __m256d c0 = _mm256_loadu_pd(B), c1 = _mm256_loadu_pd(B + 3), c2 = _mm256_maskload_pd(B + 6, three);
    const __m256d t0 = _mm256_mul_pd(c0, _mm256_broadcast_sd(r + 3 * i));
    const __m256d t1 = _mm256_mul_pd(c1, _mm256_broadcast_sd(r + 3 * i + 1));
    const __m256d t2 = _mm256_mul_pd(c2, _mm256_broadcast_sd(r + 3 * i + 2));
    const __m256d rows01 = _mm256_add_pd(_mm256_add_pd(t0, t1), t2);
    const __m256d row2 = _mm256_add_pd(t0, _mm256_add_pd(t1, t2));
    _mm256_maskstore_pd(z + 3 * i, three, _mm256_blend_pd(rows01, row2, 0x4));
  }
}

// sum_j a_j b_j as Eigen 3.4's linear vectorized redux sums it in this build (SSE2 packets
// of two, two accumulators: Redux.h's redux_impl<..., LinearVectorizedTraversal,
// NoUnrolling> on 16-byte aligned data): one 4-lane accumulator holds both (lanes 0-1 the
// first, 2-3 the second) over the whole chunks of 4, then (lane 0 + lane 2, lane 1 +
// lane 3), plus the pair after the last whole chunk if there is one, the two lanes added,
// then the odd last element. size >= 4 (the caller uses Eigen below 8).
SOFTSERVO_TARGET_AVX2 double DotEigenOrderAvx2(const double* a, const double* b, int size) {
  __m256d acc = _mm256_mul_pd(_mm256_loadu_pd(a), _mm256_loadu_pd(b));
  int j = 4;
  for (; j + 4 <= size; j += 4) acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_loadu_pd(a + j), _mm256_loadu_pd(b + j)));
  __m128d pair = _mm_add_pd(_mm256_castpd256_pd128(acc), _mm256_extractf128_pd(acc, 1));
  if (j + 2 <= size) {
    pair = _mm_add_pd(pair, _mm_mul_pd(_mm_loadu_pd(a + j), _mm_loadu_pd(b + j)));
    j += 2;
  }
  double res = _mm_cvtsd_f64(pair) + _mm_cvtsd_f64(_mm_unpackhi_pd(pair, pair));
  for (; j < size; ++j) res += a[j] * b[j];
  return res;
}

// p = z + beta p (3n doubles), as the plain mode's Eigen expression.
SOFTSERVO_TARGET_AVX2 void DirectionAvx2(double beta, const double* z, int m, double* p) {
  const __m256d b = _mm256_set1_pd(beta);
  int j = 0;
  for (; j + 4 <= m; j += 4)
    _mm256_storeu_pd(p + j, _mm256_add_pd(_mm256_loadu_pd(z + j), _mm256_mul_pd(_mm256_loadu_pd(p + j), b)));
  for (; j < m; ++j) p[j] = z[j] + beta * p[j];
}
#else
void LanePassPart(const LanePass::Part&, const double*, double*) {}
void StepAndPreconditionAvx2(double, const double*, const double*, const Eigen::Matrix3d*, int, double*, double*,
                             double*) {}
void DirectionAvx2(double, const double*, int, double*) {}
double DotEigenOrderAvx2(const double*, const double*, int) { return 0; }
#endif

// (a.array() * b.array()).sum() of two 3 x n matrices: in the lane mode (AVX2) with
// Eigen's own summation order (DotEigenOrderAvx2), else Eigen's expression.
double ColumnDot(bool lanes, const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  if (lanes && a.size() >= 8) return DotEigenOrderAvx2(a.data(), b.data(), static_cast<int>(a.size()));
  return (a.array() * b.array()).sum();
}

// A list of up to three columns (no allocation).
struct ColumnList {
  std::array<ColumnCg*, 3> k{};
  int size = 0;
  ColumnList() = default;
  ColumnList(std::initializer_list<ColumnCg*> l) {
    for (ColumnCg* c : l) push_back(c);
  }
  void push_back(ColumnCg* c) { k[size++] = c; }
  void clear() { size = 0; }
  bool empty() const { return size == 0; }
  ColumnCg* const* begin() const { return k.data(); }
  ColumnCg* const* end() const { return k.data() + size; }
};

// What SolveColumns shares with the other thread in the lane mode.
struct LaneShare {
  LanePass* pass = nullptr;
  int part = 0;
  SpinBarrier* sync = nullptr;                   // null: one thread
  const std::array<ColumnCg, 3>* all = nullptr;  // every column
  const std::vector<int>* pressing = nullptr;    // free nodes below the table top, in order
};

// CG on the given columns together: one pass over the springs applies A to every running
// column (y_c += S (u_c,a - u_c,b) spring by spring, the same arithmetic in the same order
// as Apply on one column), so that each column's iterates are those of its own solve,
// bit for bit, whichever columns share the pass. A column ends converged, at max_iter or
// at a negative curvature (failed); the solve's outcome is that of the columns in order
// up to the first failed one, as if they were solved one after the other, so a failed
// column abandons the columns after it (in any group: `first_failed` is shared) and the
// columns before it run to their own end.
//
// The pass is the plain one (Eigen, per spring and column; `lanes.pass` null) or the
// 4-lane one. With lanes and two threads, each thread runs SolveColumns on its own columns and
// its own part of the pass; the threads meet at three barriers an iteration: after the
// columns' states are set (then both see whether any column runs), after each thread has
// put its columns into their lanes, and after the pass (then each reads its columns' A u).
class ColumnSolve {
 public:
  ColumnSolve(const MsmModel& m, const std::vector<Eigen::Matrix3d>& springs_s, const LaneShare& lanes,
              const std::vector<Eigen::Matrix3d>& block_inverse, double table_ratio, double tol, int max_iter,
              ColumnList cols, std::atomic<int>& first_failed)
      : m_(m),
        springs_s_(springs_s),
        lanes_(lanes),
        block_inverse_(block_inverse),
        table_ratio_(table_ratio),
        tol_(tol),
        max_iter_(max_iter),
        cols_(cols),
        first_failed_(first_failed) {}

  // The start (r = b - A u) on a solve's first call, then up to `budget` iterations
  // (every thread of a two-thread solve runs the same number of passes).
  void Run(bool start, int budget) {
    if (start) Start();
    for (int i = 0; i < budget && SelectLive(); ++i) Iterate();
  }

 private:
  void Fail(const ColumnCg* k) {
    int cur = first_failed_.load();
    while (k->c < cur && !first_failed_.compare_exchange_weak(cur, k->c)) {
    }
  }
  void Sync() {
    if (lanes_.sync) lanes_.sync->Wait();
  }

  // y += / -= S (u_a - u_b) spring by spring, for every live column (y: r or q, u: u or p)
  void PlainPass(bool to_q) {
    for (int s = 0; s < m_.num_springs; ++s) {
      const int a = m_.spring_a[s], b = m_.spring_b[s];
      const bool fa = m_.kind[a] == NodeKind::kFree, fb = m_.kind[b] == NodeKind::kFree;
      if (!fa && !fb) continue;
      const Eigen::Matrix3d& S = springs_s_[s];
      for (ColumnCg* k : live_) {
        const Eigen::Matrix3Xd& u = to_q ? k->p : k->u;
        Eigen::Matrix3Xd& y = to_q ? k->q : k->r;
        const Eigen::Vector3d ua = fa ? Eigen::Vector3d(u.col(a)) : Eigen::Vector3d::Zero();
        const Eigen::Vector3d ub = fb ? Eigen::Vector3d(u.col(b)) : Eigen::Vector3d::Zero();
        const Eigen::Vector3d Sd = S * (ua - ub);
        if (fa) y.col(a) += Sd;
        if (fb) y.col(b) -= Sd;
      }
    }
  }

  // The running columns into their lanes (each thread: its part's nodes), the pass (y
  // from 0), A u out of the lanes (each thread: its own columns); lanes of columns that do
  // not run keep stale values, which no running column reads. y's lanes are zeroed as
  // they are read out (FillLanePass zeroes all at a solve's start), so the next pass
  // finds every running column's lane at 0 without a separate pass over y (0.7 MB at 7103
  // nodes, each CG iteration); the lanes of columns that stopped, and lane 3, are no
  // longer zeroed and are never read.
  void LaneApply(bool to_q) {
    LanePass& pass = *lanes_.pass;
    const LanePass::Part& part = pass.parts[lanes_.part];
    for (const ColumnCg& k : *lanes_.all) {
      if (!k.running) continue;
      const double* u = (to_q ? k.p : k.u).data();
      double* w = pass.w.data() + k.c;
      for (int i = part.begin; i < part.end; ++i) {
        w[12 * i] = u[3 * i];
        w[12 * i + 4] = u[3 * i + 1];
        w[12 * i + 8] = u[3 * i + 2];
      }
    }
    Sync();
    LanePassPart(part, pass.w.data(), pass.y.data());
    Sync();
    const int n = m_.num_nodes;
    for (ColumnCg* k : live_) {
      double* y = (to_q ? k->q : k->r).data();  // 3 x n (StartColumn)
      double* yy = pass.y.data() + k->c;
      for (int i = 0; i < n; ++i) {
        y[3 * i] = yy[12 * i];
        y[3 * i + 1] = yy[12 * i + 4];
        y[3 * i + 2] = yy[12 * i + 8];
        yy[12 * i] = yy[12 * i + 4] = yy[12 * i + 8] = 0.0;
      }
    }
  }

  // A u of every live column into r (to_q false: u) or q (to_q true: p)
  void ApplyLive(bool to_q) {
    if (lanes_.pass) {
      LaneApply(to_q);
    } else {
      for (ColumnCg* k : live_) (to_q ? k->q : k->r).setZero();  // 3 x n (StartColumn)
      PlainPass(to_q);
    }
    for (int i : *lanes_.pressing)
      for (ColumnCg* k : live_) (to_q ? k->q : k->r)(2, i) += table_ratio_ * (to_q ? k->p : k->u)(2, i);
  }

  // r = b - A u (A u is formed in r first); every column runs until its start is known
  void Start() {
    const int n = m_.num_nodes;
    live_ = cols_;
    for (ColumnCg* k : cols_) k->running = true;
    Sync();
    ApplyLive(false);
    for (ColumnCg* k : cols_) {
      k->r = k->b - k->r;
      for (int i = 0; i < n; ++i)
        if (m_.kind[i] != NodeKind::kFree) k->r.col(i).setZero();
      k->bnorm = std::max(k->b.norm(), 1e-300);
      Precondition(block_inverse_, k->r, k->z);
      k->p = k->z;
      k->rz = (k->r.array() * k->z.array()).sum();
      k->it = 0;
      k->res = k->r.norm() / k->bnorm;
      k->running = k->res > tol_ && max_iter_ > 0;
      if (k->res > tol_ && max_iter_ <= 0) Fail(k);
    }
  }

  // The columns that run this iteration (those after a failed one are abandoned); false
  // when the solve is over (with two threads: when no column of either thread runs).
  bool SelectLive() {
    live_.clear();
    const int failed = first_failed_.load();
    for (ColumnCg* k : cols_) {
      if (k->running && k->c > failed) {
        k->running = false;
        k->abandoned = true;
      }
      if (k->running) live_.push_back(k);
    }
    if (!lanes_.sync) return !live_.empty();
    Sync();  // both threads run the pass while any column runs
    bool any = false;
    for (const ColumnCg& k : *lanes_.all) any = any || k.running;
    return any;
  }

  // One CG iteration of the live columns.
  void Iterate() {
    ApplyLive(true);
    for (ColumnCg* k : live_) {
      const bool lanes = lanes_.pass != nullptr;
      const double pq = ColumnDot(lanes, k->p, k->q);
      if (!(pq > 0)) {  // negative curvature: A is not positive definite (a node not held)
        k->negative_curvature = true;
        k->running = false;
        Fail(k);
        continue;
      }
      const double alpha = k->rz / pq;
      if (lanes_.pass) {
        StepAndPreconditionAvx2(alpha, k->p.data(), k->q.data(), block_inverse_.data(), m_.num_nodes, k->u.data(),
                                k->r.data(), k->z.data());
      } else {
        k->u += alpha * k->p;
        k->r -= alpha * k->q;
        Precondition(block_inverse_, k->r, k->z);
      }
      const double rz_new = ColumnDot(lanes, k->r, k->z);
      const double beta = rz_new / k->rz;
      if (lanes_.pass) DirectionAvx2(beta, k->z.data(), static_cast<int>(k->p.size()), k->p.data());
      else k->p = k->z + beta * k->p;
      k->rz = rz_new;
      k->alpha[k->it] = alpha;  // (it < max_iter: sized by StartColumn)
      k->beta[k->it] = beta;
      // Eigen's norm() is sqrt(squaredNorm()), the same redux of r_j r_j
      k->res = (lanes ? std::sqrt(ColumnDot(true, k->r, k->r)) : k->r.norm()) / k->bnorm;
      ++k->it;
      k->running = k->it < max_iter_ && k->res > tol_;
      if (!k->running && k->res > tol_) Fail(k);
    }
  }

  const MsmModel& m_;
  const std::vector<Eigen::Matrix3d>& springs_s_;
  const LaneShare& lanes_;
  const std::vector<Eigen::Matrix3d>& block_inverse_;
  const double table_ratio_, tol_;
  const int max_iter_;
  const ColumnList cols_;
  std::atomic<int>& first_failed_;
  ColumnList live_;
};

void SolveColumns(const MsmModel& m, const std::vector<Eigen::Matrix3d>& springs_s,
                  const LaneShare& lanes, const std::vector<Eigen::Matrix3d>& block_inverse, double table_ratio,
                  double tol, int max_iter, ColumnList cols, std::atomic<int>& first_failed, bool start,
                  int budget) {
  ColumnSolve(m, springs_s, lanes, block_inverse, table_ratio, tol, max_iter, cols, first_failed).Run(start, budget);
}

}  // namespace

// The buffers of a solve (StaticGammaSolver::Workspace), sized by Reserve or the first
// solve of a model and reused: nothing is allocated and no thread started by later solves.
struct detail::CgWorkspace {
  std::vector<Eigen::Matrix3d> block_inverse, diag, springs_s;
  std::vector<int> pressing;  // free nodes below the table top (the table term), in index order
  std::array<ColumnCg, 3> cols;
  LanePass pass[2];  // the lane pass of one and of two threads (built on first use)
  WorkerPair worker;
  // The solve in flight (Begin / Continue): its state x (copied), its settings, whether
  // its start ran, and its first failed column; the compressed springs at x and the
  // smallest |d| / l0.
  Eigen::Matrix3Xd x;
  double tol = 0, table_ratio = 0;
  int max_iter = 0, threads = 1;
  bool plain = false;
  bool in_flight = false, started = false;
  int compressed = 0;
  double min_stretch = 0;
  std::atomic<int> first_failed{3};
};

StaticGammaSolver::Workspace::Workspace() = default;
StaticGammaSolver::Workspace::Workspace(const Workspace& o)
    : model(o.model), num_nodes(o.num_nodes), num_springs(o.num_springs) {}
StaticGammaSolver::Workspace& StaticGammaSolver::Workspace::operator=(const Workspace& o) {
  if (this != &o) {
    p.reset();
    model = o.model;
    num_nodes = o.num_nodes;
    num_springs = o.num_springs;
  }
  return *this;
}
StaticGammaSolver::Workspace::Workspace(Workspace&&) noexcept = default;
StaticGammaSolver::Workspace& StaticGammaSolver::Workspace::operator=(Workspace&&) noexcept = default;
StaticGammaSolver::Workspace::~Workspace() = default;

namespace {

// The solver's workspace for m: kept if it was made for m (same address, node and spring
// counts); otherwise made anew, and the warm start of another model dropped (a warm
// start of the wrong size is dropped too).
detail::CgWorkspace& WorkspaceFor(const MsmModel& m, StaticGammaSolver& solver) {
  StaticGammaSolver::Workspace& ws = solver.workspace;
  if (ws.model != &m || ws.num_nodes != m.num_nodes || ws.num_springs != m.num_springs) {
    if (ws.model) solver.has_solution = false;  // another model's (a solver's first model keeps a set warm start)
    ws.p.reset();
    ws.model = &m;
    ws.num_nodes = m.num_nodes;
    ws.num_springs = m.num_springs;
  }
  if (!solver.has_solution || solver.gamma.rows() != 9 || solver.gamma.cols() != m.num_nodes) {
    solver.has_solution = false;  // (also a moved-from solver's)
    solver.gamma = GammaField::Zero(9, m.num_nodes);
  }
  auto& w = ws.p;
  if (!w) {
    w = std::make_unique<detail::CgWorkspace>();
    w->diag.resize(m.num_nodes);
    w->springs_s.resize(m.num_springs);
    w->pressing.reserve(m.num_nodes);
  }
  return *w;
}

// The block-Jacobi preconditioner and P(S) (G3) of every spring at x (into the
// workspace), with the count of compressed springs and the smallest |d| / l0.
void Prepare(const MsmModel& m, const Eigen::Matrix3Xd& x, double table_ratio, detail::CgWorkspace& w) {
  const int n = m.num_nodes;
  w.block_inverse.assign(n, Eigen::Matrix3d::Zero());
  std::fill(w.diag.begin(), w.diag.end(), Eigen::Matrix3d::Zero());
  w.compressed = 0;
  w.min_stretch = std::numeric_limits<double>::infinity();
  for (int s = 0; s < m.num_springs; ++s) {
    const double stretch = (x.col(m.spring_b[s]) - x.col(m.spring_a[s])).norm() / m.rest_length[s];
    w.compressed += stretch < 1;
    w.min_stretch = std::min(w.min_stretch, stretch);
    w.springs_s[s] = detail::SpringS(m, x, s, true);
    const Eigen::Matrix3d& S = w.springs_s[s];
    w.diag[m.spring_a[s]] += S;
    w.diag[m.spring_b[s]] += S;
  }
  w.pressing.clear();
  if (m.table)
    for (int i = 0; i < n; ++i)
      if (m.kind[i] == NodeKind::kFree && m.table_z - x(2, i) > 0) w.pressing.push_back(i);
  for (int i : w.pressing) w.diag[i](2, 2) += table_ratio;
  for (int i = 0; i < n; ++i) {
    if (m.kind[i] != NodeKind::kFree) continue;
    const Eigen::Matrix3d inv = w.diag[i].inverse();
    w.block_inverse[i] = inv.allFinite() ? inv : Eigen::Matrix3d::Identity();
  }
}

// Column c's right-hand side -A_(free, m) e_c = S_im e_c on neighbours of m, and its
// start: the warm start on free nodes, 0 elsewhere. Sizes every buffer of the column
// (3 x n: a no-op after the first solve), so that ColumnSolve allocates nothing.
void StartColumn(const MsmModel& m, const StaticGammaSolver& solver, const detail::CgWorkspace& w, int c,
                 ColumnCg& col) {
  const int n = m.num_nodes, man = m.manipulated[0];
  col.c = c;
  col.rz = col.res = 0;
  col.bnorm = 1;
  col.it = 0;
  col.running = true;
  col.negative_curvature = col.abandoned = false;
  col.b.setZero(3, n);
  const Eigen::Vector3d e = Eigen::Vector3d::Unit(c);
  for (int s = 0; s < m.num_springs; ++s) {
    const int a = m.spring_a[s], bb = m.spring_b[s];
    if (a == man && m.kind[bb] == NodeKind::kFree) col.b.col(bb) += w.springs_s[s] * e;
    if (bb == man && m.kind[a] == NodeKind::kFree) col.b.col(a) += w.springs_s[s] * e;
  }
  col.alpha.resize(std::max(0, w.max_iter));
  col.beta.resize(std::max(0, w.max_iter));
  col.u.resize(3, n);
  col.r.resize(3, n);
  col.z.resize(3, n);
  col.p.resize(3, n);
  col.q.resize(3, n);
  for (int i = 0; i < n; ++i) col.u.col(i) = solver.gamma.col(i).segment<3>(3 * c);
  for (int i = 0; i < n; ++i)
    if (m.kind[i] != NodeKind::kFree) col.u.col(i).setZero();
}

// Everything SolveColumns needs, for the worker's half.
struct ColumnsJob {
  const MsmModel* m;
  detail::CgWorkspace* w;
  const LaneShare* share;  // [2]
  ColumnList cols[2];
  bool start;
  int budget;
};

void RunColumns(const ColumnsJob& j, int t) {
  SolveColumns(*j.m, j.w->springs_s, j.share[t], j.w->block_inverse, j.w->table_ratio, j.w->tol, j.w->max_iter,
               j.cols[t], j.w->first_failed, j.start, j.budget);
}

// The solve's outcome, as the columns one after the other would end: the solution is
// committed only if all three columns converge; the known values (fixed nodes 0, the
// manipulated node I) are set either way.
bool Commit(const MsmModel& m, const std::array<ColumnCg, 3>& cols, double tol, StaticGammaSolver& solver) {
  const int n = m.num_nodes, man = m.manipulated[0];
  bool ok = true;
  int worst_iter = 0;
  double worst_res = 0;
  double lambda_min = std::numeric_limits<double>::infinity();
  for (const ColumnCg& col : cols) {  // as the columns one after the other would end
    worst_iter = std::max(worst_iter, col.it);
    worst_res = std::max(worst_res, col.res);
    if (col.it > 0) lambda_min = std::min(lambda_min, SmallestRitzValue(col.alpha, col.beta, col.it));
    if (col.negative_curvature || col.res > tol) {
      ok = false;
      solver.last_negative_curvature = col.negative_curvature;
      break;
    }
  }
  if (ok)  // committed only if all three columns converge
    for (int c = 0; c < 3; ++c)
      for (int i = 0; i < n; ++i) solver.gamma.col(i).segment<3>(3 * c) = cols[c].u.col(i);
  // known values
  for (int i = 0; i < n; ++i)
    if (m.kind[i] == NodeKind::kFixed) solver.gamma.col(i).setZero();
  solver.gamma.col(man).setZero();
  solver.gamma(0, man) = solver.gamma(4, man) = solver.gamma(8, man) = 1.0;
  solver.last_iterations = worst_iter;
  solver.last_residual = worst_res;
  solver.last_lambda_min = std::isfinite(lambda_min) ? lambda_min : std::numeric_limits<double>::quiet_NaN();
  solver.last_ok = ok;
  solver.has_solution = solver.has_solution || ok;
  return ok;
}

// Whether the columns' outcome is known: every column converged, or one failed and all
// before it converged. It depends on each column's own iterations only (not on which
// columns shared a thread, nor on when a thread saw another's failure), so a solve
// spread over calls ends at the same call whatever the thread count.
bool Decided(const std::array<ColumnCg, 3>& cols, double tol) {
  for (const ColumnCg& col : cols) {
    if (col.negative_curvature || (!col.running && col.res > tol)) return true;  // failed
    if (col.running) return false;
  }
  return true;
}

// The solve in flight's operator at w.x: the preconditioner, P(S), the right-hand sides
// and the warm start; its start runs in its first chunk.
void BeginPass(const MsmModel& m, StaticGammaSolver& solver, detail::CgWorkspace& w) {
  Prepare(m, w.x, w.table_ratio, w);
  solver.last_negative_curvature = false;
  solver.last_compressed = w.compressed;
  solver.last_min_stretch = w.min_stretch;
  for (int c = 0; c < 3; ++c) StartColumn(m, solver, w, c, w.cols[c]);
  w.first_failed.store(3);
  w.started = false;
  if (!w.plain && CpuHasAvx2()) {
    LanePass& pass = w.pass[(w.threads >= 2 ? 2 : 1) - 1];
    if (pass.parts.empty()) pass = BuildLanePass(m, w.threads >= 2 ? 2 : 1);
    FillLanePass(w.springs_s, pass);
  }
}

// Up to `budget` iterations of the pass in flight (its start first, on its first chunk).
// The columns are independent: one thread solves {0, 1}, the second {2} (with lanes,
// the two also split the shared spring pass by nodes); or one thread all three. Each
// column's arithmetic is the same either way. BeginPass sized every buffer and built the
// lane pass, so nothing here allocates; the halves wait on each other at a barrier, so
// the job is noexcept (a throw terminates rather than leaving the other half waiting).
void RunChunk(const MsmModel& m, int budget, detail::CgWorkspace& w) {
  std::array<ColumnCg, 3>& cols = w.cols;
  const bool use_lanes = !w.plain && CpuHasAvx2();
  const int num_threads = w.threads >= 2 ? 2 : 1;
  SpinBarrier barrier;
  LaneShare share[2];
  for (int t = 0; t < 2; ++t) {
    share[t].pass = use_lanes ? &w.pass[num_threads - 1] : nullptr;
    share[t].part = t;
    share[t].sync = use_lanes && num_threads == 2 ? &barrier : nullptr;
    share[t].all = &cols;
    share[t].pressing = &w.pressing;
  }
  ColumnsJob job{&m, &w, share, {}, !w.started, budget};
  if (num_threads == 2) {
    job.cols[0] = {&cols[0], &cols[1]};
    job.cols[1] = {&cols[2]};
    const ColumnsJob* ctx = &job;
    w.worker.Run([ctx](int t) noexcept { RunColumns(*ctx, t); });
  } else {
    job.cols[0] = {&cols[0], &cols[1], &cols[2]};
    RunColumns(job, 0);
  }
  w.started = true;
}

void Begin(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol, int max_iter,
           int threads, bool plain) {
  if (m.manipulated.size() != 1) throw std::invalid_argument("SolveStaticGammaCg: expected one manipulated node");
  for (int s = 1; s < m.num_springs; ++s)
    if (m.spring_k.col(s) != m.spring_k.col(0))
      throw std::invalid_argument("SolveStaticGammaCg: springs must share one K (the LU oracle has no such limit)");
  detail::CgWorkspace& w = WorkspaceFor(m, solver);  // (and a zero start without a solution)
  w.x = x;  // (3 x n: no allocation after the first solve)
  w.tol = tol;
  w.max_iter = max_iter;
  w.threads = threads;
  w.plain = plain;
  w.table_ratio = m.table_stiffness / m.spring_k(2, 0);
  BeginPass(m, solver, w);
  w.in_flight = true;
}

// Runs the solve in flight for up to `budget` iterations (INT_MAX: to its end); true when
// it has ended (outcome committed).
bool Continue(const MsmModel& m, StaticGammaSolver& solver, int budget) {
  StaticGammaSolver::Workspace& ws = solver.workspace;
  if (!ws.p || !ws.p->in_flight || ws.model != &m) return true;
  detail::CgWorkspace& w = *ws.p;
  RunChunk(m, budget, w);
  if (!Decided(w.cols, w.tol)) return false;
  Commit(m, w.cols, w.tol, solver);
  w.in_flight = false;
  return true;
}

}  // namespace

void StaticGammaSolver::Reserve(const MsmModel& model, int threads) {
  detail::CgWorkspace& w = WorkspaceFor(model, *this);
  w.x.resize(3, model.num_nodes);
  if (threads >= 2) w.worker.Start();
}

bool StaticGammaSolver::solving() const { return workspace.p && workspace.p->in_flight; }

bool SolveStaticGammaCg(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol,
                        int max_iter, int threads) {
  Begin(m, x, solver, tol, max_iter, threads, false);
  Continue(m, solver, std::numeric_limits<int>::max());
  return solver.last_ok;
}

void BeginStaticGammaCg(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver, double tol,
                        int max_iter, int threads) {
  Begin(m, x, solver, tol, max_iter, threads, false);
}

bool ContinueStaticGammaCg(const MsmModel& m, StaticGammaSolver& solver, int iterations) {
  return Continue(m, solver, std::max(0, iterations));
}

bool detail::SolveStaticGammaCgPlain(const MsmModel& m, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                                     double tol, int max_iter, int threads) {
  Begin(m, x, solver, tol, max_iter, threads, true);
  Continue(m, solver, std::numeric_limits<int>::max());
  return solver.last_ok;
}

}  // namespace softservo

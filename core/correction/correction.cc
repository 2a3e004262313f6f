#include "core/correction/correction.h"

#include "core/util/two_threads.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <nanoflann.hpp>
#include <atomic>
#include <functional>
#include <stdexcept>

namespace softservo {
namespace {

// ---------------------------------------------------------------------------------------
// kd-tree over a 3 x n point matrix (nanoflann, single-threaded build)
// ---------------------------------------------------------------------------------------

struct PointMatrixAdaptor {
  const Eigen::Matrix3Xd* points = nullptr;
  size_t kdtree_get_point_count() const { return static_cast<size_t>(points->cols()); }
  double kdtree_get_pt(uint32_t i, size_t d) const { return (*points)(static_cast<Eigen::Index>(d), i); }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const { return false; }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PointMatrixAdaptor>,
                                                    PointMatrixAdaptor, 3, uint32_t>;

// Owns its points (so the tree's reference stays valid) and the tree.
class PointTree {
 public:
  // Copies the finite columns of `points` and builds the tree on them.
  void BuildFinite(const Eigen::Matrix3Xd& points) {
    points_.resize(3, points.cols());
    Eigen::Index n = 0;
    for (Eigen::Index j = 0; j < points.cols(); ++j)
      if (points.col(j).allFinite()) points_.col(n++) = points.col(j);
    points_.conservativeResize(3, n);
    Rebuild();
  }
  // Uses `points` as they are (all finite by construction).
  void Build(const Eigen::Matrix3Xd& points) {
    points_ = points;
    Rebuild();
  }
  const Eigen::Matrix3Xd& points() const { return points_; }
  Eigen::Index size() const { return points_.cols(); }
  // true: queries run KnnSearch below on the tree's nodes; false: nanoflann's own
  // knnSearch (the reference). Either way the same answers, bit for bit.
  void set_own_search(bool own) { own_search_ = own; }
  // true (with own_search): the tree built by OwnBuild below, the same tree as nanoflann's
  // buildIndex builds; false: nanoflann's build (the reference).
  void set_own_build(bool own) { own_build_ = own; }
  // Nearest point to q: its index and squared distance [m^2]. The tree must be non-empty.
  void Nearest(const Eigen::Vector3d& q, uint32_t& index, double& dist2) const {
    if (own_search_) KnnSearch<1>(q.data(), &index, &dist2);
    else tree_->knnSearch(q.data(), 1, &index, &dist2);
  }
  // The k nearest (k = 1 or 2) as tree_->knnSearch(q, k, ...) finds them; returns how many.
  size_t Knn(const Eigen::Vector3d& q, int k, uint32_t* index, double* dist2) const {
    if (!own_search_) return tree_->knnSearch(q.data(), k, index, dist2);
    return k == 1 ? KnnSearch<1>(q.data(), index, dist2) : KnnSearch<2>(q.data(), index, dist2);
  }

  // The answer of one earlier query of the same slot (a source point's index): where it
  // was asked, its nearest point and the distances to the nearest and the second nearest.
  struct Slot {
    uint64_t build = 0;  // the tree's build it belongs to (0: none)
    double q[3] = {0, 0, 0};
    uint32_t index = 0;
    double first = 0, second = 0;  // [m] |q - nearest|, |q - second nearest| (+inf: none)
  };

  // Nearest with the same answer, bit for bit, as Nearest(q), re-using `slot` when that
  // answer is certain. The triangle inequality: if q moved by delta from the slot's query,
  // the slot's nearest p is within first + delta of q and every other point at least
  // second - delta away; second - delta > first + delta + margin makes p q's unique
  // nearest point, by a margin far above the rounding of nanoflann's pruning bounds
  // (relative ~1e-16), so nanoflann's search would find p too (an exact tie, or a gap
  // within the margin, goes to the search: its traversal order decides ties). dist2 is
  // then computed as nanoflann's L2_Simple_Adaptor::evalMetric does (0 + d0^2 + d1^2 +
  // d2^2 in that order). Otherwise a 2-nearest search: its first is the 1-nearest answer
  // when the two are apart by the margin (the same argument), else the 1-nearest search
  // answers and the slot is left empty. Returns true if the slot answered.
  bool NearestReusing(const Eigen::Vector3d& q, Slot& slot, uint32_t& index, double& dist2) const {
    if (slot.build == build_) {
      const double d0 = q[0] - slot.q[0], d1 = q[1] - slot.q[1], d2 = q[2] - slot.q[2];
      const double delta = std::sqrt(d0 * d0 + d1 * d1 + d2 * d2);
      if (slot.second - slot.first > 2 * delta + Margin(slot.second)) {  // false on NaN
        index = slot.index;
        dist2 = Dist2(q, index);
        return true;
      }
    }
    uint32_t idx[2];
    double dd[2];
    const size_t found = Knn(q, 2, idx, dd);
    slot.build = 0;
    const double first = std::sqrt(dd[0]);
    const double second = found >= 2 ? std::sqrt(dd[1]) : std::numeric_limits<double>::infinity();
    if (found >= 1 && second - first > Margin(second)) {
      index = idx[0];
      dist2 = dd[0];
      slot.build = build_;
      slot.q[0] = q[0], slot.q[1] = q[1], slot.q[2] = q[2];
      slot.index = index;
      slot.first = first;
      slot.second = second;
      return false;
    }
    Nearest(q, index, dist2);
    return false;
  }

 private:
  // [m] the certainty margin of NearestReusing: 1e-12 m + 1e-9 of the distance, far above
  // the rounding of distances of O(1e-3) m (~1e-19 m) and far below any gap that matters
  static double Margin(double second) { return 1e-12 + 1e-9 * second; }
  double Dist2(const Eigen::Vector3d& q, uint32_t i) const {
    double r = 0;
    for (int d = 0; d < 3; ++d) {
      const double diff = q[d] - points_(d, i);
      r += diff * diff;
    }
    return r;
  }
  void Rebuild() {
    build_ = ++builds_;
    if (own_search_ && own_build_) {
      tree_.reset();
      OwnBuild();
      return;
    }
    adaptor_.points = &points_;
    tree_ = std::make_unique<KdTree>(3, adaptor_, nanoflann::KDTreeSingleIndexAdaptorParams(kLeafMaxSize));
    if (own_search_) CopyNanoflannTree();
  }

 public:
  // The tree as built, for tests: the index order, then per node in pre-order (root first;
  // a node's first child follows it) a leaf's (-1, left, right) or an inner node's
  // (divfeat, divlow, divhigh, index of its second child), then the root box (low, high
  // per dimension). The same numbers for nanoflann's tree and the own build.
  std::vector<double> Describe() const {
    std::vector<double> out;
    if (tree_) {  // nanoflann's own nodes
      for (uint32_t i : tree_->vAcc) out.push_back(i);
      if (tree_->vAcc.empty()) return out;
      size_t count = 0;
      std::function<void(const KdTree::Node*)> walk = [&](const KdTree::Node* node) {
        ++count;
        if (node->child1 == nullptr && node->child2 == nullptr) {
          out.insert(out.end(), {-1.0, double(node->node_type.lr.left), double(node->node_type.lr.right)});
          return;
        }
        out.insert(out.end(), {double(node->node_type.sub.divfeat), node->node_type.sub.divlow,
                               node->node_type.sub.divhigh, 0.0});
        const size_t slot = out.size() - 1;
        walk(node->child1);
        out[slot] = double(count);
        walk(node->child2);
      };
      walk(tree_->root_node);
      for (int d = 0; d < 3; ++d) out.insert(out.end(), {tree_->root_bbox[d].low, tree_->root_bbox[d].high});
      return out;
    }
    for (const Pt& p : pts_) out.push_back(p.index);
    for (const OwnNode& node : nodes_) {
      if (node.child2 < 0) out.insert(out.end(), {-1.0, double(node.left), double(node.right)});
      else out.insert(out.end(), {double(node.divfeat), node.divlow, node.divhigh, double(node.child2)});
    }
    if (!nodes_.empty())
      for (int d = 0; d < 3; ++d) out.insert(out.end(), {root_bbox_[d].low, root_bbox_[d].high});
    return out;
  }

 private:
  // The own tree: nodes in pre-order (root first, a node's first child right after it),
  // the points in the tree's index order (a leaf's points are pts_[left, right)) with
  // their indices, the root's bounding box.
  struct Interval {
    double low, high;
  };
  struct OwnNode {
    int32_t child2 = -1;  // -1: a leaf of points [left, right); else the first child is this + 1
    int32_t divfeat = 0;
    uint32_t left = 0, right = 0;
    double divlow = 0, divhigh = 0;
  };
  struct Pt {
    double c[3];
    uint32_t index;
  };
  static constexpr size_t kLeafMaxSize = 10;

  // nanoflann's tree (built by its buildIndex) as own nodes, for the own search on it
  void CopyNanoflannTree() {
    nodes_.clear();
    const size_t n = tree_->vAcc.size();
    pts_.resize(n);
    for (size_t k = 0; k < n; ++k) {
      const uint32_t i = tree_->vAcc[k];
      pts_[k] = {{points_(0, i), points_(1, i), points_(2, i)}, i};
    }
    if (n == 0) return;
    for (int d = 0; d < 3; ++d) root_bbox_[d] = {tree_->root_bbox[d].low, tree_->root_bbox[d].high};
    std::function<void(const KdTree::Node*)> copy = [&](const KdTree::Node* node) {
      const size_t at = nodes_.size();
      nodes_.emplace_back();
      if (node->child1 == nullptr && node->child2 == nullptr) {
        nodes_[at].left = static_cast<uint32_t>(node->node_type.lr.left);
        nodes_[at].right = static_cast<uint32_t>(node->node_type.lr.right);
        return;
      }
      nodes_[at].divfeat = static_cast<int32_t>(node->node_type.sub.divfeat);
      nodes_[at].divlow = node->node_type.sub.divlow;
      nodes_[at].divhigh = node->node_type.sub.divhigh;
      copy(node->child1);
      nodes_[at].child2 = static_cast<int32_t>(nodes_.size());
      copy(node->child2);
    };
    copy(tree_->root_node);
  }

  // nanoflann 1.4.2's KDTreeSingleIndexAdaptor::buildIndex (init_vind,
  // computeBoundingBox, divideTree, middleSplit_, planeSplit, computeMinMax; leaf size
  // kLeafMaxSize) with the same comparisons in the same order, so the same tree: the same
  // index order (vAcc), splits, leaves and root box (tests/core/correction_test.cc holds
  // the two to the same numbers). Cheaper to run: each point's coordinates travel with its
  // index (read in a row, not through vAcc and the adaptor), the cut dimension's min and
  // max, which middleSplit_ computes twice over the same range, are computed once (the
  // same values), and the nodes go into a reused array instead of a new pool.
  void OwnBuild() {
    const size_t n = static_cast<size_t>(points_.cols());
    pts_.resize(n);
    for (size_t k = 0; k < n; ++k) {
      const Eigen::Index j = static_cast<Eigen::Index>(k);
      pts_[k] = {{points_(0, j), points_(1, j), points_(2, j)}, static_cast<uint32_t>(k)};
    }
    nodes_.clear();
    if (n == 0) return;
    for (int d = 0; d < 3; ++d) root_bbox_[d].low = root_bbox_[d].high = pts_[0].c[d];  // computeBoundingBox
    for (size_t k = 1; k < n; ++k) {
      for (int d = 0; d < 3; ++d) {
        const double v = pts_[k].c[d];
        if (v < root_bbox_[d].low) root_bbox_[d].low = v;
        if (v > root_bbox_[d].high) root_bbox_[d].high = v;
      }
    }
    DivideTree(0, n, root_bbox_);  // which, as nanoflann's, leaves the points' tight box in it
  }
  void MinMax(size_t ind, size_t count, int d, double& lo, double& hi) const {  // computeMinMax
    const Pt* p = &pts_[ind];
    lo = hi = p[0].c[d];
    for (size_t i = 1; i < count; ++i) {
      const double v = p[i].c[d];
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  void PlaneSplit(size_t ind, size_t count, int cutfeat, double cutval, size_t& lim1, size_t& lim2) {
    Pt* p = &pts_[ind];
    size_t left = 0, right = count - 1;
    for (;;) {
      while (left <= right && p[left].c[cutfeat] < cutval) ++left;
      while (right && left <= right && p[right].c[cutfeat] >= cutval) --right;
      if (left > right || !right) break;
      std::swap(p[left], p[right]);
      ++left;
      --right;
    }
    lim1 = left;
    right = count - 1;
    for (;;) {
      while (left <= right && p[left].c[cutfeat] <= cutval) ++left;
      while (right && left <= right && p[right].c[cutfeat] > cutval) --right;
      if (left > right || !right) break;
      std::swap(p[left], p[right]);
      ++left;
      --right;
    }
    lim2 = left;
  }
  void MiddleSplit(size_t ind, size_t count, size_t& index, int& cutfeat, double& cutval,
                   const std::array<Interval, 3>& bbox) {
    const double EPS = 0.00001;
    double max_span = bbox[0].high - bbox[0].low;
    for (int i = 1; i < 3; ++i) {
      const double span = bbox[i].high - bbox[i].low;
      if (span > max_span) max_span = span;
    }
    double max_spread = -1;
    cutfeat = 0;
    double lo[3], hi[3];
    bool have[3] = {false, false, false};
    for (int i = 0; i < 3; ++i) {
      const double span = bbox[i].high - bbox[i].low;
      if (span > (1 - EPS) * max_span) {
        MinMax(ind, count, i, lo[i], hi[i]);
        have[i] = true;
        const double spread = hi[i] - lo[i];
        if (spread > max_spread) {
          cutfeat = i;
          max_spread = spread;
        }
      }
    }
    const double split_val = (bbox[cutfeat].low + bbox[cutfeat].high) / 2;
    if (!have[cutfeat]) MinMax(ind, count, cutfeat, lo[cutfeat], hi[cutfeat]);
    const double min_elem = lo[cutfeat], max_elem = hi[cutfeat];
    if (split_val < min_elem) cutval = min_elem;
    else if (split_val > max_elem) cutval = max_elem;
    else cutval = split_val;
    size_t lim1, lim2;
    PlaneSplit(ind, count, cutfeat, cutval, lim1, lim2);
    if (lim1 > count / 2) index = lim1;
    else if (lim2 < count / 2) index = lim2;
    else index = count / 2;
  }
  void DivideTree(size_t left, size_t right, std::array<Interval, 3>& bbox) {  // divideTree
    const size_t at = nodes_.size();
    nodes_.emplace_back();
    if (right - left <= kLeafMaxSize) {
      nodes_[at].left = static_cast<uint32_t>(left);
      nodes_[at].right = static_cast<uint32_t>(right);
      for (int i = 0; i < 3; ++i) bbox[i].low = bbox[i].high = pts_[left].c[i];
      for (size_t k = left + 1; k < right; ++k) {
        for (int i = 0; i < 3; ++i) {
          const double v = pts_[k].c[i];
          if (bbox[i].low > v) bbox[i].low = v;
          if (bbox[i].high < v) bbox[i].high = v;
        }
      }
      return;
    }
    size_t idx;
    int cutfeat;
    double cutval;
    MiddleSplit(left, right - left, idx, cutfeat, cutval, bbox);
    std::array<Interval, 3> left_bbox = bbox;
    left_bbox[cutfeat].high = cutval;
    DivideTree(left, left + idx, left_bbox);
    const int32_t second = static_cast<int32_t>(nodes_.size());
    std::array<Interval, 3> right_bbox = bbox;
    right_bbox[cutfeat].low = cutval;
    DivideTree(left + idx, right, right_bbox);
    OwnNode& node = nodes_[at];
    node.divfeat = cutfeat;
    node.child2 = second;
    node.divlow = left_bbox[cutfeat].high;
    node.divhigh = right_bbox[cutfeat].low;
    for (int i = 0; i < 3; ++i) {
      bbox[i].low = std::min(left_bbox[i].low, right_bbox[i].low);
      bbox[i].high = std::max(left_bbox[i].high, right_bbox[i].high);
    }
  }

  // nanoflann's KDTreeSingleIndexAdaptor::knnSearch(q, K, ...) (nanoflann 1.4.2:
  // findNeighbors, computeInitialDistances, searchLevel, KNNResultSet with eps = 0) on the
  // same tree (the own build's, or nanoflann's copied into nodes_), its operations in the
  // same order with the same arithmetic, so the same answers bit for bit, ties included
  // (tests/core/correction_test.cc holds the two to the same bits): only cheaper to run,
  // the leaf's points read in a row from pts_ instead of through vAcc and the adaptor,
  // and the result set without its loop.
  template <int K>
  struct Knn_ {
    double d[K];
    uint32_t i[K];
    int count = 0;
    Knn_() { d[K - 1] = std::numeric_limits<double>::max(); }  // KNNResultSet::init
    double worst() const { return d[K - 1]; }
    void Add(double dist, uint32_t index) {  // KNNResultSet::addPoint (no FIRST_MATCH)
      int at = count;
      for (; at > 0; --at) {
        if (d[at - 1] > dist) {
          if (at < K) d[at] = d[at - 1], i[at] = i[at - 1];
        } else {
          break;
        }
      }
      if (at < K) d[at] = dist, i[at] = index;
      if (count < K) ++count;
    }
  };
  template <int K>
  void SearchLevel(Knn_<K>& result, const double* q, const OwnNode* node, double mindistsq,
                   std::array<double, 3>& dists) const {
    if (node->child2 < 0) {
      const double worst = result.worst();
      const size_t right = node->right;
      for (size_t k = node->left; k < right; ++k) {
        const double* p = pts_[k].c;
        double dist = 0;  // L2_Simple_Adaptor::evalMetric
        for (int d = 0; d < 3; ++d) {
          const double diff = q[d] - p[d];
          dist += diff * diff;
        }
        if (dist < worst) result.Add(dist, pts_[k].index);
      }
      return;
    }
    const int idx = node->divfeat;
    const double val = q[idx];
    const double diff1 = val - node->divlow;
    const double diff2 = val - node->divhigh;
    const OwnNode* best;
    const OwnNode* other;
    double cut_dist;
    if ((diff1 + diff2) < 0) {
      best = node + 1;
      other = &nodes_[node->child2];
      cut_dist = (val - node->divhigh) * (val - node->divhigh);
    } else {
      best = &nodes_[node->child2];
      other = node + 1;
      cut_dist = (val - node->divlow) * (val - node->divlow);
    }
    SearchLevel(result, q, best, mindistsq, dists);
    const double dst = dists[idx];
    mindistsq = mindistsq + cut_dist - dst;
    dists[idx] = cut_dist;
    if (mindistsq * 1.0f <= result.worst()) SearchLevel(result, q, other, mindistsq, dists);  // epsError = 1 + 0
    dists[idx] = dst;
  }
  template <int K>
  size_t KnnSearch(const double* q, uint32_t* index, double* dist2) const {
    if (nodes_.empty()) return 0;
    std::array<double, 3> dists = {0, 0, 0};
    double distsq = 0;  // computeInitialDistances
    for (int d = 0; d < 3; ++d) {
      if (q[d] < root_bbox_[d].low) {
        dists[d] = (q[d] - root_bbox_[d].low) * (q[d] - root_bbox_[d].low);
        distsq += dists[d];
      }
      if (q[d] > root_bbox_[d].high) {
        dists[d] = (q[d] - root_bbox_[d].high) * (q[d] - root_bbox_[d].high);
        distsq += dists[d];
      }
    }
    Knn_<K> result;
    SearchLevel(result, q, &nodes_[0], distsq, dists);
    for (int k = 0; k < result.count; ++k) index[k] = result.i[k], dist2[k] = result.d[k];
    return static_cast<size_t>(result.count);
  }

  Eigen::Matrix3Xd points_;
  // the own search's tree (own_search_): the own build's, or nanoflann's copied
  std::vector<OwnNode> nodes_;
  std::vector<Pt> pts_;
  std::array<Interval, 3> root_bbox_{};
  bool own_search_ = false;
  bool own_build_ = false;
  PointMatrixAdaptor adaptor_;
  std::unique_ptr<KdTree> tree_;
  uint64_t build_ = 0;
  static inline std::atomic<uint64_t> builds_{0};  // every tree's build has its own number
};

// fn(begin, end) over [0, n): on this thread, or in two halves, the second on `pair`.
void SplitQueries(WorkerPair* pair, Eigen::Index n, const std::function<void(Eigen::Index, Eigen::Index)>& fn) {
  if (!pair || n < 256) {
    fn(0, n);
    return;
  }
  const Eigen::Index mid = n / 2;
  pair->Run([&](int half) { half == 0 ? fn(0, mid) : fn(mid, n); });
}

// Rotation angle of R [rad], accurate near 0 (atan2 of sin and cos, not acos).
double RotationAngle(const Eigen::Matrix3d& R) {
  const Eigen::Vector3d s(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  return std::atan2(0.5 * s.norm(), 0.5 * (R.trace() - 1.0));
}

struct IcpScratch {
  Eigen::Matrix3Xd src, dst;      // kept pairs (3 x capacity)
  std::vector<uint32_t> nearest;  // per source point
  std::vector<double> dist2;      // per source point [m^2]
  std::vector<double> sorted;     // for the median
  // per source point, its last query of the target tree (PointTree::NearestReusing), when
  // CorrectionParams::reuse_nearest; empty: every query searches the tree
  std::vector<PointTree::Slot> slots;
  std::atomic<int64_t> reused{0};  // queries the slots answered
};

// Nearest of source point i (query q) on `tree`: through s.slots[i] when there are slots.
inline bool SourceNearest(const PointTree& tree, IcpScratch& s, Eigen::Index i, const Eigen::Vector3d& q) {
  if (s.slots.empty()) {
    tree.Nearest(q, s.nearest[i], s.dist2[i]);
    return false;
  }
  return tree.NearestReusing(q, s.slots[i], s.nearest[i], s.dist2[i]);
}

IcpResult RigidIcpOnTree(const Eigen::Matrix3Xd& source, const PointTree& target, const IcpParams& p,
                         IcpScratch& s, WorkerPair* pair) {
  IcpResult r;
  r.T = p.initial;
  const Eigen::Index n = source.cols();
  if (target.size() == 0) {
    r.reason = "ICP: no finite target point";
    return r;
  }
  s.src.resize(3, n);
  s.dst.resize(3, n);
  s.nearest.resize(n);
  s.dist2.resize(n);
  const double max2 = p.max_correspondence_distance > 0
                          ? p.max_correspondence_distance * p.max_correspondence_distance
                          : std::numeric_limits<double>::infinity();
  Eigen::Index kept = 0;
  for (int it = 0; it < p.max_iterations; ++it) {
    // correspondences under the current T
    SplitQueries(pair, n, [&](Eigen::Index begin, Eigen::Index end) {
      int64_t reused = 0;
      for (Eigen::Index i = begin; i < end; ++i) reused += SourceNearest(target, s, i, r.T * source.col(i));
      s.reused += reused;
    });
    double limit2 = max2;
    if (p.median_factor > 0) {
      s.sorted.clear();
      for (Eigen::Index i = 0; i < n; ++i)
        if (s.dist2[i] <= max2) s.sorted.push_back(s.dist2[i]);
      if (!s.sorted.empty()) {
        auto mid = s.sorted.begin() + s.sorted.size() / 2;
        std::nth_element(s.sorted.begin(), mid, s.sorted.end());
        // squared distances: (f median)^2 = f^2 median(d^2)
        limit2 = std::min(limit2, p.median_factor * p.median_factor * *mid);
      }
    }
    kept = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (s.dist2[i] > limit2) continue;
      s.src.col(kept) = source.col(i);
      s.dst.col(kept) = target.points().col(s.nearest[i]);
      ++kept;
    }
    r.num_correspondences = static_cast<int>(kept);
    if (kept < std::max(3, p.min_correspondences)) {
      r.reason = "ICP: " + std::to_string(kept) + " correspondences within the rejection distance at iteration " +
                 std::to_string(it + 1) + ", need at least " + std::to_string(std::max(3, p.min_correspondences));
      break;
    }
    // T from the original source points onto their pairs (Umeyama, no scaling)
    const Eigen::Matrix4d m = Eigen::umeyama(s.src.leftCols(kept), s.dst.leftCols(kept), false);
    if (!m.allFinite()) {
      r.reason = "ICP: non-finite Umeyama solution at iteration " + std::to_string(it + 1);
      break;
    }
    Eigen::Isometry3d next = Eigen::Isometry3d::Identity();
    next.linear() = m.topLeftCorner<3, 3>();
    next.translation() = m.topRightCorner<3, 1>();
    const Eigen::Isometry3d increment = next * r.T.inverse();
    r.T = next;
    r.iterations = it + 1;
    if (increment.translation().norm() < p.translation_tolerance &&
        RotationAngle(increment.linear()) < p.rotation_tolerance) {
      r.converged = true;
      break;
    }
  }
  if (!r.converged && r.reason.empty())
    r.reason = "ICP: increment still above tolerance after " + std::to_string(p.max_iterations) + " iterations";
  // RMS of the last pairs under the final T
  double sum2 = 0;
  for (Eigen::Index k = 0; k < kept; ++k) sum2 += (r.T * s.src.col(k) - s.dst.col(k)).squaredNorm();
  r.rms = kept > 0 ? std::sqrt(sum2 / kept) : 0.0;
  return r;
}

// The correspondences of TwoWayCorrespondences on a tree already built over the cloud.
void TwoWayOnTree(const Eigen::Matrix3Xd& model, const PointTree& cloud, double max_distance, double w,
                  PointTree& model_tree, Eigen::Matrix3Xd& b_sum, std::vector<int32_t>& b_count,
                  std::vector<int32_t>& kept, Eigen::Matrix3Xd& p_hat, IcpScratch& q, WorkerPair* pair) {
  if (!(w >= 0 && w <= 1))
    throw std::invalid_argument("TwoWayCorrespondences: cloud_to_model_weight must be in [0, 1], got " +
                                std::to_string(w));
  const Eigen::Index n = model.cols();
  kept.clear();
  p_hat.resize(3, n);
  if (n == 0 || cloud.size() == 0) {
    p_hat.resize(3, 0);
    return;
  }
  const double max2 =
      max_distance > 0 ? max_distance * max_distance : std::numeric_limits<double>::infinity();
  // (b) cloud -> model: every cloud point votes for its nearest node (j ascending)
  model_tree.Build(model);
  b_sum.setZero(3, n);
  b_count.assign(n, 0);
  const Eigen::Index m = cloud.size();
  q.nearest.resize(std::max(m, n));
  q.dist2.resize(std::max(m, n));
  SplitQueries(pair, m, [&](Eigen::Index begin, Eigen::Index end) {
    for (Eigen::Index j = begin; j < end; ++j) model_tree.Nearest(cloud.points().col(j), q.nearest[j], q.dist2[j]);
  });
  for (Eigen::Index j = 0; j < m; ++j) {
    const uint32_t i = q.nearest[j];
    if (q.dist2[j] > max2) continue;
    b_sum.col(i) += cloud.points().col(j);
    ++b_count[i];
  }
  // (a) model -> cloud, and the trade-off
  SplitQueries(pair, n, [&](Eigen::Index begin, Eigen::Index end) {
    int64_t reused = 0;
    for (Eigen::Index i = begin; i < end; ++i) reused += SourceNearest(cloud, q, i, model.col(i));
    q.reused += reused;
  });
  for (Eigen::Index i = 0; i < n; ++i) {
    const uint32_t j = q.nearest[i];
    if (q.dist2[i] > max2) continue;
    const Eigen::Vector3d a = cloud.points().col(j);
    Eigen::Vector3d target = a;
    if (b_count[i] > 0) target = (1.0 - w) * a + w * (b_sum.col(i) / b_count[i]);
    p_hat.col(static_cast<Eigen::Index>(kept.size())) = target;
    kept.push_back(static_cast<int32_t>(i));
  }
  p_hat.conservativeResize(3, static_cast<Eigen::Index>(kept.size()));
}

}  // namespace

struct CorrectionWorkspace::Impl {
  // visibility
  Eigen::Matrix3Xd x_cam;       // [m] node positions in the camera frame (3 x num_nodes)
  Eigen::Matrix3Xd normal;      // area-weighted vertex normals, world (3 x num_nodes)
  Eigen::Matrix2Xd uv;          // reduced-image coordinates (2 x num_nodes)
  std::vector<double> zbuf;     // [m] depth at the pixel centres (W x H), +inf = empty
  std::vector<int32_t> winner;  // boundary triangle nearest at each pixel centre (W x H), -1 = empty
  std::vector<int32_t> visible;
  // ICP and correspondences
  PointTree cloud_tree, model_tree;
  IcpScratch icp;
  Eigen::Matrix3Xd source, aligned, b_sum, p_hat;
  std::vector<int32_t> b_count, kept;
  std::unique_ptr<WorkerPair> pair;  // the second query thread (CorrectionParams::threads >= 2)
  // tracking: the last accepted frame's ICP transform (CorrectionParams::warm_start)
  bool has_last_icp = false;
  Eigen::Isometry3d last_icp = Eigen::Isometry3d::Identity();
};

CorrectionWorkspace::CorrectionWorkspace() : impl(std::make_unique<Impl>()) {}
CorrectionWorkspace::~CorrectionWorkspace() = default;

namespace {

// VisibleSurfaceNodes into ws.visible.
void ComputeVisibility(const TetMesh& mesh, const Eigen::Matrix3Xd& x, const Eigen::Isometry3d& T_world_cam,
                       const CameraIntrinsics& K, double depth_tolerance, int downsample, double min_facing_cos,
                       CorrectionWorkspace::Impl& ws) {
  if (x.cols() != mesh.num_nodes())
    throw std::invalid_argument("VisibleSurfaceNodes: x has " + std::to_string(x.cols()) +
                                " columns, the mesh has " + std::to_string(mesh.num_nodes()) + " nodes");
  if (downsample < 1)
    throw std::invalid_argument("VisibleSurfaceNodes: downsample must be >= 1, got " + std::to_string(downsample));
  const int W = K.width / downsample, H = K.height / downsample;
  if (W < 1 || H < 1)
    throw std::invalid_argument("VisibleSurfaceNodes: reduced image " + std::to_string(W) + " x " +
                                std::to_string(H) + " is empty (image " + std::to_string(K.width) + " x " +
                                std::to_string(K.height) + ", downsample " + std::to_string(downsample) + ")");
  // intrinsics of the reduced grid: reduced pixel j covers full pixels [j ds, (j+1) ds),
  // its centre is at full-resolution u = j ds + (ds - 1)/2, so u' = (u + 1/2)/ds - 1/2
  const double ds = downsample;
  const double fx = K.fx / ds, fy = K.fy / ds;
  const double cx = (K.cx + 0.5) / ds - 0.5, cy = (K.cy + 0.5) / ds - 0.5;
  const Eigen::Isometry3d T_cam_world = T_world_cam.inverse();
  const int n = mesh.num_nodes();

  // camera coordinates and projections of every node
  ws.x_cam.resize(3, n);
  ws.uv.resize(2, n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d pc = T_cam_world * x.col(i);
    ws.x_cam.col(i) = pc;
    ws.uv.col(i) = Eigen::Vector2d(fx * pc.x() / pc.z() + cx, fy * pc.y() / pc.z() + cy);
  }

  // z-buffer of the boundary triangles: 1/z is affine in the image for a planar
  // triangle, so it is interpolated with the screen-space barycentric weights; each
  // pixel keeps its nearest depth and the triangle that gave it
  ws.zbuf.assign(static_cast<size_t>(W) * H, std::numeric_limits<double>::infinity());
  ws.winner.assign(static_cast<size_t>(W) * H, -1);
  const int num_tris = static_cast<int>(mesh.boundary_triangles.size());
  for (int t = 0; t < num_tris; ++t) {
    const auto& tri = mesh.boundary_triangles[t];
    const int a = tri[0], b = tri[1], c = tri[2];
    const double za = ws.x_cam(2, a), zb = ws.x_cam(2, b), zc = ws.x_cam(2, c);
    if (!(za > K.z_near && zb > K.z_near && zc > K.z_near)) continue;  // no clipping: skipped
    const Eigen::Vector2d pa = ws.uv.col(a), pb = ws.uv.col(b), pc = ws.uv.col(c);
    const double area = (pb.x() - pa.x()) * (pc.y() - pa.y()) - (pb.y() - pa.y()) * (pc.x() - pa.x());
    if (!(std::abs(area) > 1e-12)) continue;  // edge-on (or non-finite)
    const int u0 = std::max(0, static_cast<int>(std::ceil(std::min({pa.x(), pb.x(), pc.x()}))));
    const int u1 = std::min(W - 1, static_cast<int>(std::floor(std::max({pa.x(), pb.x(), pc.x()}))));
    const int v0 = std::max(0, static_cast<int>(std::ceil(std::min({pa.y(), pb.y(), pc.y()}))));
    const int v1 = std::min(H - 1, static_cast<int>(std::floor(std::max({pa.y(), pb.y(), pc.y()}))));
    const double inv_area = 1.0 / area;
    const double iza = 1.0 / za, izb = 1.0 / zb, izc = 1.0 / zc;
    for (int v = v0; v <= v1; ++v) {
      for (int u = u0; u <= u1; ++u) {
        // barycentric weights of the pixel centre (u, v); tiny negative slack so that
        // pixel centres on shared edges are covered by at least one triangle
        const double wa = ((pb.x() - u) * (pc.y() - v) - (pb.y() - v) * (pc.x() - u)) * inv_area;
        const double wb = ((pc.x() - u) * (pa.y() - v) - (pc.y() - v) * (pa.x() - u)) * inv_area;
        const double wc = 1.0 - wa - wb;
        if (wa < -1e-9 || wb < -1e-9 || wc < -1e-9) continue;
        const double z = 1.0 / (wa * iza + wb * izb + wc * izc);
        const size_t cell = static_cast<size_t>(v) * W + u;
        if (z < ws.zbuf[cell]) ws.zbuf[cell] = z, ws.winner[cell] = t;  // ties: lower index kept
      }
    }
  }

  // area-weighted vertex normals (outward: boundary triangles are outward-oriented)
  const bool test_normal = min_facing_cos > -1.0;
  if (test_normal) {
    ws.normal.setZero(3, n);
    for (const auto& tri : mesh.boundary_triangles) {
      const Eigen::Vector3d nt = (x.col(tri[1]) - x.col(tri[0])).cross(x.col(tri[2]) - x.col(tri[0]));
      for (int k = 0; k < 3; ++k) ws.normal.col(tri[k]) += nt;
    }
  }
  const Eigen::Vector3d camera_centre = T_world_cam.translation();

  // The depth test of a node. Comparing its depth with the z-buffer at the nearest
  // pixel centre is off by (offset to the centre) x (surface slope), up to ~0.7 pixel
  // x tan(slope), and a node just inside an occluding edge can round to an empty pixel.
  // Instead, the node's own ray r (camera centre -> node, scaled to depth 1) is
  // intersected with the plane of the triangle that won each of the (up to) 4 pixel
  // centres around its projection: with n the plane normal and q a corner (camera
  // frame), the ray meets the plane at depth z_t = (n . q) / (n . r). The node is hidden
  // if some 0 < z_t < z_node - depth_tolerance. On the node's own smooth surface the
  // neighbouring planes pass within the curvature gap (~ pixel^2 / 2R) of the node; a
  // nearer part of the model in front of the node is seen at one of the 4 centres. A
  // plane crossed outside its triangle can hide a node within about one reduced pixel
  // of an occluding edge (conservative).
  ws.visible.clear();
  for (const int32_t i : mesh.boundary_nodes) {
    const double z = ws.x_cam(2, i);
    if (!(z > K.z_near && z < K.z_far)) continue;
    const double uf = ws.uv(0, i), vf = ws.uv(1, i);
    if (!(uf >= -0.5 && uf < W - 0.5 && vf >= -0.5 && vf < H - 0.5)) continue;
    const Eigen::Vector3d ray = ws.x_cam.col(i) / z;
    const int ub = static_cast<int>(std::floor(uf)), vb = static_cast<int>(std::floor(vf));
    bool hidden = false;
    for (int dv = 0; dv < 2 && !hidden; ++dv) {
      for (int du = 0; du < 2 && !hidden; ++du) {
        const int u = ub + du, v = vb + dv;
        if (u < 0 || u >= W || v < 0 || v >= H) continue;
        const int t = ws.winner[static_cast<size_t>(v) * W + u];
        if (t < 0) continue;
        const auto& tri = mesh.boundary_triangles[t];
        if (tri[0] == i || tri[1] == i || tri[2] == i) continue;  // the node's own triangle
        const Eigen::Vector3d qa = ws.x_cam.col(tri[0]);
        const Eigen::Vector3d nt = (ws.x_cam.col(tri[1]) - qa).cross(ws.x_cam.col(tri[2]) - qa);
        const double denom = nt.dot(ray);
        if (std::abs(denom) <= 1e-15 * nt.norm()) continue;  // ray parallel to the plane
        const double z_t = nt.dot(qa) / denom;
        hidden = z_t > 0 && z_t < z - depth_tolerance;
      }
    }
    if (hidden) continue;
    if (test_normal) {
      const Eigen::Vector3d to_camera = camera_centre - x.col(i);
      const Eigen::Vector3d nrm = ws.normal.col(i);
      if (!(nrm.dot(to_camera) > min_facing_cos * nrm.norm() * to_camera.norm())) continue;
    }
    ws.visible.push_back(i);
  }
}

// Empty if T moves the visible surface `source` plausibly (rotation angle and the
// centroid's displacement within CorrectionParams' limits), else what it does.
std::string IcpMotionProblem(const Eigen::Matrix3Xd& source, const Eigen::Isometry3d& T, const CorrectionParams& p) {
  const Eigen::Vector3d centroid = source.rowwise().mean();
  const double moved = (T * centroid - centroid).norm();
  const double turned = RotationAngle(T.linear());
  if (moved <= p.max_icp_translation && turned <= p.max_icp_rotation) return {};
  return "ICP moves the visible surface by " + std::to_string(moved * 1e3) + " mm and " +
         std::to_string(turned * 180 / std::numbers::pi) + " deg, limits " + std::to_string(p.max_icp_translation * 1e3) +
         " mm and " + std::to_string(p.max_icp_rotation * 180 / std::numbers::pi) + " deg";
}

}  // namespace

std::vector<int32_t> VisibleSurfaceNodes(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                         const Eigen::Isometry3d& T_world_cam, const CameraIntrinsics& K,
                                         double depth_tolerance, int downsample, double min_facing_cos) {
  CorrectionWorkspace ws;
  ComputeVisibility(mesh, x, T_world_cam, K, depth_tolerance, downsample, min_facing_cos, *ws.impl);
  return ws.impl->visible;
}

IcpResult RigidIcp(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target, const IcpParams& params) {
  if (source.cols() == 0 || target.cols() == 0)
    throw std::invalid_argument("RigidIcp: need non-empty point sets, got " + std::to_string(source.cols()) +
                                " source and " + std::to_string(target.cols()) + " target points");
  PointTree tree;
  tree.BuildFinite(target);
  IcpScratch scratch;
  return RigidIcpOnTree(source, tree, params, scratch, nullptr);
}

void TwoWayCorrespondences(const Eigen::Matrix3Xd& model, const Eigen::Matrix3Xd& cloud, double max_distance,
                           double cloud_to_model_weight, std::vector<int32_t>& kept, Eigen::Matrix3Xd& p_hat) {
  PointTree cloud_tree, model_tree;
  cloud_tree.BuildFinite(cloud);
  Eigen::Matrix3Xd b_sum;
  std::vector<int32_t> b_count;
  IcpScratch queries;
  TwoWayOnTree(model, cloud_tree, max_distance, cloud_to_model_weight, model_tree, b_sum, b_count, kept, p_hat,
               queries, nullptr);
}

// Derivation: in which frame are the targets p_hat?
//
// ICP gives T with T x^s ~ p^s: the rigid motion that superimposes the model's visible
// surface x^s on the object's cloud p^s (IV-B: "the model is adjusted by rigidly
// aligning x^s on p^s"). Two ways to use it:
//   (i)  targets in the model's own frame, p_hat = T^-1 q (q the matched cloud point):
//        f_c = K (T^-1 q - x) only corrects the non-rigid residual, and a rigid drift
//        of the model (the table, the tool and the feature live in the world frame)
//        would never be removed;
//   (ii) targets = the cloud points themselves, p_hat = q in the world frame:
//        f_c = K (q - x) = K (T x - x) + K (q - T x), the rigid drift plus the
//        non-rigid residual, i.e. the force pulls the model toward where the object
//        really is.
// We use (ii): T only decides the correspondences. Matching the aligned T x^s (rather
// than x^s) to p^s keeps them right when the model has drifted by more than the
// spacing of the surface (a node 5 mm off would otherwise match a neighbour's point,
// and tangential drift would be invisible to nearest-neighbour forces).
//
// The trade-off between the two nearest-neighbour sets ([10], Petit et al. 2015), for a
// visible node i with aligned position y_i = T x_i:
//   a_i = argmin_q |q - y_i|                       (model -> cloud, always defined)
//   b_i = mean { q : argmin_j |q - y_j| = i }      (cloud -> model, where some q chose i)
//   p_hat_i = (1 - w) a_i + w b_i  (w = cloud_to_model_weight, 0.5: the plain average),
//             a_i where no cloud point chose i;
// pairs longer than max_correspondence_distance are rejected in both sets.
// model -> cloud alone pulls nodes onto the nearest sampled point (biased toward the
// surface's sampling, and blind to cloud regions the model does not cover: a dent gets
// few nodes pulled into it); cloud -> model alone leaves nodes that no point chose
// without a target and, on a sparse cloud, pulls a node onto one noisy point. The
// average of the two follows dense data (b, the mean of several points, also averages
// the depth noise) and falls back to a where there is none.
namespace {

// ICP of ws.source onto ws.cloud_tree: from the last accepted frame's T when tracking
// (CorrectionParams::warm_start; `warm` = that start was kept), else or when it fails
// from p.icp.initial. Forgets the track: the caller sets it again if the frame is accepted.
IcpResult TrackedIcp(const CorrectionParams& p, CorrectionWorkspace::Impl& ws, WorkerPair* pair, bool& warm) {
  warm = false;
  IcpResult icp;
  if (p.warm_start && ws.has_last_icp) {
    IcpParams wp = p.icp;
    wp.initial = ws.last_icp;
    wp.max_iterations = p.warm_max_iterations;
    wp.translation_tolerance = wp.rotation_tolerance = p.warm_tolerance;
    icp = RigidIcpOnTree(ws.source, ws.cloud_tree, wp, ws.icp, pair);
    warm = icp.iterations > 0 && IcpMotionProblem(ws.source, icp.T, p).empty();
  }
  ws.has_last_icp = false;
  if (!warm) icp = RigidIcpOnTree(ws.source, ws.cloud_tree, p.icp, ws.icp, pair);
  return icp;
}

}  // namespace

CorrectionTargets ComputeCorrectionTargets(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                           const Eigen::Matrix3Xd& cloud_world, const Eigen::Isometry3d& T_world_cam,
                                           const CameraIntrinsics& K, const CorrectionParams& p,
                                           CorrectionWorkspace& workspace) {
  if (x.cols() != mesh.num_nodes())
    throw std::invalid_argument("ComputeCorrectionTargets: x has " + std::to_string(x.cols()) +
                                " columns, the mesh has " + std::to_string(mesh.num_nodes()) + " nodes");
  CorrectionWorkspace::Impl& ws = *workspace.impl;
  CorrectionTargets out;
  out.targets.resize(3, 0);

  // the cloud (finite points only) and its kd-tree, built once for ICP and matching
  ws.cloud_tree.set_own_search(p.own_kd_search);
  ws.model_tree.set_own_search(p.own_kd_search);
  ws.cloud_tree.set_own_build(p.own_kd_build);
  ws.model_tree.set_own_build(p.own_kd_build);
  ws.cloud_tree.BuildFinite(cloud_world);
  out.num_cloud_points = static_cast<size_t>(ws.cloud_tree.size());
  if (ws.cloud_tree.size() < std::max(1, p.min_cloud_points)) {
    out.reason = "correction: " + std::to_string(ws.cloud_tree.size()) + " finite cloud points, need at least " +
                 std::to_string(std::max(1, p.min_cloud_points));
    return out;
  }

  // 1. visibility of the model at x from the camera
  ComputeVisibility(mesh, x, T_world_cam, K, p.depth_tolerance, p.downsample, p.min_facing_cos, ws);
  out.num_visible = ws.visible.size();
  if (static_cast<int>(ws.visible.size()) < std::max(1, p.min_visible_nodes)) {
    out.reason = "correction: " + std::to_string(ws.visible.size()) +
                 " model nodes visible from the camera, need at least " + std::to_string(std::max(1, p.min_visible_nodes));
    return out;
  }
  const Eigen::Index nv = static_cast<Eigen::Index>(ws.visible.size());
  ws.source.resize(3, nv);
  for (Eigen::Index k = 0; k < nv; ++k) ws.source.col(k) = x.col(ws.visible[k]);

  WorkerPair* pair = nullptr;
  if (p.threads >= 2) {
    if (!ws.pair) ws.pair = std::make_unique<WorkerPair>();
    pair = ws.pair.get();
  }
  // how far the model (as it is) is from the cloud
  ws.icp.nearest.resize(nv);
  ws.icp.dist2.resize(nv);
  ws.icp.reused = 0;
  if (p.reuse_nearest) ws.icp.slots.assign(nv, PointTree::Slot{});
  else ws.icp.slots.clear();
  SplitQueries(pair, nv, [&](Eigen::Index begin, Eigen::Index end) {
    int64_t reused = 0;
    for (Eigen::Index k = begin; k < end; ++k) reused += SourceNearest(ws.cloud_tree, ws.icp, k, ws.source.col(k));
    ws.icp.reused += reused;
  });
  double sum2 = 0;
  for (Eigen::Index k = 0; k < nv; ++k) sum2 += ws.icp.dist2[k];
  out.rms_model_to_cloud = std::sqrt(sum2 / nv);

  // 2. rigid alignment x^s -> p^s: warm-started from the last frame's T if tracking,
  // from icp.initial if not or if the warm start fails
  const IcpResult icp = TrackedIcp(p, ws, pair, out.icp_warm);
  out.icp = icp.T;
  out.icp_iterations = icp.iterations;
  out.icp_rms = icp.rms;
  out.icp_converged = icp.converged;
  if (icp.iterations == 0) {
    out.reason = "correction: " + icp.reason;
    return out;
  }
  if (const std::string problem = IcpMotionProblem(ws.source, icp.T, p); !problem.empty()) {
    out.reason = "correction: " + problem;
    return out;
  }

  // 3. two-way correspondences between T x^s and p^s; targets are the cloud points
  ws.aligned = icp.T * ws.source;
  TwoWayOnTree(ws.aligned, ws.cloud_tree, p.max_correspondence_distance, p.cloud_to_model_weight, ws.model_tree,
               ws.b_sum, ws.b_count, ws.kept, ws.p_hat, ws.icp, pair);
  if (ws.kept.empty()) {
    out.reason = "correction: no correspondence within " + std::to_string(p.max_correspondence_distance * 1e3) +
                 " mm after alignment";
    return out;
  }
  out.nearest_reused = ws.icp.reused;
  out.nodes.resize(ws.kept.size());
  for (size_t k = 0; k < ws.kept.size(); ++k) out.nodes[k] = ws.visible[ws.kept[k]];
  out.targets = ws.p_hat;
  out.ok = true;
  ws.has_last_icp = true;
  ws.last_icp = icp.T;
  return out;
}

void detail::KnnForTesting(const Eigen::Matrix3Xd& points, const Eigen::Matrix3Xd& queries, int k, bool own_search,
                           bool own_build, std::vector<uint32_t>& index, std::vector<double>& dist2,
                           std::vector<size_t>& found, std::vector<double>* tree_description) {
  if (k != 1 && k != 2) throw std::invalid_argument("KnnForTesting: k must be 1 or 2, got " + std::to_string(k));
  PointTree tree;
  tree.set_own_search(own_search);
  tree.set_own_build(own_build);
  tree.Build(points);
  if (tree_description) *tree_description = tree.Describe();
  const size_t nq = static_cast<size_t>(queries.cols());
  index.assign(k * nq, 0xFFFFFFFFu);
  dist2.assign(k * nq, -1.0);
  found.assign(nq, 0);
  for (size_t q = 0; q < nq; ++q)
    found[q] = tree.Knn(queries.col(static_cast<Eigen::Index>(q)), k, &index[k * q], &dist2[k * q]);
}

CorrectionTargets ComputeCorrectionTargets(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                           const Eigen::Matrix3Xd& cloud_world, const Eigen::Isometry3d& T_world_cam,
                                           const CameraIntrinsics& K, const CorrectionParams& p) {
  CorrectionWorkspace ws;
  return ComputeCorrectionTargets(mesh, x, cloud_world, T_world_cam, K, p, ws);
}

}  // namespace softservo

// Correction of the coarse model from the object's point cloud (paper, Section IV-B).
//
// Each camera frame:
//   1. visibility: which boundary nodes of the model, at its current positions x, the
//      camera sees (software z-buffer of the model's own boundary triangles, so
//      self-occlusion and the hidden table side come out of the geometry);
//   2. rigid ICP of those visible nodes x^s onto the object cloud p^s (point-to-point,
//      kd-tree on the cloud, distance + median rejection, Umeyama without scaling);
//   3. two-way nearest-neighbour correspondences between the aligned x^s and p^s
//      (model -> cloud and cloud -> model, combined as a trade-off in the manner of
//      Petit et al. 2015 [10]), giving p_hat_s for each matched visible node;
//   4. the loop applies f_c,s = K (p_hat_s - x_s), zero on other nodes, held over the
//      frame (core/loop CorrectionForces).
// The result is what core/loop's Observation needs: observed_nodes + targets.
//
// Frames: every input here (x, the cloud, T_world_cam) and every output (targets) is in
// the control (world) frame, metres. The perception transforms the camera's cloud with
// the camera pose before calling this.
//
// Pure computation (Eigen + nanoflann inside the .cc; this header: Eigen + std only).
// Deterministic: no randomness; the same bits on 1 or 2 threads (CorrectionParams::
// threads); nearest-neighbour ties are resolved by nanoflann's fixed traversal order.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "core/perception/rgbd.h"

namespace softservo {

// ---------------------------------------------------------------------------------------
// 1. Visibility
// ---------------------------------------------------------------------------------------

// Boundary nodes of `mesh` at positions `x` (3 x num_nodes, world [m]) that the camera
// (pose T_world_cam, intrinsics K) sees. Sorted ascending.
//
// The model's boundary triangles are rasterised into a depth buffer of
// (K.width / downsample) x (K.height / downsample) pixels (downsample = 4: 160 x 120
// for the D435's 640 x 480), with the intrinsics scaled to that grid; 1/z is
// interpolated linearly in the image (exact for planar triangles); each pixel keeps the
// nearest triangle; triangles with a corner closer than K.z_near are skipped (no
// clipping). A boundary node is visible if
//   * it is in front of the camera (K.z_near < z < K.z_far),
//   * it projects inside the (reduced) image,
//   * nothing of the model lies in front of it: its own ray meets the plane of none of
//     the triangles nearest at the 4 pixel centres around its projection more than
//     `depth_tolerance` [m] before the node (the exact depth along the node's ray, so
//     the test does not depend on where the node falls inside its pixel; see the .cc),
//   * its area-weighted vertex normal n faces the camera: n . (c - x) / |c - x| >
//     min_facing_cos (c = camera centre); min_facing_cos <= -1 disables this test.
// depth_tolerance covers the curvature gap between neighbouring triangles' planes and
// the surface (well under 1 mm for this object at 160 x 120) and must stay below the
// thickness of occluding parts; 2-5 mm is a good range. The reduced resolution sets how
// close to an occluding edge a node can be and still be found visible (~1 pixel:
// ~3.3 mm at 0.5 m for 160 x 120).
// Throws std::invalid_argument if x does not have mesh.num_nodes() columns, downsample
// < 1, or the reduced image is empty.
std::vector<int32_t> VisibleSurfaceNodes(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                         const Eigen::Isometry3d& T_world_cam,
                                         const CameraIntrinsics& K, double depth_tolerance,
                                         int downsample, double min_facing_cos = 0.0);

// ---------------------------------------------------------------------------------------
// 2. Rigid ICP
// ---------------------------------------------------------------------------------------

struct IcpParams {
  int max_iterations = 30;
  // [m] pairs (T s_i, nearest target) farther apart are rejected; <= 0: no limit.
  double max_correspondence_distance = 0.02;
  // > 0: also reject pairs farther than median_factor x the median pair distance (of
  // the pairs within max_correspondence_distance); 0: off.
  double median_factor = 3.0;
  // stop (converged) when one iteration changes T by less than both of these
  double translation_tolerance = 1e-7;  // [m]
  double rotation_tolerance = 1e-7;     // [rad]
  int min_correspondences = 6;          // fewer kept pairs: stop, converged = false
  Eigen::Isometry3d initial = Eigen::Isometry3d::Identity();  // starting guess of T
};

struct IcpResult {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();  // maps source onto target (T s ~ t)
  int iterations = 0;          // Umeyama updates made
  double rms = 0.0;            // [m] RMS distance of the last iteration's pairs under the final T
  int num_correspondences = 0; // pairs kept in the last iteration
  bool converged = false;      // the increment fell below the tolerances
  std::string reason;          // why not converged (empty when converged)
};

// Point-to-point ICP of `source` (3 x n, e.g. visible model nodes) onto `target`
// (3 x m, e.g. the object cloud): a nanoflann kd-tree on target built once; per
// iteration, the nearest target point of every transformed source point, rejection by
// distance (IcpParams), then T = Umeyama(source pairs -> target pairs) without scaling
// (computed from the original source points, so nothing accumulates). Non-finite
// target points are ignored. Throws std::invalid_argument for empty inputs.
// Accuracy: point-to-point ICP onto a sampled surface stalls within about one target
// spacing along directions in which the surface nearly slides over itself (every source
// point pairs with the neighbour of its true partner: a fixed point). With the model's
// nodes (~3-4 mm apart) onto a camera cloud (~1.5-2.5 mm) expect ~1 mm; that is enough
// here, where T only chooses the correspondences (see ComputeCorrectionTargets).
IcpResult RigidIcp(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target,
                   const IcpParams& params = {});

// ---------------------------------------------------------------------------------------
// 3. Two-way correspondences and the correction targets
// ---------------------------------------------------------------------------------------

// Two-way nearest neighbours between `model` (3 x n, the ICP-aligned visible nodes
// T x^s) and `cloud` (3 x m): for node i,
//   a_i = nearest cloud point to model_i                    (model -> cloud)
//   b_i = mean of the cloud points whose nearest node is i  (cloud -> model)
// each pair kept only if its distance is <= max_distance [m] (<= 0: no limit), and
//   p_hat_i = (1 - w) a_i + w b_i   if some cloud point chose i,   else a_i,
// w = cloud_to_model_weight in [0, 1]. (b exists => a exists: a cloud point within
// max_distance of node i bounds i's nearest-point distance.) Writes the indices i (into
// model's columns, ascending) that got a p_hat and the p_hat themselves (3 x kept) in
// the cloud's frame. Non-finite cloud points are ignored.
void TwoWayCorrespondences(const Eigen::Matrix3Xd& model, const Eigen::Matrix3Xd& cloud,
                           double max_distance, double cloud_to_model_weight,
                           std::vector<int32_t>& kept, Eigen::Matrix3Xd& p_hat);

struct CorrectionParams {
  // visibility (VisibleSurfaceNodes)
  double depth_tolerance = 0.004;  // [m]
  int downsample = 4;              // z-buffer of K.width/4 x K.height/4 (160 x 120)
  double min_facing_cos = 0.0;     // vertex normal test; <= -1: off
  // rigid alignment of the visible nodes onto the cloud
  IcpParams icp;
  // Tracking across frames (with a CorrectionWorkspace; the temporary-workspace overload
  // always starts from icp.initial): ICP starts from the last accepted frame's T, with at
  // most warm_max_iterations and an early stop when an increment is below warm_tolerance
  // [m] and [rad]. T changes little from one frame to the next (the model and the object
  // move a few mm/s), so a few iterations continue the last frame's alignment instead of
  // redoing ~30 from the identity. A warm start that fails (too few pairs, or a
  // refused motion) is retried from icp.initial with `icp`; a frame that is not ok forgets
  // the track (frames refused before ICP keep it). false: every frame from icp.initial
  // (the reference).
  bool warm_start = true;
  int warm_max_iterations = 5;
  double warm_tolerance = 1e-5;
  // an alignment moving the visible surface more than this is refused (ok = false):
  // a frame with a wrong segmentation must not yank the model
  double max_icp_translation = 0.05;  // [m]
  double max_icp_rotation = 0.35;     // [rad] (~20 deg)
  // correspondences after alignment (TwoWayCorrespondences)
  double max_correspondence_distance = 0.01;  // [m]
  double cloud_to_model_weight = 0.5;         // w: 0 = model->cloud only, 1 = cloud->model where it exists
  // minimum data for a usable frame
  int min_visible_nodes = 10;
  int min_cloud_points = 10;
  // threads of the nearest-neighbour queries (1 or 2: the queries split in halves on a
  // second thread the workspace keeps); every result is the same bit for bit, since each
  // query writes its own slot and every sum runs on one thread in index order
  int threads = 1;
  // The cloud-tree queries of a visible node (the RMS to the cloud, every ICP iteration,
  // the model -> cloud matches) answered from that node's last query when its nearest
  // point provably stays the same (the triangle inequality with the distances to the
  // nearest and second-nearest points, see PointTree::NearestReusing in the .cc): the
  // same answers bit for bit as searching the tree every time (false, the reference;
  // tests/core/correction_test.cc holds the two to the same bits).
  bool reuse_nearest = true;
  // Every kd-tree query (both trees) by the correction's own copy of nanoflann's k-nearest
  // search on nanoflann's tree (PointTree::KnnSearch in the .cc: the same traversal and
  // arithmetic, the leaf's points read in a row): the same answers bit for bit as
  // nanoflann's knnSearch (false, the reference; tests/core/correction_test.cc holds the
  // two to the same bits), in fewer instructions.
  bool own_kd_search = true;
  // With own_kd_search: both kd-trees built by the correction's own copy of nanoflann's
  // buildIndex (PointTree::OwnBuild in the .cc: the same comparisons in the same order,
  // each point's coordinates moved with its index, the nodes in a reused array), so the
  // same tree — index order, splits, leaves, root box — as nanoflann's build (false, the
  // reference; tests/core/correction_test.cc holds the two to the same numbers and
  // answers), in fewer instructions. Ignored without own_kd_search.
  bool own_kd_build = true;
};

namespace detail {
// For tests: the k (1 or 2) nearest points of `points` (all finite) to each column of
// `queries`, on one kd-tree (the one the correction builds), by nanoflann's knnSearch
// (own_search false) or by the correction's own copy of it (true; CorrectionParams::
// own_kd_search), on nanoflann's tree or (own_build, with own_search) the own build's
// (CorrectionParams::own_kd_build). Per query: found[q] points, their indices
// index[k q + j] and squared distances dist2[k q + j] (j < found[q]; what the other slots
// hold is unspecified). `tree_description` (if given): the tree as built, as numbers —
// the index order, the nodes in pre-order (a leaf: -1, left, right; an inner node:
// divfeat, divlow, divhigh, its second child's pre-order index), the root box — the
// same layout for either build.
void KnnForTesting(const Eigen::Matrix3Xd& points, const Eigen::Matrix3Xd& queries, int k, bool own_search,
                   bool own_build, std::vector<uint32_t>& index, std::vector<double>& dist2,
                   std::vector<size_t>& found, std::vector<double>* tree_description = nullptr);
}  // namespace detail

struct CorrectionTargets {
  std::vector<int32_t> nodes;    // mesh node indices with a target, ascending (-> Observation::observed_nodes)
  Eigen::Matrix3Xd targets;      // [m] p_hat per node, world frame (3 x nodes.size()) (-> Observation::targets)
  Eigen::Isometry3d icp = Eigen::Isometry3d::Identity();  // world -> world, T x^s ~ p^s
  int icp_iterations = 0;
  bool icp_warm = false;            // ICP started from the last frame's T (and was kept)
  double icp_rms = 0.0;             // [m] IcpResult::rms
  bool icp_converged = false;
  // [m] RMS over the visible nodes of the distance from x_s (unaligned, as the model
  // is) to its nearest cloud point: how far the model's visible surface is from the
  // cloud, independent of the correspondence choices
  double rms_model_to_cloud = 0.0;
  size_t num_visible = 0;           // visible boundary nodes
  size_t num_cloud_points = 0;      // finite cloud points used
  int64_t nearest_reused = 0;       // cloud-tree queries answered without a search (reuse_nearest)
  bool ok = false;                  // false: apply no correction this frame (nodes empty)
  std::string reason;               // why not ok
};

// Scratch kept across frames (kd-trees, z-buffer, copies of the point sets), so that a
// frame allocates (almost) nothing once sizes are stable. Not thread-safe: one per loop.
struct CorrectionWorkspace {
  CorrectionWorkspace();
  ~CorrectionWorkspace();
  CorrectionWorkspace(const CorrectionWorkspace&) = delete;
  CorrectionWorkspace& operator=(const CorrectionWorkspace&) = delete;
  struct Impl;
  std::unique_ptr<Impl> impl;
};

// Steps 1-3 above for the model at positions x (3 x mesh.num_nodes(), world) and the
// object's cloud (3 x m, world; non-finite points ignored). See the derivation above
// ComputeCorrectionTargets in correction.cc for why the targets are the cloud points
// themselves (world frame) and the ICP transform only chooses the correspondences.
// Returns ok = false with a reason (and no nodes) on too few visible nodes or cloud
// points, an ICP that failed or moved implausibly, or no correspondences. Throws
// std::invalid_argument on a size mismatch of x.
CorrectionTargets ComputeCorrectionTargets(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                           const Eigen::Matrix3Xd& cloud_world,
                                           const Eigen::Isometry3d& T_world_cam,
                                           const CameraIntrinsics& K, const CorrectionParams& p,
                                           CorrectionWorkspace& workspace);

// Same with a temporary workspace.
CorrectionTargets ComputeCorrectionTargets(const TetMesh& mesh, const Eigen::Matrix3Xd& x,
                                           const Eigen::Matrix3Xd& cloud_world,
                                           const Eigen::Isometry3d& T_world_cam,
                                           const CameraIntrinsics& K, const CorrectionParams& p);

}  // namespace softservo

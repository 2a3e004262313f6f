// The virtual RGB-D camera of the simulated world: the scene it sees, built from the
// simulation state (truth surface, table, robot stick, marker), rendered off-screen
// (render/), then degraded by a RealSense-like sensor model.
//
// Scene (world frame, metres):
//   * the truth object's boundary surface at the truth positions (light beige); faces
//     whose three nodes lie on the table at rest (z < bottom_z) are not drawn - the
//     camera above the table never sees them;
//   * the table: a grey square at z = 0 with a faint deterministic brightness pattern;
//   * the robot's stick: a dark capped cylinder from the tool tip along the stick
//     direction (a zero direction hides it);
//   * the marker: a saturated green disc at the feature point, its own small mesh
//     whose vertices are embedded (barycentric, EmbedOnSurface) at rest in the truth's
//     surface triangles and lifted along each triangle's current normal, so it moves
//     and deforms with the surface.
//
// Sensor model (SensorModel; applied to the noise-free render, in this order):
//   1. missing pixels (NaN / 0), decided on the noise-free image:
//      - grazing: the angle between the surface normal and the viewing ray exceeds
//        max_view_angle_deg (|cos| from the renderer, exact per triangle);
//      - depth edges: a 4-neighbour has no surface or a noise-free depth differing by
//        more than edge_jump_m (both sides of a discontinuity are lost, as a stereo
//        camera loses them to occlusion and matching windows);
//   2. depth noise: z' = z + k z^2 n, n ~ N(0, 1) independent per pixel (spatially
//      white), k = depth_noise_per_m (1.5 mm at 0.5 m by default); n by inversion of
//      16 random bits (QuantileNormalTable: exact to 2^-16, tails beyond 4.33 cut);
//   3. quantisation: depth_mm = round(1000 z') (the D435's 1 mm unit), depth_m =
//      round(z' / q) q with q = depth_quantum_m (1 mm: depth_m = depth_mm / 1000);
//      round = half up; z' is clamped at 0 (never reached: it would take ~300 sigma);
//   4. colour noise: each 8-bit channel + round(sigma n), clamped to [0, 255].
// Randomness: the camera owns a std::mt19937_64 seeded by the caller; each capture
// takes two draws from it (a seed for the frame's per-pixel stream, xoshiro256++, and
// the frame-drop draw), so the output depends only on the seed and the sequence of
// states, never on timing or thread count. A pixel's draws are made whether or not it
// is missing, so masks never shift the noise of other pixels.
//
// Delivery (what Capture returns), as a RealSense pipeline behaves:
//   * every capture renders the current state into a new frame with index = capture
//     number (0, 1, 2, ...) and stamp_s = the given time;
//   * latency L frames: the frame delivered is the one captured L captures earlier
//     (with its own, older index and stamp); during the first L captures that is the
//     first frame, repeated;
//   * drop (probability p per capture, never the very first): the previously delivered
//     frame is returned again unchanged, same index and stamp - a repeated index is
//     how a consumer recognises a stale frame. The dropped frame is lost (its index is
//     never delivered).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <memory>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "core/model/propagation.h"
#include "core/perception/rgbd.h"
#include "render/offscreen_renderer.h"
#include "sim/fast_random.h"

namespace softservo::sim {

// Pose of a camera at `eye` looking at `target`: camera z toward the target, x =
// z x up normalised (image right), y = z x x (image down, roughly -up). Throws
// std::invalid_argument if eye == target or the view direction is parallel to up.
Eigen::Isometry3d CameraLookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                               const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

// The default camera for the paper's half ball (semi-axes 100 x 70 x 60 mm on the
// table at the origin): eye (0, -0.25, 0.45) m, target (0, 0, 0.02) m, up +z: 0.5 m
// from the object, looking down at 60 deg; the whole object is in view at 640 x 480.
Eigen::Isometry3d DefaultCameraPose();

struct SensorNoise {
  double depth_noise_per_m = 0.006;  // [1/m] k: depth std = k z^2 (1.5 mm at 0.5 m), >= 0
  double depth_quantum_m = 0.001;    // [m] depth_m rounded to multiples of this; 0 = not rounded
  double max_view_angle_deg = 75.0;  // [deg] pixels seen at a larger normal/ray angle are missing; 90 = never
  double edge_jump_m = 0.01;         // [m] depth jump to a 4-neighbour that makes a pixel missing; 0 = off
  double color_noise = 2.0;          // [8-bit levels] std of the per-channel colour noise, in [0, 25]
  double drop_probability = 0.0;     // per capture, in [0, 1)
  int latency_frames = 0;            // frames of delay, in [0, 100]

  // Everything off: the noise-free render with exact float depth (depth_m not
  // rounded; depth_mm still in 1 mm units), delivered at once.
  static SensorNoise None() {
    SensorNoise n;
    n.depth_noise_per_m = 0;
    n.depth_quantum_m = 0;
    n.max_view_angle_deg = 90;
    n.edge_jump_m = 0;
    n.color_noise = 0;
    return n;
  }
};

// Throws std::invalid_argument listing every field out of range (name, expected, got).
void ValidateSensorNoise(const SensorNoise& noise);

// The sensor model, steps 1-4 above, on one image (delivery - drops, latency - is the
// VirtualCamera's). Immutable after construction (its noise tables are built once).
class SensorModel {
 public:
  explicit SensorModel(const SensorNoise& noise);  // validates (ValidateSensorNoise)
  // `ideal` is the noise-free render, `view_cosine` its |cos| per pixel
  // (OffscreenRenderer::ViewCosine), `frame_seed` seeds the frame's per-pixel stream.
  // Writes out.rgb/depth_m/depth_mm/width/height (resized if needed, so no allocation
  // when `out` is reused); index and stamp untouched.
  void Apply(const RgbdFrame& ideal, const std::vector<float>& view_cosine, uint64_t frame_seed,
             RgbdFrame& out) const;
  const SensorNoise& noise() const { return noise_; }

 private:
  SensorNoise noise_;
  std::unique_ptr<QuantileNormalTable> normal_;
  std::unique_ptr<RoundedGaussianTable> color_table_;
};

// Looks of the scene (colours are albedo RGB in [0, 1]).
struct CameraSceneStyle {
  Eigen::Vector3f object_color{0.87f, 0.80f, 0.66f};  // light beige
  Eigen::Vector3f table_color{0.42f, 0.42f, 0.44f};   // grey
  double table_half_size_m = 1.0;                     // [m] the table square is [-s, s]^2 at z = 0
  double table_texture = 0.08;                        // relative brightness variation of the table, 0 = plain
  Eigen::Vector3f stick_color{0.10f, 0.10f, 0.12f};   // dark
  double stick_radius_m = 0.004;                      // [m] 8 mm diameter
  double stick_length_m = 0.25;                       // [m]
  Eigen::Vector3f marker_color{0.05f, 0.85f, 0.10f};  // saturated green
  double marker_lift_m = 3e-4;                        // [m] along the surface normal (no z-fighting)
  // [m] the marker wins the depth test against what is up to this far in front of it:
  // a real marker is a sticker on the surface, which cannot fold over it, but the rigid
  // disc keeps its rest orientation while the mass-spring truth creases through the
  // feature point; with 5 mm the fold rose in front of a quarter of the disc on S-N
  // (157 -> 121 px), the image centroid moved 1.4 mm across the camera axis and the
  // loop converged on the biased point, 1.6 mm from the true one. 20 mm keeps the
  // disc whole there (|measured - true| <= 0.64 mm over the run). The stick drawn
  // after it still hides the marker when it is more than this in front of it
  double marker_depth_bias_m = 20e-3;
  // true: the marker is a rigid disc (the paper's marker is "rigidly attached to the
  // object at that point") carried by the feature point with its rest orientation;
  // false: a decal whose every vertex follows the surface. The mass-spring truth creases
  // under the tool (it has no volume stiffness): a decal folds into the crease and its
  // image centroid leaves the feature point by millimetres, and a disc turned with the
  // surface ends edge-on to the camera (both seen on S-N)
  bool marker_rigid = true;
  double bottom_z_m = 1e-4;                           // [m] truth faces with all nodes below this at rest are not drawn
  Eigen::Vector3f background{0.0f, 0.0f, 0.0f};
  float ambient = 0.25f;                              // ambient fraction of the shading
};

class VirtualCamera {
 public:
  // truth_mesh: the truth object's mesh (its boundary triangles are drawn);
  // truth_rest: truth positions (3 x nodes) at which the marker is embedded (the
  // settled state); feature_rest: the feature point [m] there (projected onto the
  // surface); marker_radius [m], in (0, 0.05]. The camera keeps a reference to
  // truth_mesh (it must outlive the camera). Throws std::invalid_argument for sizes or
  // parameters out of range, render::RenderError if no OpenGL context can be made.
  VirtualCamera(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& T_world_cam, SensorNoise noise,
                uint64_t seed, const TetMesh& truth_mesh, const Eigen::Matrix3Xd& truth_rest,
                const Eigen::Vector3d& feature_rest, double marker_radius = 0.006, CameraSceneStyle style = {});

  // Renders the scene at truth positions truth_x (3 x nodes), the stick from
  // tool_tip [m] along stick_direction (any length; zero hides the stick), applies the
  // sensor model and returns the delivered frame (see the header comment). The
  // reference stays valid until the next Capture. No allocation once running.
  const RgbdFrame& Capture(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip,
                           const Eigen::Vector3d& stick_direction, double t_s);

  // The noise-free render of the last capture (index/stamp of that capture) and its
  // per-pixel |cos| of the view angle: ground truth for tests and tools.
  const RgbdFrame& ideal_frame() const { return ideal_; }
  const std::vector<float>& view_cosine() const { return renderer_.ViewCosine(); }
  bool last_dropped() const { return last_dropped_; }  // the last Capture repeated the previous frame
  int64_t captures() const { return captures_; }

  // Where the marker's centre is (on the surface, before the lift) at positions x.
  Eigen::Vector3d MarkerCenter(const Eigen::Matrix3Xd& truth_x) const { return marker_center_.Position(truth_x); }
  const EmbeddedPoint& marker_center() const { return marker_center_; }

  const CameraIntrinsics& intrinsics() const { return intrinsics_; }
  const Eigen::Isometry3d& pose() const { return T_world_cam_; }  // T_world_cam
  void set_pose(const Eigen::Isometry3d& T_world_cam) { T_world_cam_ = T_world_cam; }
  // Hides (or shows again) one of the scene's meshes (kObjectMesh, kMarkerMesh, ...) from
  // the next Capture on: scripted sensing faults (an occluded marker, an empty view).
  // Only the meshes rebuilt every frame (object, marker, stick) can be hidden.
  void set_hidden(int mesh, bool hidden) {
    if (mesh == kTableMesh) throw std::invalid_argument("VirtualCamera::set_hidden: the table cannot be hidden");
    hidden_.at(static_cast<size_t>(mesh)) = hidden;
  }
  const SensorNoise& noise() const { return sensor_.noise(); }
  const render::Scene& scene() const { return scene_; }  // as last rendered
  // Mesh indices in scene().meshes.
  // (the table last: it is behind everything, so early depth tests skip its hidden fragments)
  static constexpr int kObjectMesh = 0, kMarkerMesh = 1, kStickMesh = 2, kTableMesh = 3;

 private:
  void UpdateScene(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip,
                   const Eigen::Vector3d& stick_direction);

  CameraIntrinsics intrinsics_;
  Eigen::Isometry3d T_world_cam_;
  SensorModel sensor_;
  CameraSceneStyle style_;
  const TetMesh& truth_mesh_;
  std::mt19937_64 rng_;
  render::OffscreenRenderer renderer_;
  render::Scene scene_;
  std::vector<int32_t> surface_nodes_;      // truth node of each object-mesh vertex
  std::vector<EmbeddedPoint> marker_points_;  // embedding of each marker vertex
  Eigen::Matrix2Xd marker_disc_;              // rigid marker: each vertex in the disc's plane (2 x n) [m]
  Eigen::Vector3d marker_normal_, marker_t1_, marker_t2_;  // rigid marker: its frame at rest
  EmbeddedPoint marker_center_;
  int stick_sectors_ = 16;
  RgbdFrame ideal_;
  std::vector<RgbdFrame> produced_;  // ring of the last latency + 1 captured frames
  RgbdFrame delivered_;
  int64_t captures_ = 0;
  bool delivered_any_ = false, last_dropped_ = false;
  std::array<bool, 4> hidden_{};  // per scene mesh
};

}  // namespace softservo::sim

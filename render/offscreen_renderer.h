// Off-screen RGB-D renderer of the virtual camera: OSMesa (Mesa's llvmpipe software
// rasteriser), an OpenGL 3.3+ core-profile context, no display.
//
// What one Render() produces, per pixel (u, v) of the camera (conventions of
// core/perception/rgbd.h: pixel centres at integer (u, v), row 0 at the top):
//   * colour: Lambert shading with the light at the camera centre plus ambient,
//       c = albedo (a + (1 - a) |cos theta|),  a = ambient,
//     theta = angle between the triangle's (flat) normal and the viewing ray; the
//     background colour where no surface is hit. No anti-aliasing: a pixel shows the
//     triangle that covers its centre (OpenGL's rasterisation rule).
//   * depth: the camera-frame z [m] of the surface at the pixel centre, written by the
//     fragment shader into a 32-bit float colour attachment (not read back from the
//     depth buffer). z is affine on a triangle in camera space, so its perspective-
//     correct interpolation is the exact z of the ray/triangle intersection up to float
//     rounding (~1e-7 relative: 0.05 um at 0.5 m). The depth buffer (32-bit float)
//     only resolves visibility. NaN (depth_m) / 0 (depth_mm) where no surface.
//   * |cos theta| of the same angle (ViewCosine()), 0 where no surface, in steps of
//     1/255 (it rides in the colour attachment's alpha; 0.25 deg at 75 deg): the sensor
//     model uses it for the grazing-angle dropout.
//
// Projection. With w_clip = Z (camera z forward) and GL window coordinates
// x_w = u + 1/2, y_w = v + 1/2 (GL's pixel centres are at half-integers; its row
// index y_w counts the rows in memory order, so we store image row v as GL row v and
// read back top row first - the image is "upside down" for GL, which does not matter
// with culling off):
//   x_ndc = (2 (u + 1/2) - W) / W = (2 fx X/Z + 2 cx + 1 - W) / W
//   y_ndc = (2 (v + 1/2) - H) / H = (2 fy Y/Z + 2 cy + 1 - H) / H
//   z_ndc = ((f + n) Z - 2 f n) / ((f - n) Z)       (n, f = z_near, z_far)
// i.e. the clip matrix rows [2fx/W, 0, (2cx+1-W)/W, 0], [0, 2fy/H, (2cy+1-H)/H, 0],
// [0, 0, (f+n)/(f-n), -2fn/(f-n)], [0, 0, 1, 0]. Triangles are drawn from both sides
// (no culling).
//
// Memory: GL buffers grow to the largest scene seen and are then reused; when the
// scene's layout (mesh count, vertex and triangle counts) is unchanged, a frame only
// re-uploads vertex positions (glBufferSubData), plus the colours/indices of a mesh
// whose colours/triangles changed. Render() allocates nothing once sizes are stable.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/perception/rgbd.h"

namespace softservo::render {

// One triangle mesh in the world frame.
struct SceneMesh {
  Eigen::Matrix3Xf vertices;                      // [m] world positions (3 x n)
  std::vector<std::array<int32_t, 3>> triangles;  // vertex indices (outward CCW; both sides drawn)
  Eigen::Matrix3Xf colors;                        // per-vertex albedo RGB in [0,1] (3 x n), or empty -> `color`
  Eigen::Vector3f color{0.8f, 0.8f, 0.8f};        // albedo RGB in [0,1] when `colors` is empty
  // [m] the mesh wins the depth test against surfaces up to this far in front of it
  // (a decal on a deforming surface: a marker); its depth and colour are unchanged
  float depth_bias_m = 0.0f;
};

struct Scene {
  std::vector<SceneMesh> meshes;
  Eigen::Vector3f background{0, 0, 0};  // RGB in [0,1] where no surface is hit
};

// Thrown when the OpenGL context cannot be made or a scene is malformed; the
// message names what was expected and what came.
class RenderError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RenderOptions {
  float ambient = 0.25f;  // ambient fraction a of the Lambert shading, in [0, 1]
};

class OffscreenRenderer {
 public:
  // Creates the OSMesa context and the framebuffer for intrinsics.width x height.
  // Throws RenderError if OSMesa cannot give an OpenGL >= 3.3 core context, or the
  // intrinsics are invalid (size, focal lengths, 0 < z_near < z_far).
  explicit OffscreenRenderer(const CameraIntrinsics& intrinsics, RenderOptions options = {});
  ~OffscreenRenderer();
  OffscreenRenderer(const OffscreenRenderer&) = delete;
  OffscreenRenderer& operator=(const OffscreenRenderer&) = delete;

  // Renders `scene` seen from the camera at T_world_cam (p_world = T_world_cam p_cam)
  // into frame.rgb, frame.depth_m, frame.depth_mm (resized if needed; width/height
  // set), depth_mm = floor(1000 z + 1/2) clamped to [1, 65535], 0 where none. frame.index
  // and frame.stamp_s are left untouched. Makes this renderer's context current on
  // the calling thread. Throws RenderError for an index out of range or colours of
  // the wrong size (naming the mesh and triangle).
  void Render(const Scene& scene, const Eigen::Isometry3d& T_world_cam, RgbdFrame& frame);

  // |cos| of the angle between the surface normal and the viewing ray of every pixel
  // of the last Render() (width * height, row-major), 0 where no surface.
  const std::vector<float>& ViewCosine() const { return view_cosine_; }

  const CameraIntrinsics& intrinsics() const { return intrinsics_; }

  // The 4x4 clip-from-camera matrix described above (column-major like OpenGL).
  static Eigen::Matrix4f ClipFromCamera(const CameraIntrinsics& intrinsics);

  // "OpenGL 4.5 (Core Profile) Mesa 22.3.6, llvmpipe (...)": what the context is.
  std::string Describe() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  CameraIntrinsics intrinsics_;
  std::vector<float> view_cosine_;
};

}  // namespace softservo::render

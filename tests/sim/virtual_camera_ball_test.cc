// The virtual camera on the paper's half ball (Gmsh mesh): the default pose sees the
// whole object, the marker is found where the feature projects, and the noisy depth
// of the object is within the noise of the truth surface.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string>

#include "sim/virtual_camera.h"
#include "io/gmsh_io.h"

namespace softservo::sim {
namespace {

void Dump(const RgbdFrame& f, const std::string& name) {
  const char* dir = std::getenv("SOFTSERVO_DUMP_DIR");
  if (!dir) return;
  std::ofstream ppm(std::string(dir) + "/" + name + ".ppm", std::ios::binary);
  ppm << "P6\n" << f.width << " " << f.height << "\n255\n";
  ppm.write(reinterpret_cast<const char*>(f.rgb.data()), static_cast<std::streamsize>(f.rgb.size()));
}

TEST(VirtualCameraBall, DefaultPoseSeesTheBallAndItsMarker) {
  io::ShapeSpec spec;  // half-ellipsoid 100 x 70 x 60 mm
  spec.target_nodes = 3000;
  const TetMesh mesh = io::GenerateMeshCached(spec, ::testing::TempDir() + "softservo-camera-test-cache");
  const double xf = -0.05;
  const Eigen::Vector3d feature(xf, 0.0, 0.06 * std::sqrt(1 - (xf / 0.1) * (xf / 0.1)));
  const Eigen::Vector3d tip(0.055, 0.0, 0.06 * std::sqrt(1 - 0.55 * 0.55));
  VirtualCamera camera(CameraIntrinsics{}, DefaultCameraPose(), SensorNoise{}, 3, mesh, mesh.nodes, feature);
  const RgbdFrame& f = camera.Capture(mesh.nodes, tip, Eigen::Vector3d(0.2, 0.0, 1.0), 0.0);
  Dump(f, "ball_noisy");
  Dump(camera.ideal_frame(), "ball_ideal");
  const CameraIntrinsics& k = camera.intrinsics();
  const Eigen::Isometry3d T_cam_world = camera.pose().inverse();
  // every boundary node projects inside the image
  for (int i : mesh.boundary_nodes) {
    const Eigen::Vector2d uv = k.Project(T_cam_world * mesh.nodes.col(i));
    ASSERT_GT(uv.x(), 0);
    ASSERT_LT(uv.x(), k.width - 1);
    ASSERT_GT(uv.y(), 0);
    ASSERT_LT(uv.y(), k.height - 1);
  }
  // marker centroid at the feature's projection (noisy colour: threshold on saturation)
  double su = 0, sv = 0;
  int count = 0;
  for (int v = 0; v < k.height; ++v)
    for (int u = 0; u < k.width; ++u) {
      const uint8_t* c = f.Rgb(u, v);
      if (c[1] > 100 && c[0] < 70 && c[2] < 70) su += u, sv += v, ++count;
    }
  ASSERT_GT(count, 80);
  const Eigen::Vector2d uv = k.Project(T_cam_world * camera.MarkerCenter(mesh.nodes));
  EXPECT_NEAR(su / count, uv.x(), 0.5);
  EXPECT_NEAR(sv / count, uv.y(), 0.5);
  // noisy depth vs the noise-free render on the object: RMS ~ 1.5 mm (k z^2 at ~0.5 m)
  double s2 = 0;
  int n = 0;
  for (size_t p = 0; p < f.depth_m.size(); ++p)
    if (std::isfinite(f.depth_m[p]) && camera.ideal_frame().depth_m[p] < 0.5) {
      const double d = f.depth_m[p] - camera.ideal_frame().depth_m[p];
      s2 += d * d, ++n;
    }
  ASSERT_GT(n, 5000);
  EXPECT_NEAR(std::sqrt(s2 / n), 1.45e-3, 0.3e-3);
}

}  // namespace
}  // namespace softservo::sim

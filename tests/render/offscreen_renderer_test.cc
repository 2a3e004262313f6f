// OffscreenRenderer: depth against analytic surfaces and a ray caster, the pixel-centre
// convention, shading, a golden image, buffer reuse and thread-count independence.
#include "render/offscreen_renderer.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <unistd.h>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "tests/render/scenes.h"

namespace softservo::render {
namespace {

using testing::GoldenIntrinsics;
using testing::GoldenPose;
using testing::GoldenScene;
using testing::Icosphere;
using testing::LookAt;
using testing::Quad;
using testing::RayCastDepth;

Eigen::Vector3d PixelRay(const CameraIntrinsics& k, double u, double v) {
  return {(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0};
}

TEST(OffscreenRenderer, DescribesAnOpenGlCoreContext) {
  OffscreenRenderer renderer(CameraIntrinsics{});
  EXPECT_THAT(renderer.Describe(), ::testing::HasSubstr("Core Profile"));
}

// A large tilted plane: every pixel's z equals the ray/plane intersection
// z = (n . p0) / (n . r) with r = ((u-cx)/fx, (v-cy)/fy, 1) in the camera frame.
TEST(OffscreenRenderer, DepthOfATiltedPlaneMatchesTheAnalyticDepth) {
  const CameraIntrinsics k;  // D435-like 640 x 480
  const Eigen::Isometry3d T_world_cam = LookAt({0.05, -0.3, 0.42}, {0.0, 0.0, 0.0});
  // plane through p0 with normal n (world), tilted about two axes
  const Eigen::Vector3d n_w = Eigen::Vector3d(0.2, -0.1, 1.0).normalized();
  const Eigen::Vector3d p0_w(0.01, 0.02, 0.005);
  Eigen::Vector3d t1 = n_w.cross(Eigen::Vector3d::UnitX()).normalized(), t2 = n_w.cross(t1);
  const double s = 2.0;
  Scene scene;
  scene.meshes.push_back(Quad((p0_w - s * t1 - s * t2).cast<float>(), (p0_w + s * t1 - s * t2).cast<float>(),
                              (p0_w + s * t1 + s * t2).cast<float>(), (p0_w - s * t1 + s * t2).cast<float>()));
  OffscreenRenderer renderer(k);
  RgbdFrame frame;
  frame.index = 17;
  frame.stamp_s = 2.5;
  renderer.Render(scene, T_world_cam, frame);
  ASSERT_EQ(frame.width, 640);
  ASSERT_EQ(frame.height, 480);
  EXPECT_EQ(frame.index, 17);  // untouched
  EXPECT_EQ(frame.stamp_s, 2.5);

  // the analytic plane uses the float vertices' plane (what the renderer sees), in double
  const Eigen::Isometry3d T_cam_world = T_world_cam.inverse();
  const Eigen::Vector3d a = T_cam_world * scene.meshes[0].vertices.col(0).cast<double>();
  const Eigen::Vector3d b = T_cam_world * scene.meshes[0].vertices.col(1).cast<double>();
  const Eigen::Vector3d c = T_cam_world * scene.meshes[0].vertices.col(2).cast<double>();
  const Eigen::Vector3d n_c = (b - a).cross(c - a).normalized();
  double max_error = 0;
  int missing = 0;
  for (int v = 0; v < k.height; ++v)
    for (int u = 0; u < k.width; ++u) {
      const float z = frame.Depth(u, v);
      if (!std::isfinite(z)) {
        ++missing;
        continue;
      }
      const double z_true = n_c.dot(a) / n_c.dot(PixelRay(k, u, v));
      max_error = std::max(max_error, std::abs(z - z_true));
      const uint16_t mm = frame.depth_mm[v * k.width + u];
      ASSERT_EQ(mm, static_cast<uint16_t>(std::floor(1000.0 * z + 0.5))) << u << "," << v;
    }
  EXPECT_EQ(missing, 0);
  RecordProperty("plane_max_depth_error_m", std::to_string(max_error));
  std::printf("plane: max |z - z_analytic| = %.3g m\n", max_error);
  EXPECT_LT(max_error, 1e-6);  // required 1e-4 (0.1 mm); float rounding is ~1e-7
}

// A fine icosphere (20480 faces, radius 80 mm at ~0.5 m): depth equals a double ray
// cast of the same triangles to float precision, and the analytic sphere to within
// the chord sag of the facets (< 0.03 mm here) away from the silhouette.
TEST(OffscreenRenderer, DepthOfASphereMatchesRayCastAndAnalyticDepth) {
  CameraIntrinsics k;
  k.width = 320;
  k.height = 240;
  k.fx = k.fy = 500;
  k.cx = 159.5;
  k.cy = 119.5;
  const Eigen::Vector3d center_w(0.01, -0.02, 0.08);
  const double radius = 0.08;
  Scene scene;
  scene.meshes.push_back(Icosphere(center_w, radius, 5));
  ASSERT_EQ(scene.meshes[0].triangles.size(), 20480u);
  const Eigen::Isometry3d T_world_cam = LookAt({0.1, -0.35, 0.45}, center_w);
  OffscreenRenderer renderer(k);
  RgbdFrame frame;
  renderer.Render(scene, T_world_cam, frame);

  const Eigen::Vector3d c = T_world_cam.inverse() * center_w;
  double max_ray_error = 0, max_analytic_error = 0;
  int compared_ray = 0, compared_analytic = 0;
  for (int v = 0; v < k.height; ++v)
    for (int u = 0; u < k.width; ++u) {
      const float z = frame.Depth(u, v);
      // analytic: smallest t with |t r - c| = R
      const Eigen::Vector3d r = PixelRay(k, u, v);
      const double A = r.squaredNorm(), B = -2 * r.dot(c), C = c.squaredNorm() - radius * radius;
      const double disc = B * B - 4 * A * C;
      if (disc > 0) {
        const double t = (-B - std::sqrt(disc)) / (2 * A);
        const Eigen::Vector3d n = (t * r - c).normalized();
        const double cos_view = std::abs(n.dot(r.normalized()));
        if (cos_view > 0.3) {  // away from the silhouette, where facets and sphere differ in coverage
          ASSERT_TRUE(std::isfinite(z)) << u << "," << v;
          max_analytic_error = std::max(max_analytic_error, std::abs(z - t));
          ++compared_analytic;
        }
      }
      if ((u * 7 + v * 3) % 37 == 0) {  // ray cast a deterministic subset (~3 %)
        const double z_ray = RayCastDepth(scene, T_world_cam, k, u, v);
        if (std::isfinite(z_ray) && std::isfinite(z)) {
          max_ray_error = std::max(max_ray_error, std::abs(z - z_ray));
          ++compared_ray;
        }
      }
    }
  std::printf("sphere: max |z - z_raycast| = %.3g m over %d px, max |z - z_sphere| = %.3g m over %d px\n",
              max_ray_error, compared_ray, max_analytic_error, compared_analytic);
  EXPECT_GT(compared_ray, 500);
  EXPECT_GT(compared_analytic, 5000);
  EXPECT_LT(max_ray_error, 1e-6);
  EXPECT_LT(max_analytic_error, 1e-4);  // 0.1 mm
}

// A vertex-sized square around the point projecting exactly to pixel centre (u0, v0)
// lights exactly that pixel; the same square shifted by half a pixel lights none.
TEST(OffscreenRenderer, PixelCentreConventionAndRowOrder) {
  const CameraIntrinsics k;
  const Eigen::Isometry3d T_world_cam = LookAt({0.1, 0.2, 0.6}, {0.12, 0.25, 0.0});
  OffscreenRenderer renderer(k);
  RgbdFrame frame;
  const double z = 0.5;
  auto square_at = [&](double u0, double v0, double half_px) {
    Scene scene;
    auto corner = [&](double du, double dv) {
      return (T_world_cam * k.Unproject(u0 + du, v0 + dv, z)).cast<float>().eval();
    };
    scene.meshes.push_back(Quad(corner(-half_px, -half_px), corner(half_px, -half_px), corner(half_px, half_px),
                                corner(-half_px, half_px)));
    return scene;
  };
  auto lit = [&](std::vector<std::pair<int, int>>* where) {
    int count = 0;
    for (int v = 0; v < k.height; ++v)
      for (int u = 0; u < k.width; ++u)
        if (std::isfinite(frame.Depth(u, v))) {
          ++count;
          if (where) where->push_back({u, v});
        }
    return count;
  };
  // near the top-left corner: row order and the x/y axes are tested together
  for (const auto& [u0, v0] : std::vector<std::pair<int, int>>{{30, 20}, {600, 40}, {45, 450}, {320, 240}}) {
    renderer.Render(square_at(u0, v0, 0.4), T_world_cam, frame);
    std::vector<std::pair<int, int>> where;
    ASSERT_EQ(lit(&where), 1) << "square around (" << u0 << "," << v0 << ")";
    EXPECT_EQ(where[0], std::make_pair(u0, v0));
    EXPECT_NEAR(frame.Depth(u0, v0), z, 1e-6);
    renderer.Render(square_at(u0 + 0.5, v0 + 0.5, 0.4), T_world_cam, frame);  // covers no pixel centre
    EXPECT_EQ(lit(nullptr), 0) << "half-pixel-shifted square at (" << u0 << "," << v0 << ")";
    renderer.Render(square_at(u0 + 0.5, v0, 0.6), T_world_cam, frame);  // covers (u0, v0) and (u0 + 1, v0)
    where.clear();
    ASSERT_EQ(lit(&where), 2);
    EXPECT_EQ(where[0], std::make_pair(u0, v0));
    EXPECT_EQ(where[1], std::make_pair(u0 + 1, v0));
  }
}

// Lambert with the light at the camera: c = albedo (a + (1 - a) |cos|), cos between
// the plane normal and the pixel's ray; background where nothing is hit.
TEST(OffscreenRenderer, LambertShadingAndBackground) {
  const CameraIntrinsics k;
  const Eigen::Isometry3d T_world_cam = LookAt({0.0, 0.0, 0.5}, {0.0, 0.0, 0.0}, Eigen::Vector3d::UnitY());
  Scene scene;
  scene.background = {0.2f, 0.4f, 0.6f};
  const Eigen::Vector3f albedo(1.0f, 0.5f, 0.25f);
  scene.meshes.push_back(Quad({-0.1f, -0.1f, 0.0f}, {0.1f, -0.1f, 0.0f}, {0.1f, 0.1f, 0.0f}, {-0.1f, 0.1f, 0.0f},
                              albedo));
  RenderOptions options;
  options.ambient = 0.2f;
  OffscreenRenderer renderer(k, options);
  RgbdFrame frame;
  renderer.Render(scene, T_world_cam, frame);
  for (const auto& [u, v] : std::vector<std::pair<int, int>>{{320, 240}, {250, 200}, {400, 300}, {200, 360}}) {
    const double cos_view = 1.0 / PixelRay(k, u, v).norm();  // plane normal = optical axis
    EXPECT_NEAR(renderer.ViewCosine()[v * k.width + u], cos_view, 0.5 / 255 + 1e-6);  // 8-bit
    for (int ch = 0; ch < 3; ++ch)
      EXPECT_NEAR(frame.Rgb(u, v)[ch], 255.0 * albedo[ch] * (0.2 + 0.8 * cos_view), 1.0) << u << "," << v;
  }
  // the quad spans +-0.1 m at 0.5 m: +-123 px around the centre; outside is background
  EXPECT_TRUE(std::isnan(frame.Depth(10, 10)));
  EXPECT_EQ(frame.depth_mm[10 * k.width + 10], 0);
  EXPECT_EQ(renderer.ViewCosine()[10 * k.width + 10], 0.0f);
  EXPECT_EQ(frame.Rgb(10, 10)[0], 51);
  EXPECT_EQ(frame.Rgb(10, 10)[1], 102);
  EXPECT_EQ(frame.Rgb(10, 10)[2], 153);
}

// Moving vertices between frames (positions-only upload), then changing colours and
// triangles, gives exactly what a fresh renderer gives for the same scene.
TEST(OffscreenRenderer, ReusedBuffersGiveTheSameImageAsAFreshRenderer) {
  const CameraIntrinsics k = GoldenIntrinsics();
  Scene scene = GoldenScene();
  OffscreenRenderer reused(k);
  RgbdFrame a, b;
  reused.Render(scene, GoldenPose(), a);
  // move the sphere, recolour the table, flip a triangle of the square
  scene.meshes[1].vertices.colwise() += Eigen::Vector3f(0.01f, -0.02f, 0.0f);
  scene.meshes[0].colors.row(0).setConstant(0.3f);
  scene.meshes[2].triangles[1] = {0, 3, 2};
  scene.meshes[2].color = {0.9f, 0.9f, 0.1f};
  reused.Render(scene, GoldenPose(), a);
  OffscreenRenderer fresh(k);
  fresh.Render(scene, GoldenPose(), b);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.depth_mm, b.depth_mm);
  EXPECT_EQ(0, std::memcmp(a.depth_m.data(), b.depth_m.data(), sizeof(float) * a.depth_m.size()));
  // a scene with a different layout after that
  scene.meshes.pop_back();
  scene.meshes.push_back(Icosphere({-0.1, 0.0, 0.03}, 0.03, 2));
  reused.Render(scene, GoldenPose(), a);
  OffscreenRenderer fresh2(k);
  fresh2.Render(scene, GoldenPose(), b);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.depth_mm, b.depth_mm);
}

TEST(OffscreenRenderer, RejectsBadScenesAndIntrinsics) {
  CameraIntrinsics bad;
  bad.z_near = 0;
  EXPECT_THAT([&] { OffscreenRenderer r(bad); },
              ::testing::ThrowsMessage<RenderError>(::testing::HasSubstr("expected 0 < z_near < z_far")));
  OffscreenRenderer renderer(GoldenIntrinsics());
  RgbdFrame frame;
  Scene scene = GoldenScene();
  scene.meshes[2].triangles[1] = {0, 2, 4};
  EXPECT_THAT([&] { renderer.Render(scene, GoldenPose(), frame); },
              ::testing::ThrowsMessage<RenderError>(
                  ::testing::HasSubstr("scene mesh 2, triangle 1: vertex index expected in [0, 4), got 4")));
  scene = GoldenScene();
  scene.meshes[1].colors.resize(3, 5);
  EXPECT_THAT([&] { renderer.Render(scene, GoldenPose(), frame); },
              ::testing::ThrowsMessage<RenderError>(::testing::HasSubstr("scene mesh 1: colors expected empty or 3 x")));
  // still usable afterwards
  renderer.Render(GoldenScene(), GoldenPose(), frame);
  EXPECT_TRUE(std::isfinite(frame.Depth(80, 60)));
}

// ---- golden image ----------------------------------------------------------------
// tests/data/render_golden.ppm (8-bit RGB) and render_golden_depth.pfm (float z [m],
// NaN = none; PFM rows bottom to top). Regenerate with
//   SOFTSERVO_REGENERATE_GOLDEN=1 ./build/tests/offscreen_renderer_test --gtest_filter='*Golden*'

std::string DataPath(const std::string& name) { return std::string(SOFTSERVO_SOURCE_DIR) + "/tests/data/" + name; }

void WriteGolden(const RgbdFrame& f) {
  std::ofstream ppm(DataPath("render_golden.ppm"), std::ios::binary);
  ppm << "P6\n" << f.width << " " << f.height << "\n255\n";
  ppm.write(reinterpret_cast<const char*>(f.rgb.data()), static_cast<std::streamsize>(f.rgb.size()));
  std::ofstream pfm(DataPath("render_golden_depth.pfm"), std::ios::binary);
  pfm << "Pf\n" << f.width << " " << f.height << "\n-1.0\n";  // negative scale: little-endian
  for (int v = f.height - 1; v >= 0; --v)
    pfm.write(reinterpret_cast<const char*>(&f.depth_m[static_cast<size_t>(v) * f.width]),
              static_cast<std::streamsize>(sizeof(float) * f.width));
  ASSERT_TRUE(ppm.good() && pfm.good());
}

RgbdFrame ReadGolden() {
  RgbdFrame f;
  std::ifstream ppm(DataPath("render_golden.ppm"), std::ios::binary);
  std::string magic;
  int maxval = 0;
  ppm >> magic >> f.width >> f.height >> maxval;
  ppm.get();
  if (magic != "P6" || maxval != 255) return {};
  f.rgb.resize(3 * static_cast<size_t>(f.width) * f.height);
  ppm.read(reinterpret_cast<char*>(f.rgb.data()), static_cast<std::streamsize>(f.rgb.size()));
  std::ifstream pfm(DataPath("render_golden_depth.pfm"), std::ios::binary);
  int w = 0, h = 0;
  double scale = 0;
  pfm >> magic >> w >> h >> scale;
  pfm.get();
  if (magic != "Pf" || w != f.width || h != f.height || scale >= 0) return {};
  f.depth_m.resize(static_cast<size_t>(w) * h);
  for (int v = h - 1; v >= 0; --v)
    pfm.read(reinterpret_cast<char*>(&f.depth_m[static_cast<size_t>(v) * w]), static_cast<std::streamsize>(4 * w));
  if (!ppm || !pfm) return {};
  return f;
}

TEST(OffscreenRenderer, GoldenImageOfAFixedScene) {
  OffscreenRenderer renderer(GoldenIntrinsics());
  RgbdFrame frame;
  renderer.Render(GoldenScene(), GoldenPose(), frame);
  if (std::getenv("SOFTSERVO_REGENERATE_GOLDEN")) {
    WriteGolden(frame);
    GTEST_SKIP() << "golden image regenerated in " << DataPath("");
  }
  const RgbdFrame golden = ReadGolden();
  ASSERT_EQ(golden.width, frame.width) << "cannot read " << DataPath("render_golden.ppm / render_golden_depth.pfm");
  ASSERT_EQ(golden.height, frame.height);
  // per pixel: colour within 2 levels, depth within 1e-5 m (same NaN mask), except on
  // at most 1 % of the pixels (silhouette pixels may flip with the rasteriser's version)
  const int num_pixels = frame.width * frame.height;
  int bad_color = 0, bad_depth = 0, max_color = 0;
  double max_depth = 0;
  for (int p = 0; p < num_pixels; ++p) {
    int d = 0;
    for (int ch = 0; ch < 3; ++ch) d = std::max(d, std::abs(int(frame.rgb[3 * p + ch]) - int(golden.rgb[3 * p + ch])));
    bad_color += d > 2;
    max_color = std::max(max_color, d);
    const float z = frame.depth_m[p], zg = golden.depth_m[p];
    if (std::isnan(z) != std::isnan(zg)) {
      ++bad_depth;
    } else if (!std::isnan(z)) {
      max_depth = std::max(max_depth, double(std::abs(z - zg)));
      bad_depth += std::abs(z - zg) > 1e-5;
    }
  }
  std::printf("golden: %d colour and %d depth pixels off (max colour diff %d, max depth diff %.3g m)\n", bad_color,
              bad_depth, max_color, max_depth);
  EXPECT_LE(bad_color, num_pixels / 100);
  EXPECT_LE(bad_depth, num_pixels / 100);
}

// ---- thread count ------------------------------------------------------------------
// llvmpipe rasterises with LP_NUM_THREADS threads (default: the number of CPUs). The
// image must not depend on it: the golden scene rendered here (default threads) equals
// byte for byte the one a child process renders with LP_NUM_THREADS=0 and =3.

void WriteRawFrame(const RgbdFrame& f, const std::string& path) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(f.rgb.data()), static_cast<std::streamsize>(f.rgb.size()));
  out.write(reinterpret_cast<const char*>(f.depth_m.data()), static_cast<std::streamsize>(4 * f.depth_m.size()));
}

std::string SelfPath() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  return n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
}

TEST(OffscreenRendererThreads, DumpForChildProcess) {
  const char* path = std::getenv("SOFTSERVO_RENDER_DUMP");
  if (!path) GTEST_SKIP() << "helper of ImageDoesNotDependOnLlvmpipeThreads";
  OffscreenRenderer renderer(GoldenIntrinsics());
  RgbdFrame frame;
  renderer.Render(GoldenScene(), GoldenPose(), frame);
  WriteRawFrame(frame, path);
}

TEST(OffscreenRendererThreads, ImageDoesNotDependOnLlvmpipeThreads) {
  OffscreenRenderer renderer(GoldenIntrinsics());
  RgbdFrame frame;
  renderer.Render(GoldenScene(), GoldenPose(), frame);
  const std::string here = ::testing::TempDir() + "render_threads_here.raw";
  WriteRawFrame(frame, here);
  std::ifstream a(here, std::ios::binary);
  const std::string bytes_here((std::istreambuf_iterator<char>(a)), std::istreambuf_iterator<char>());
  ASSERT_GT(bytes_here.size(), 0u);
  for (const char* threads : {"0", "3"}) {
    const std::string there = ::testing::TempDir() + "render_threads_" + threads + ".raw";
    std::remove(there.c_str());
    const std::string cmd = std::string("LP_NUM_THREADS=") + threads + " SOFTSERVO_RENDER_DUMP='" + there + "' '" +
                            SelfPath() + "' --gtest_filter=OffscreenRendererThreads.DumpForChildProcess >/dev/null 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    std::ifstream b(there, std::ios::binary);
    const std::string bytes_there((std::istreambuf_iterator<char>(b)), std::istreambuf_iterator<char>());
    EXPECT_TRUE(bytes_here == bytes_there) << "LP_NUM_THREADS=" << threads << " renders a different image";
  }
}

}  // namespace
}  // namespace softservo::render

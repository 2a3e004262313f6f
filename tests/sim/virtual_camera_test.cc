// The virtual RGB-D camera: pose helper, sensor model statistics (depth noise,
// quantisation, missing pixels, colour noise), determinism, the marker where the
// feature projects, the stick, frame drops and latency.
#include "sim/virtual_camera.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <set>
#include <string>

#include "tests/sim/box_mesh.h"

#include "tests/support/count_allocations.h"

namespace softservo::sim {
namespace {

using ::testing::HasSubstr;

// writes frames as PPM for a look when SOFTSERVO_DUMP_DIR is set (never in CI)
void Dump(const RgbdFrame& f, const std::string& name) {
  const char* dir = std::getenv("SOFTSERVO_DUMP_DIR");
  if (!dir) return;
  std::ofstream ppm(std::string(dir) + "/" + name + ".ppm", std::ios::binary);
  ppm << "P6\n" << f.width << " " << f.height << "\n255\n";
  ppm.write(reinterpret_cast<const char*>(f.rgb.data()), static_cast<std::streamsize>(f.rgb.size()));
  std::ofstream pgm(std::string(dir) + "/" + name + "_depth.pgm", std::ios::binary);
  pgm << "P5\n" << f.width << " " << f.height << "\n255\n";
  for (size_t p = 0; p < f.depth_m.size(); ++p) {
    const float z = f.depth_m[p];
    pgm.put(static_cast<char>(std::isfinite(z) ? std::clamp(255.0 * (0.7 - z) / 0.4, 1.0, 255.0) : 0));
  }
}

// A synthetic noise-free frame: constant depth z, |cos| = 1, grey colour.
RgbdFrame FlatFrame(int w, int h, float z, uint8_t grey) {
  RgbdFrame f;
  f.width = w;
  f.height = h;
  f.rgb.assign(3 * static_cast<size_t>(w) * h, grey);
  f.depth_m.assign(static_cast<size_t>(w) * h, z);
  f.depth_mm.assign(static_cast<size_t>(w) * h, static_cast<uint16_t>(std::nearbyint(1000 * z)));
  return f;
}

struct Stats {
  double mean = 0, std = 0;
  int n = 0;
};
Stats DepthErrorStats(const RgbdFrame& noisy, float z) {
  Stats s;
  double s1 = 0, s2 = 0;
  for (float d : noisy.depth_m)
    if (std::isfinite(d)) {
      s1 += d - z;
      s2 += double(d - z) * (d - z);
      ++s.n;
    }
  s.mean = s1 / s.n;
  s.std = std::sqrt(s2 / s.n - s.mean * s.mean);
  return s;
}

TEST(CameraLookAt, AxesAndTargetOnTheOpticalAxis) {
  const Eigen::Isometry3d T = CameraLookAt({0.0, -0.25, 0.45}, {0.0, 0.0, 0.02});
  EXPECT_NEAR(T.linear().determinant(), 1.0, 1e-12);
  EXPECT_NEAR(T.linear().col(0).dot(Eigen::Vector3d::UnitX()), 1.0, 1e-12);  // image right = world +x
  EXPECT_LT(T.linear().col(1).z(), 0.0);                                     // image down = world down-ish
  const Eigen::Vector3d target_cam = T.inverse() * Eigen::Vector3d(0.0, 0.0, 0.02);
  EXPECT_NEAR(target_cam.x(), 0.0, 1e-12);
  EXPECT_NEAR(target_cam.y(), 0.0, 1e-12);
  EXPECT_NEAR(target_cam.z(), std::sqrt(0.25 * 0.25 + 0.43 * 0.43), 1e-12);
  EXPECT_THAT([] { CameraLookAt({0, 0, 1}, {0, 0, 0}); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("not parallel")));
}

// The paper's half ball (semi-axes 100 x 70 x 60 mm): every point of its surface
// projects inside the 640 x 480 image with a margin, from 0.4-0.6 m away.
TEST(CameraLookAt, DefaultPoseSeesTheWholeHalfBall) {
  const Eigen::Isometry3d T_cam_world = DefaultCameraPose().inverse();
  const CameraIntrinsics k;
  double u_min = 1e9, u_max = -1e9, v_min = 1e9, v_max = -1e9, z_min = 1e9, z_max = -1e9;
  for (int i = 0; i <= 40; ++i)
    for (int j = 0; j < 80; ++j) {
      const double th = 0.5 * M_PI * i / 40, ph = 2 * M_PI * j / 80;
      const Eigen::Vector3d p(0.1 * std::sin(th) * std::cos(ph), 0.07 * std::sin(th) * std::sin(ph), 0.06 * std::cos(th));
      const Eigen::Vector3d c = T_cam_world * p;
      const Eigen::Vector2d uv = k.Project(c);
      u_min = std::min(u_min, uv.x()), u_max = std::max(u_max, uv.x());
      v_min = std::min(v_min, uv.y()), v_max = std::max(v_max, uv.y());
      z_min = std::min(z_min, c.z()), z_max = std::max(z_max, c.z());
    }
  EXPECT_GT(u_min, 100);
  EXPECT_LT(u_max, 540);
  EXPECT_GT(v_min, 60);
  EXPECT_LT(v_max, 420);
  EXPECT_GT(z_min, 0.4);
  EXPECT_LT(z_max, 0.6);
}

TEST(SensorModel, RejectsOutOfRangeParametersListingAll) {
  SensorNoise n;
  n.depth_noise_per_m = -1;
  n.drop_probability = 1.5;
  n.latency_frames = -2;
  EXPECT_THAT([&] { SensorModel m(n); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::AllOf(
                  HasSubstr("depth_noise_per_m: expected >= 0 [1/m], got -1"),
                  HasSubstr("drop_probability: expected in [0, 1), got 1.5"),
                  HasSubstr("latency_frames: expected in [0, 100], got -2"))));
}

// std = k z^2: 1.5 mm at 0.5 m, 6 mm at 1 m (quantisation off), unbiased, spatially
// white (neighbour correlation ~0). 307k pixels: the std's relative standard error is
// 0.13 %; asserted within 3 % (the requirement is 10 %).
TEST(SensorModel, DepthNoiseStdGrowsWithZSquared) {
  SensorNoise n = SensorNoise::None();
  n.depth_noise_per_m = 0.006;
  const SensorModel model(n);
  const std::vector<float> cosine(640 * 480, 1.0f);
  for (float z : {0.5f, 1.0f}) {
    const RgbdFrame ideal = FlatFrame(640, 480, z, 128);
    RgbdFrame noisy;
    model.Apply(ideal, cosine, 99, noisy);
    const Stats s = DepthErrorStats(noisy, z);
    EXPECT_EQ(s.n, 640 * 480);
    const double expected = 0.006 * z * z;
    EXPECT_NEAR(s.std, expected, 0.03 * expected) << "z = " << z;
    EXPECT_NEAR(s.mean, 0.0, 0.05 * expected);
    if (z == 0.5f) {
      double c = 0;
      for (int v = 0; v < 480; ++v)
        for (int u = 0; u + 1 < 640; ++u) c += double(noisy.Depth(u, v) - z) * (noisy.Depth(u + 1, v) - z);
      c /= 480.0 * 639 * s.std * s.std;
      EXPECT_NEAR(c, 0.0, 0.01) << "horizontal neighbour correlation";
    }
  }
}

// Default noise: depth_mm in 1 mm steps, depth_m = depth_mm / 1000, the std with the
// quantisation sqrt(1.5^2 + 1/12) mm ~ 1.53 mm.
TEST(SensorModel, DefaultNoiseIsQuantisedToOneMillimetre) {
  const SensorModel model{SensorNoise{}};
  const std::vector<float> cosine(640 * 480, 1.0f);
  const RgbdFrame ideal = FlatFrame(640, 480, 0.5004f, 128);
  RgbdFrame noisy;
  model.Apply(ideal, cosine, 5, noisy);
  std::set<uint16_t> values;
  for (size_t p = 0; p < noisy.depth_m.size(); ++p) {
    ASSERT_TRUE(std::isfinite(noisy.depth_m[p]));
    ASSERT_EQ(noisy.depth_m[p], static_cast<float>(noisy.depth_mm[p] * 0.001));
    values.insert(noisy.depth_mm[p]);
  }
  // consecutive integers around 500 mm: a 1 mm step, ~+-5 sigma wide
  EXPECT_GE(values.size(), 9u);
  EXPECT_EQ(*values.rbegin() - *values.begin() + 1u, values.size());
  EXPECT_LE(*values.begin(), 495);
  EXPECT_GE(*values.rbegin(), 506);
  const Stats s = DepthErrorStats(noisy, 0.5004f);
  EXPECT_NEAR(s.std, std::sqrt(1.5e-3 * 1.5e-3 + 1e-6 / 12), 0.03 * 1.5e-3);
}

// A step between z = 0.5 and 0.6 at column 320 and a hole: pixels next to either
// lose their depth (both sides of the step), the others keep it.
TEST(SensorModel, MissingPixelsAtDepthEdges) {
  SensorNoise n = SensorNoise::None();
  n.edge_jump_m = 0.01;
  const SensorModel model(n);
  RgbdFrame ideal = FlatFrame(64, 48, 0.5f, 100);
  for (int v = 0; v < 48; ++v)
    for (int u = 32; u < 64; ++u) ideal.depth_m[v * 64 + u] = 0.6f;
  ideal.depth_m[10 * 64 + 10] = std::numeric_limits<float>::quiet_NaN();
  ideal.depth_m[20 * 64 + 20] = 0.505f;  // a 5 mm bump: below the threshold
  const std::vector<float> cosine(64 * 48, 1.0f);
  RgbdFrame out;
  model.Apply(ideal, cosine, 1, out);
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u) {
      const bool next_to_step = u == 31 || u == 32;
      const bool next_to_hole = std::abs(u - 10) + std::abs(v - 10) <= 1;
      EXPECT_EQ(std::isnan(out.Depth(u, v)), next_to_step || next_to_hole) << u << "," << v;
      EXPECT_EQ(out.depth_mm[v * 64 + u] == 0, next_to_step || next_to_hole) << u << "," << v;
    }
}

// A table plane seen from a camera low above it: the view angle grows with the image
// row; pixels beyond 75 deg are missing, those below it are not (1 deg margin).
TEST(SensorModel, MissingPixelsAtGrazingAngles) {
  const CameraIntrinsics k;
  render::OffscreenRenderer renderer(k);
  render::Scene scene;
  render::SceneMesh plane;
  plane.vertices.resize(3, 4);
  plane.vertices << -5, 5, 5, -5, -5, -5, 5, 5, 0, 0, 0, 0;
  plane.triangles = {{0, 1, 2}, {0, 2, 3}};
  scene.meshes.push_back(plane);
  const Eigen::Isometry3d T_world_cam = CameraLookAt({0.0, -0.5, 0.3}, {0.0, 0.3, 0.0});
  RgbdFrame ideal, out;
  renderer.Render(scene, T_world_cam, ideal);
  SensorNoise n = SensorNoise::None();
  n.max_view_angle_deg = 75;
  SensorModel(n).Apply(ideal, renderer.ViewCosine(), 3, out);
  const Eigen::Vector3d normal_cam = T_world_cam.linear().transpose() * Eigen::Vector3d::UnitZ();
  int grazing = 0, seen = 0;
  for (int v = 0; v < k.height; ++v)
    for (int u = 0; u < k.width; ++u) {
      if (!std::isfinite(ideal.Depth(u, v))) continue;
      const Eigen::Vector3d ray = k.Unproject(u, v, 1.0).normalized();
      const double angle = std::acos(std::abs(ray.dot(normal_cam))) * 180 / M_PI;
      if (angle > 76) {
        EXPECT_TRUE(std::isnan(out.Depth(u, v))) << u << "," << v << " at " << angle << " deg";
        ++grazing;
      } else if (angle < 74) {
        EXPECT_FALSE(std::isnan(out.Depth(u, v))) << u << "," << v << " at " << angle << " deg";
        ++seen;
      }
    }
  EXPECT_GT(grazing, 10000);
  EXPECT_GT(seen, 10000);
}

// Colour noise: per channel std ~ sqrt(sigma^2 + 1/12) levels (rounded Gaussian),
// mean kept, clamped at 0 and 255.
TEST(SensorModel, ColourNoise) {
  SensorNoise n = SensorNoise::None();
  n.color_noise = 2.0;
  const SensorModel model(n);
  const std::vector<float> cosine(320 * 240, 1.0f);
  RgbdFrame out;
  model.Apply(FlatFrame(320, 240, 0.5f, 128), cosine, 11, out);
  double s1 = 0, s2 = 0;
  for (uint8_t c : out.rgb) s1 += c - 128.0, s2 += (c - 128.0) * (c - 128.0);
  const double m = s1 / out.rgb.size(), sd = std::sqrt(s2 / out.rgb.size() - m * m);
  EXPECT_NEAR(m, 0.0, 0.02);
  EXPECT_NEAR(sd, std::sqrt(4.0 + 1.0 / 12), 0.03);
  model.Apply(FlatFrame(320, 240, 0.5f, 255), cosine, 11, out);
  int below = 0;
  for (uint8_t c : out.rgb) below += c < 255;
  EXPECT_GT(below, 0.3 * out.rgb.size());  // about half move down, none wraps
  EXPECT_LT(below, 0.7 * out.rgb.size());
}

// ---- the camera on a truth object ----------------------------------------------------

struct BoxWorld {
  TetMesh mesh = testing::MakeBoxMesh(0.06, 0.04, 0.03, 24, 16, 6);  // 120 x 80 x 30 mm, 5 mm cells
  Eigen::Vector3d feature{0.012, -0.008, 0.03};                        // on the top face
  Eigen::Vector3d tip{-0.03, 0.01, 0.03};
  Eigen::Vector3d stick_up{0.0, 0.2, 1.0};
};

VirtualCamera MakeCamera(const BoxWorld& w, SensorNoise noise, uint64_t seed = 1) {
  return VirtualCamera(CameraIntrinsics{}, DefaultCameraPose(), noise, seed, w.mesh, w.mesh.nodes, w.feature, 0.006);
}

// Marker pixels (saturated green) are centred where the marker centre projects, to a
// fraction of a pixel; their depth is the lifted centre's z. Moving the surface
// moves them the same way.
TEST(VirtualCamera, MarkerIsSeenWhereTheFeatureProjects) {
  const BoxWorld w;
  VirtualCamera camera = MakeCamera(w, SensorNoise::None());
  const CameraIntrinsics& k = camera.intrinsics();
  Eigen::Matrix3Xd x = w.mesh.nodes;
  for (int step = 0; step < 2; ++step) {
    if (step == 1) {  // shift and shear the object: the marker follows the surface
      for (int i = 0; i < x.cols(); ++i)
        x.col(i) += Eigen::Vector3d(0.01 + 0.2 * x(2, i), -0.005, 0.1 * x(0, i) * x(2, i) / 0.03);
    }
    const RgbdFrame& f = camera.Capture(x, w.tip, w.stick_up, 0.0);
    Dump(f, "box_marker_" + std::to_string(step));
    double su = 0, sv = 0;
    int count = 0;
    for (int v = 0; v < k.height; ++v)
      for (int u = 0; u < k.width; ++u) {
        const uint8_t* c = f.Rgb(u, v);
        if (c[1] > 100 && c[0] < 60 && c[2] < 60) su += u, sv += v, ++count;
      }
    // disc of radius 6 mm at 0.5 m, seen at ~60 deg: ~pi 7.4^2 * 0.87 ~ 150 px
    EXPECT_GT(count, 80) << "step " << step;
    const Eigen::Vector3d center = camera.MarkerCenter(x);
    EXPECT_NEAR((center - (x.col(camera.marker_center().nodes[0]) * camera.marker_center().weights[0] +
                           x.col(camera.marker_center().nodes[1]) * camera.marker_center().weights[1] +
                           x.col(camera.marker_center().nodes[2]) * camera.marker_center().weights[2]))
                    .norm(),
                0.0, 1e-12);
    const Eigen::Vector3d c_cam = camera.pose().inverse() * center;
    const Eigen::Vector2d uv = k.Project(c_cam);
    EXPECT_NEAR(su / count, uv.x(), 0.5) << "step " << step;
    EXPECT_NEAR(sv / count, uv.y(), 0.5) << "step " << step;
    const int u0 = static_cast<int>(std::lround(uv.x())), v0 = static_cast<int>(std::lround(uv.y()));
    EXPECT_NEAR(f.Depth(u0, v0), c_cam.z(), 0.5e-3);
  }
  // at rest the embedded centre is the feature point (it lies on the top face)
  EXPECT_NEAR((camera.MarkerCenter(w.mesh.nodes) - w.feature).norm(), 0.0, 1e-12);
}

// The stick is drawn dark from the tip along its direction; a zero direction hides it.
TEST(VirtualCamera, StickFromTheToolTip) {
  const BoxWorld w;
  VirtualCamera camera = MakeCamera(w, SensorNoise::None());
  const Eigen::Vector3d on_stick = w.tip + 0.05 * w.stick_up.normalized();
  const Eigen::Vector3d c = camera.pose().inverse() * on_stick;
  const Eigen::Vector2d uv = camera.intrinsics().Project(c);
  const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
  const RgbdFrame& with = camera.Capture(w.mesh.nodes, w.tip, w.stick_up, 0.0);
  Dump(with, "box_stick");
  EXPECT_LT(with.Rgb(u, v)[0], 40);
  // the front of the 4 mm radius cylinder, seen obliquely: up to r / sin(30 deg) nearer
  EXPECT_LT(with.Depth(u, v), c.z());
  EXPECT_GT(with.Depth(u, v), c.z() - 0.012);
  const RgbdFrame& without = camera.Capture(w.mesh.nodes, w.tip, Eigen::Vector3d::Zero(), 0.0);
  EXPECT_GT(without.Rgb(u, v)[0], 60);        // table or object behind it
  EXPECT_GT(without.Depth(u, v), c.z() + 0.01);
}

TEST(VirtualCamera, SameSeedGivesIdenticalFramesOtherSeedDiffers) {
  const BoxWorld w;
  VirtualCamera a = MakeCamera(w, SensorNoise{}, 77), b = MakeCamera(w, SensorNoise{}, 77),
                c = MakeCamera(w, SensorNoise{}, 78);
  Eigen::Matrix3Xd x = w.mesh.nodes;
  for (int i = 0; i < 3; ++i) {
    x.row(0).array() += 0.001;
    const RgbdFrame& fa = a.Capture(x, w.tip, w.stick_up, i / 30.0);
    const RgbdFrame& fb = b.Capture(x, w.tip, w.stick_up, i / 30.0);
    const RgbdFrame& fc = c.Capture(x, w.tip, w.stick_up, i / 30.0);
    EXPECT_EQ(fa.rgb, fb.rgb);
    EXPECT_EQ(fa.depth_mm, fb.depth_mm);
    EXPECT_EQ(0, std::memcmp(fa.depth_m.data(), fb.depth_m.data(), 4 * fa.depth_m.size()));
    EXPECT_EQ(fa.index, i);
    EXPECT_NE(fa.depth_mm, fc.depth_mm);
  }
}

// Noisy camera: missing pixels along the object's silhouette (depth edges), valid
// depth on the top face near truth within the noise, the frame's index and stamp.
TEST(VirtualCamera, NoisyFrameOfTheBox) {
  const BoxWorld w;
  VirtualCamera camera = MakeCamera(w, SensorNoise{});
  const RgbdFrame& f = camera.Capture(w.mesh.nodes, w.tip, w.stick_up, 1.25);
  Dump(f, "box_noisy");
  EXPECT_EQ(f.index, 0);
  EXPECT_EQ(f.stamp_s, 1.25);
  const RgbdFrame& ideal = camera.ideal_frame();
  int missing_edges = 0, compared = 0;
  double s2 = 0;
  for (int v = 1; v + 1 < ideal.height; ++v)
    for (int u = 1; u + 1 < ideal.width; ++u) {
      const float z = ideal.Depth(u, v);
      const float zn = f.Depth(u, v);
      const float jump = std::max(std::abs(ideal.Depth(u + 1, v) - z), std::abs(ideal.Depth(u, v + 1) - z));
      if (jump > 0.02) missing_edges += std::isnan(zn);
      if (std::isfinite(zn)) {
        s2 += double(zn - z) * (zn - z);
        ++compared;
      }
    }
  EXPECT_GT(missing_edges, 200);  // the silhouette against the table, the stick
  const double rms = std::sqrt(s2 / compared);
  EXPECT_GT(rms, 0.5e-3);
  EXPECT_LT(rms, 3e-3);
}

// Latency 2: captures deliver indices 0, 0, 0, 1, 2, ... with their old stamps.
// Drops (p = 0.4): the previous frame again (same index), otherwise exactly the frame
// a drop-free camera with the same seed delivers at that capture.
TEST(VirtualCamera, LatencyAndDrops) {
  const BoxWorld w;
  SensorNoise late;
  late.latency_frames = 2;
  VirtualCamera camera = MakeCamera(w, late);
  const std::vector<int64_t> expected = {0, 0, 0, 1, 2, 3};
  for (size_t i = 0; i < expected.size(); ++i) {
    const RgbdFrame& f = camera.Capture(w.mesh.nodes, w.tip, w.stick_up, 0.1 * i);
    EXPECT_EQ(f.index, expected[i]) << "capture " << i;
    EXPECT_DOUBLE_EQ(f.stamp_s, 0.1 * expected[i]);
  }

  SensorNoise dropping;
  dropping.drop_probability = 0.4;
  VirtualCamera d = MakeCamera(w, dropping, 5), reference = MakeCamera(w, SensorNoise{}, 5);
  Eigen::Matrix3Xd x = w.mesh.nodes;
  int drops = 0;
  int64_t previous = -1;
  RgbdFrame previous_frame;
  for (int i = 0; i < 20; ++i) {
    x.row(1).array() += 0.0005;
    const RgbdFrame& f = d.Capture(x, w.tip, w.stick_up, i / 30.0);
    const RgbdFrame& r = reference.Capture(x, w.tip, w.stick_up, i / 30.0);
    if (d.last_dropped()) {
      ++drops;
      EXPECT_EQ(f.index, previous);
      EXPECT_EQ(f.depth_mm, previous_frame.depth_mm);
    } else {
      EXPECT_EQ(f.index, i);
      EXPECT_EQ(f.depth_mm, r.depth_mm);
      EXPECT_EQ(f.rgb, r.rgb);
    }
    previous = f.index;
    previous_frame = f;
  }
  EXPECT_GT(drops, 2);
  EXPECT_LT(drops, 16);
  EXPECT_FALSE(MakeCamera(w, dropping, 5).Capture(x, w.tip, w.stick_up, 0).index < 0);
}

TEST(VirtualCamera, RejectsWrongSizes) {
  const BoxWorld w;
  EXPECT_THAT([&] { VirtualCamera c(CameraIntrinsics{}, DefaultCameraPose(), SensorNoise{}, 1, w.mesh,
                                    Eigen::Matrix3Xd(3, 5), w.feature, 0.006); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("truth_rest expected 3 x")));
  VirtualCamera camera = MakeCamera(w, SensorNoise{});
  EXPECT_THAT([&] { camera.Capture(Eigen::Matrix3Xd(3, 2), w.tip, w.stick_up, 0); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("truth_x expected 3 x")));
}

}  // namespace
}  // namespace softservo::sim

namespace softservo::sim {
namespace {

void* volatile benchmark_sink = nullptr;

// Once running, a capture (scene update, render, sensor model, delivery with latency)
// makes no C++ heap allocation.
TEST(VirtualCamera, CaptureAllocatesNothingOnceRunning) {
  const BoxWorld w;
  SensorNoise noise;
  noise.latency_frames = 2;
  noise.drop_probability = 0.3;
  VirtualCamera camera = MakeCamera(w, noise);
  Eigen::Matrix3Xd x = w.mesh.nodes;
  for (int i = 0; i < 4; ++i) camera.Capture(x, w.tip, w.stick_up, i / 30.0);  // fills the latency ring
  {  // the counter sees allocations
    testing::AllocationCounter self_check;
    std::vector<double> v(1000);
    benchmark_sink = v.data();
    EXPECT_EQ(self_check.count(), 1);
  }
  testing::AllocationCounter counter;
  for (int i = 4; i < 8; ++i) {
    x.row(0).array() += 1e-4;
    camera.Capture(x, w.tip, w.stick_up, i / 30.0);
  }
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace softservo::sim

#include "sim/virtual_camera.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "sim/fast_random.h"
#include "sim/world.h"

namespace softservo::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kMaxWidth = 8192;  // widest image the sensor model takes (the renderer's limit)

// Any unit vector perpendicular to unit d (deterministic choice).
Eigen::Vector3d Perpendicular(const Eigen::Vector3d& d) {
  const Eigen::Vector3d axis = std::abs(d.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  return d.cross(axis).normalized();
}

// Outward unit normal of an embedding's triangle at positions x (boundary triangles
// are outward CCW, EmbedOnSurface keeps their node order).
Eigen::Vector3d TriangleNormal(const EmbeddedPoint& e, const Eigen::Matrix3Xd& x) {
  const Eigen::Vector3d a = x.col(e.nodes[0]), b = x.col(e.nodes[1]), c = x.col(e.nodes[2]);
  const Eigen::Vector3d n = (b - a).cross(c - a);
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::UnitZ();
}

// Deterministic pseudo-random value in [-1, 1] for a table grid vertex.
float Hash01(int i, int j) {
  uint64_t h = static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull ^ (static_cast<uint64_t>(j) + 0x632BE59BD9B4E019ull);
  h ^= h >> 31;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 29;
  return static_cast<float>((h >> 11) * 0x1.0p-53 * 2.0 - 1.0);
}

}  // namespace

Eigen::Isometry3d CameraLookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d view = target - eye;
  if (!(view.norm() > 0)) throw std::invalid_argument("CameraLookAt: eye and target expected distinct, got the same point");
  const Eigen::Vector3d z = view.normalized();
  const Eigen::Vector3d x_raw = z.cross(up);
  if (!(x_raw.norm() > 1e-9 * up.norm()) || !(up.norm() > 0))
    throw std::invalid_argument("CameraLookAt: up expected not parallel to the view direction");
  const Eigen::Vector3d x = x_raw.normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = eye;
  return T;
}

Eigen::Isometry3d DefaultCameraPose() {
  return CameraLookAt(Eigen::Vector3d(0.0, -0.25, 0.45), Eigen::Vector3d(0.0, 0.0, 0.02));
}

void ValidateSensorNoise(const SensorNoise& n) {
  std::ostringstream errors;
  auto check = [&](bool ok, const char* field, const char* expected, double got) {
    if (!ok) errors << "\n  " << field << ": expected " << expected << ", got " << got;
  };
  check(n.depth_noise_per_m >= 0 && std::isfinite(n.depth_noise_per_m), "depth_noise_per_m", ">= 0 [1/m]",
        n.depth_noise_per_m);
  check(n.depth_quantum_m >= 0 && n.depth_quantum_m <= 0.1, "depth_quantum_m", "in [0, 0.1] m", n.depth_quantum_m);
  check(n.max_view_angle_deg > 0 && n.max_view_angle_deg <= 90, "max_view_angle_deg", "in (0, 90] deg",
        n.max_view_angle_deg);
  check(n.edge_jump_m >= 0 && std::isfinite(n.edge_jump_m), "edge_jump_m", ">= 0 m", n.edge_jump_m);
  check(n.color_noise >= 0 && n.color_noise <= 25, "color_noise", "in [0, 25] levels", n.color_noise);
  check(n.drop_probability >= 0 && n.drop_probability < 1, "drop_probability", "in [0, 1)", n.drop_probability);
  check(n.latency_frames >= 0 && n.latency_frames <= 100, "latency_frames", "in [0, 100]", n.latency_frames);
  if (!errors.str().empty()) throw std::invalid_argument("SensorNoise:" + errors.str());
}

SensorModel::SensorModel(const SensorNoise& noise) : noise_(noise) {
  ValidateSensorNoise(noise_);
  color_table_ = std::make_unique<RoundedGaussianTable>(noise_.color_noise);
  normal_ = std::make_unique<QuantileNormalTable>();
}

void SensorModel::Apply(const RgbdFrame& ideal, const std::vector<float>& view_cosine, uint64_t frame_seed,
                        RgbdFrame& out) const {
  const SensorNoise& noise = noise_;
  const int w = ideal.width, h = ideal.height;
  const size_t num_pixels = static_cast<size_t>(w) * h;
  if (ideal.depth_m.size() != num_pixels || ideal.rgb.size() != 3 * num_pixels || view_cosine.size() != num_pixels) {
    std::ostringstream os;
    os << "SensorModel::Apply: expected a " << w << " x " << h << " frame (" << num_pixels
       << " depths, rgb and view cosines), got " << ideal.depth_m.size() << " depths, " << ideal.rgb.size() / 3
       << " rgb pixels, " << view_cosine.size() << " cosines";
    throw std::invalid_argument(os.str());
  }
  if (w > kMaxWidth) throw std::invalid_argument("SensorModel::Apply: image width expected <= 8192, got " + std::to_string(w));
  const RoundedGaussianTable& table = *color_table_;
  const QuantileNormalTable& normal = *normal_;
  Xoshiro256 rng(frame_seed);

  out.width = w;
  out.height = h;
  out.rgb.resize(3 * num_pixels);
  out.depth_m.resize(num_pixels);
  out.depth_mm.resize(num_pixels);

  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float min_cos =
      noise.max_view_angle_deg >= 90 ? -1.0f : static_cast<float>(std::cos(noise.max_view_angle_deg * kPi / 180.0));
  const float jump = static_cast<float>(noise.edge_jump_m);
  const double k = noise.depth_noise_per_m, q = noise.depth_quantum_m, inv_q = q > 0 ? 1.0 / q : 0.0;
  std::array<uint8_t, kMaxWidth> valid;  // of the current row
  std::array<float, kMaxWidth> normal_draws;
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    // 1. masks (branch-free, vectorisable): a surface, not grazing, no depth edge to a
    // 4-neighbour (NaN compares false, so a neighbour without surface is an edge;
    // outside the image a pixel is compared with itself)
    const float* zc = ideal.depth_m.data() + row;
    const float* zu = v > 0 ? zc - w : zc;
    const float* zd = v + 1 < h ? zc + w : zc;
    const float* cs = view_cosine.data() + row;
    for (int u = 0; u < w; ++u) valid[u] = (zc[u] > 0) & (cs[u] >= min_cos);
    if (jump > 0) {
      for (int u = 0; u < w; ++u)
        valid[u] &= (std::abs(zu[u] - zc[u]) <= jump) & (std::abs(zd[u] - zc[u]) <= jump);
      for (int u = 1; u + 1 < w; ++u)
        valid[u] &= (std::abs(zc[u - 1] - zc[u]) <= jump) & (std::abs(zc[u + 1] - zc[u]) <= jump);
      if (w > 1) {
        valid[0] &= std::abs(zc[1] - zc[0]) <= jump;
        valid[w - 1] &= std::abs(zc[w - 2] - zc[w - 1]) <= jump;
      }
    }
    // 2. one normal sample per pixel, missing or not, so masks never shift the stream
    if (k > 0) {
      int u = 0;
      for (; u + 4 <= w; u += 4) {
        const uint64_t bits = rng();
        for (int j = 0; j < 4; ++j) normal_draws[u + j] = normal[static_cast<uint32_t>(bits >> (16 * j))];
      }
      const uint64_t bits = rng();
      for (int j = 0; u < w; ++u, ++j) normal_draws[u] = normal[static_cast<uint32_t>(bits >> (16 * j))];
    } else {
      std::fill(normal_draws.begin(), normal_draws.begin() + w, 0.0f);
    }
    // 3. noise and quantisation; rounding half up by truncation of positive values
    // (std::nearbyint is a slow libm call)
    float* depth_m = out.depth_m.data() + row;
    uint16_t* depth_mm = out.depth_mm.data() + row;
    for (int u = 0; u < w; ++u) {
      const double z = zc[u];
      const double zn = std::max(z + k * z * z * normal_draws[u], 0.0);
      const int mm = std::max(1, static_cast<int>(std::min(1000.0 * zn + 0.5, 65535.0)));
      const float zq = static_cast<float>(q > 0 ? static_cast<double>(static_cast<int64_t>(zn * inv_q + 0.5)) * q : zn);
      depth_mm[u] = valid[u] ? static_cast<uint16_t>(mm) : uint16_t{0};
      depth_m[u] = valid[u] ? zq : nan;
    }
  }
  // colour: four 16-bit table lookups per draw
  const uint8_t* in = ideal.rgb.data();
  uint8_t* o = out.rgb.data();
  const size_t num_values = 3 * num_pixels;
  if (noise.color_noise > 0) {
    size_t i = 0;
    for (; i + 4 <= num_values; i += 4) {
      const uint64_t bits = rng();
      for (int j = 0; j < 4; ++j)
        o[i + j] = static_cast<uint8_t>(std::clamp(int(in[i + j]) + int(table[uint32_t(bits >> (16 * j))]), 0, 255));
    }
    const uint64_t bits = rng();
    for (int j = 0; i < num_values; ++i, ++j)
      o[i] = static_cast<uint8_t>(std::clamp(int(in[i]) + int(table[uint32_t(bits >> (16 * j))]), 0, 255));
  } else {
    std::copy(in, in + num_values, o);
  }
}

VirtualCamera::VirtualCamera(const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& T_world_cam,
                             SensorNoise noise, uint64_t seed, const TetMesh& truth_mesh,
                             const Eigen::Matrix3Xd& truth_rest, const Eigen::Vector3d& feature_rest,
                             double marker_radius, CameraSceneStyle style)
    : intrinsics_(intrinsics),
      T_world_cam_(T_world_cam),
      sensor_(noise),
      style_(style),
      truth_mesh_(truth_mesh),
      rng_(seed),
      renderer_(intrinsics, render::RenderOptions{style.ambient}) {
  if (truth_rest.cols() != truth_mesh.num_nodes()) {
    std::ostringstream os;
    os << "VirtualCamera: truth_rest expected 3 x " << truth_mesh.num_nodes() << " (the truth mesh's nodes), got 3 x "
       << truth_rest.cols();
    throw std::invalid_argument(os.str());
  }
  if (!(marker_radius > 0 && marker_radius <= 0.05))
    throw std::invalid_argument("VirtualCamera: marker_radius expected in (0, 0.05] m, got " +
                                std::to_string(marker_radius));
  if (!(style.stick_radius_m > 0) || !(style.stick_length_m > 0) || !(style.table_half_size_m > 0))
    throw std::invalid_argument("VirtualCamera: stick radius, stick length and table size expected > 0 m");

  scene_.background = style.background;
  scene_.meshes.resize(4);

  // table: a (cells+1)^2 grid at z = 0 with a faint brightness pattern
  {
    render::SceneMesh& m = scene_.meshes[kTableMesh];
    const int cells = 40;
    const int n = cells + 1;
    const double s = style.table_half_size_m;
    m.vertices.resize(3, n * n);
    m.colors.resize(3, n * n);
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const int idx = j * n + i;
        m.vertices.col(idx) = Eigen::Vector3f(static_cast<float>(-s + 2 * s * i / cells),
                                              static_cast<float>(-s + 2 * s * j / cells), 0.0f);
        const float shade = 1.0f + static_cast<float>(style.table_texture) * Hash01(i, j);
        m.colors.col(idx) = (style.table_color * shade).cwiseMax(0.0f).cwiseMin(1.0f);
      }
    for (int j = 0; j < cells; ++j)
      for (int i = 0; i < cells; ++i) {
        const int a = j * n + i;
        m.triangles.push_back({a, a + 1, a + n + 1});
        m.triangles.push_back({a, a + n + 1, a + n});
      }
  }

  // object: boundary faces not lying on the table, compact vertex numbering
  {
    render::SceneMesh& m = scene_.meshes[kObjectMesh];
    m.color = style.object_color;
    std::vector<int32_t> local(truth_mesh.num_nodes(), -1);
    for (const auto& tri : truth_mesh.boundary_triangles) {
      if (truth_rest(2, tri[0]) < style.bottom_z_m && truth_rest(2, tri[1]) < style.bottom_z_m &&
          truth_rest(2, tri[2]) < style.bottom_z_m)
        continue;
      std::array<int32_t, 3> t;
      for (int c = 0; c < 3; ++c) {
        if (local[tri[c]] < 0) {
          local[tri[c]] = static_cast<int32_t>(surface_nodes_.size());
          surface_nodes_.push_back(tri[c]);
        }
        t[c] = local[tri[c]];
      }
      m.triangles.push_back(t);
    }
    if (m.triangles.empty())
      throw std::invalid_argument("VirtualCamera: the truth mesh has no boundary face above bottom_z_m");
    m.vertices.resize(3, static_cast<int>(surface_nodes_.size()));
  }

  // stick: capped cylinder, rings at the tip and at the top, then the two cap centres
  {
    render::SceneMesh& m = scene_.meshes[kStickMesh];
    m.color = style.stick_color;
    const int ns = stick_sectors_;
    m.vertices.setZero(3, 2 * ns + 2);
    for (int i = 0; i < ns; ++i) {
      const int j = (i + 1) % ns;
      m.triangles.push_back({i, j, ns + j});
      m.triangles.push_back({i, ns + j, ns + i});
      m.triangles.push_back({2 * ns, j, i});            // tip cap
      m.triangles.push_back({2 * ns + 1, ns + i, ns + j});  // top cap
    }
  }

  // marker: centre + rings of a disc in the tangent plane at rest, each vertex
  // embedded at its closest point of the truth surface (above the table)
  {
    marker_center_ = EmbedOnSurface(truth_mesh, truth_rest, feature_rest, style.bottom_z_m);
    const Eigen::Vector3d c = marker_center_.Position(truth_rest);
    const Eigen::Vector3d n = TriangleNormal(marker_center_, truth_rest);
    const Eigen::Vector3d t1 = Perpendicular(n), t2 = n.cross(t1);
    marker_normal_ = n, marker_t1_ = t1, marker_t2_ = t2;
    const int rings = 4, sectors = 24;
    marker_points_.push_back(marker_center_);
    marker_disc_.setZero(2, 1 + rings * sectors);
    for (int r = 1; r <= rings; ++r)
      for (int s = 0; s < sectors; ++s) {
        const double angle = 2 * kPi * s / sectors, radius = marker_radius * r / rings;
        const Eigen::Vector3d p = c + radius * (std::cos(angle) * t1 + std::sin(angle) * t2);
        marker_disc_.col(static_cast<int>(marker_points_.size())) = radius * Eigen::Vector2d(std::cos(angle), std::sin(angle));
        marker_points_.push_back(EmbedOnSurface(truth_mesh, truth_rest, p, style.bottom_z_m));
      }
    render::SceneMesh& m = scene_.meshes[kMarkerMesh];
    m.color = style.marker_color;
    m.depth_bias_m = static_cast<float>(style.marker_depth_bias_m);
    m.vertices.resize(3, static_cast<int>(marker_points_.size()));
    auto ring_vertex = [&](int r, int s) { return 1 + (r - 1) * sectors + (s % sectors); };
    for (int s = 0; s < sectors; ++s) m.triangles.push_back({0, ring_vertex(1, s), ring_vertex(1, s + 1)});
    for (int r = 1; r < rings; ++r)
      for (int s = 0; s < sectors; ++s) {
        m.triangles.push_back({ring_vertex(r, s), ring_vertex(r + 1, s), ring_vertex(r + 1, s + 1)});
        m.triangles.push_back({ring_vertex(r, s), ring_vertex(r + 1, s + 1), ring_vertex(r, s + 1)});
      }
  }

  produced_.resize(static_cast<size_t>(sensor_.noise().latency_frames) + 1);
}

void VirtualCamera::UpdateScene(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip,
                                const Eigen::Vector3d& stick_direction) {
  // object
  render::SceneMesh& object = scene_.meshes[kObjectMesh];
  for (size_t j = 0; j < surface_nodes_.size(); ++j) object.vertices.col(j) = truth_x.col(surface_nodes_[j]).cast<float>();
  // marker, lifted along its triangles' current normals
  render::SceneMesh& marker = scene_.meshes[kMarkerMesh];
  if (style_.marker_rigid) {
    // a rigid disc carried by the feature point, keeping its rest orientation: the
    // mass-spring truth creases under the tool (no volume stiffness) and the surface
    // under the marker can turn edge-on to the camera within a few seconds; the marker
    // stands for the point (what perception measures), not for the surface's tilt
    const Eigen::Vector3d c = marker_center_.Position(truth_x);
    for (size_t j = 0; j < marker_points_.size(); ++j) {
      const Eigen::Vector2d q = marker_disc_.col(static_cast<int>(j));
      marker.vertices.col(static_cast<int>(j)) =
          (c + style_.marker_lift_m * marker_normal_ + q.x() * marker_t1_ + q.y() * marker_t2_).cast<float>();
    }
  } else {
    for (size_t j = 0; j < marker_points_.size(); ++j) {
      const EmbeddedPoint& e = marker_points_[j];
      marker.vertices.col(j) = (e.Position(truth_x) + style_.marker_lift_m * TriangleNormal(e, truth_x)).cast<float>();
    }
  }
  // stick (collapsed to a point when hidden: no layout change, nothing drawn)
  render::SceneMesh& stick = scene_.meshes[kStickMesh];
  const int ns = stick_sectors_;
  const double len = stick_direction.norm();
  if (!(len > 0) || !tool_tip.allFinite()) {
    stick.vertices.setZero();
    stick.vertices.colwise() += Eigen::Vector3f(0.0f, 0.0f, -10.0f);  // far below the table
    return;
  }
  const Eigen::Vector3d d = stick_direction / len;
  const Eigen::Vector3d e1 = Perpendicular(d), e2 = d.cross(e1);
  const Eigen::Vector3d top = tool_tip + style_.stick_length_m * d;
  for (int i = 0; i < ns; ++i) {
    const double a = 2 * kPi * i / ns;
    const Eigen::Vector3d r = style_.stick_radius_m * (std::cos(a) * e1 + std::sin(a) * e2);
    stick.vertices.col(i) = (tool_tip + r).cast<float>();
    stick.vertices.col(ns + i) = (top + r).cast<float>();
  }
  stick.vertices.col(2 * ns) = tool_tip.cast<float>();
  stick.vertices.col(2 * ns + 1) = top.cast<float>();
}

const RgbdFrame& VirtualCamera::Capture(const Eigen::Matrix3Xd& truth_x, const Eigen::Vector3d& tool_tip,
                                        const Eigen::Vector3d& stick_direction, double t_s) {
  if (truth_x.cols() != truth_mesh_.num_nodes()) {
    std::ostringstream os;
    os << "VirtualCamera::Capture: truth_x expected 3 x " << truth_mesh_.num_nodes() << ", got 3 x " << truth_x.cols();
    throw std::invalid_argument(os.str());
  }
  // the capture's two draws, always made (see the header)
  const uint64_t frame_seed = rng_();
  const double drop_draw = UniformOpen01(rng_());

  UpdateScene(truth_x, tool_tip, stick_direction);
  for (size_t m = 0; m < hidden_.size(); ++m)  // hidden: moved far below the table (no layout change)
    if (hidden_[m]) scene_.meshes[m].vertices.setConstant(-10.0f);
  renderer_.Render(scene_, T_world_cam_, ideal_);
  ideal_.index = captures_;
  ideal_.stamp_s = t_s;
  const size_t ring = produced_.size();
  RgbdFrame& frame = produced_[static_cast<size_t>(captures_) % ring];
  sensor_.Apply(ideal_, renderer_.ViewCosine(), frame_seed, frame);
  frame.index = captures_;
  frame.stamp_s = t_s;

  // delivery: latency, then drops
  const int64_t latency = sensor_.noise().latency_frames;
  const RgbdFrame& candidate =
      captures_ >= latency ? produced_[static_cast<size_t>(captures_ - latency) % ring] : produced_[0];
  last_dropped_ = delivered_any_ && drop_draw < sensor_.noise().drop_probability;
  if (!last_dropped_) {
    delivered_.width = candidate.width;
    delivered_.height = candidate.height;
    delivered_.rgb = candidate.rgb;  // same sizes after the first: no allocation
    delivered_.depth_m = candidate.depth_m;
    delivered_.depth_mm = candidate.depth_mm;
    delivered_.index = candidate.index;
    delivered_.stamp_s = candidate.stamp_s;
    delivered_any_ = true;
  }
  ++captures_;
  return delivered_;
}

}  // namespace softservo::sim

#include "sim/scenario.h"

#include <algorithm>
#include <cmath>

namespace softservo {

sim::SensorNoise CameraImageNoise(const CameraScenario& cam) {
  if (!cam.noise) return sim::SensorNoise::None();
  sim::SensorNoise noise;
  noise.depth_noise_per_m = cam.depth_std_at_half_m / (0.5 * 0.5);  // std = k z^2
  noise.depth_quantum_m = cam.depth_quantisation;
  noise.max_view_angle_deg = cam.grazing_deg;
  noise.color_noise = cam.color_std;
  return noise;
}

Eigen::Vector3d SurfacePoint(const Scenario& s, const Eigen::Vector2d& xy) {
  if (s.shape == ObjectShape::kSlab) return {xy.x(), xy.y(), s.size.z()};
  const double q = 1.0 - std::pow(xy.x() / s.size.x(), 2) - std::pow(xy.y() / s.size.y(), 2);
  return {xy.x(), xy.y(), s.size.z() * std::sqrt(std::max(0.0, q))};
}

}  // namespace softservo

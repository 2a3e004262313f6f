#include "core/task/coarse_task.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/model/embedding.h"

namespace softservo {

PerceptionConfig CameraPerception(const Eigen::Vector3d& crop_min, const Eigen::Vector3d& crop_max,
                                  const StickGeometry& stick, double marker_radius) {
  PerceptionConfig pc;
  pc.marker_radius_m = marker_radius;
  pc.stick_length_m = stick.length + kStickRemovalAbove;  // (the default 0.25 m stick: 0.5 m, exactly)
  pc.crop_min_m = crop_min;
  pc.crop_max_m = crop_max;
  pc.voxel_leaf_m = 0.003;  // ~5k object points: the correction's ICP and matching stay cheap
  // the half ball covers ~40k pixels at 0.5 m; a few hundred points above the table are
  // the far table's depth-noise tail (std ~3 mm at 0.7 m), not an object
  pc.object_min_points = 1000;
  return pc;
}

// The controller's model, with the paper's numerical mass; no weight by default (its
// rest shape is the object as seen lying on the table, already carrying its weight).
CoarseTask BuildCoarseTask(const CoarseTaskSpec& spec, TetMesh mesh) {
  CoarseTask c;
  c.spec = spec;
  c.mesh = std::move(mesh);
  const std::vector<int32_t> fixed = NodesBelow(c.mesh.nodes, 0, spec.fixed_below_x);
  c.manipulated_node = NearestBoundaryNode(c.mesh, c.mesh.nodes, spec.manipulated_point);
  if (c.mesh.nodes(0, c.manipulated_node) < spec.fixed_below_x)
    throw std::runtime_error("/task/manipulated_xy_mm: the manipulated point lies in the fixed region");
  std::vector<int32_t> tools{c.manipulated_node};
  for (size_t k = 0; k < spec.more_manipulated_points.size(); ++k) {
    const int node = NearestBoundaryNode(c.mesh, c.mesh.nodes, spec.more_manipulated_points[k]);
    const std::string at = "/task/manipulated/" + std::to_string(k + 1);
    if (c.mesh.nodes(0, node) < spec.fixed_below_x)
      throw std::runtime_error(at + ": the manipulated point lies in the fixed region");
    if (std::find(tools.begin(), tools.end(), node) != tools.end())
      throw std::runtime_error(at + ": the tool's nearest coarse node " + std::to_string(node) +
                               " is another tool's; expected tools on distinct nodes (move them apart)");
    tools.push_back(node);
    c.more_manipulated_nodes.push_back(node);
  }
  c.model = std::make_unique<MsmModel>(BuildMsmModel(c.mesh, spec.params, fixed, tools));
  c.setup.model = c.model.get();
  c.setup.state = MakeRestState(*c.model);
  // the feature: its image in the model, a point of its surface
  c.setup.feature = EmbedOnSurface(c.mesh, c.mesh.nodes, spec.feature_point, kTableClearance);
  c.setup.target = spec.target;
  for (const Eigen::Vector3d& p : spec.more_feature_points)
    c.setup.more_features.push_back(EmbedOnSurface(c.mesh, c.mesh.nodes, p, kTableClearance));
  c.setup.more_targets = spec.more_targets;
  c.setup.feature_weights = spec.feature_weights;
  return c;
}

}  // namespace softservo

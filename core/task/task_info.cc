#include "core/task/task_info.h"

#include <cstdio>
#include <string>

namespace softservo {
namespace {

std::string RestHash(const MsmState& rest) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(HashState(rest)));
  return hex;
}

}  // namespace

nlohmann::json StabilityInfo(const StabilityReport& r) {
  return {{"ok", r.ok},
          {"per_node_margin", r.worst_margin},
          {"per_node_ok", r.per_node_ok},
          {"spectral_margin", r.spectral_margin},
          {"spectral_ok", r.spectral_ok},
          {"max_stable_dt_s", r.max_stable_dt},
          {"paper_k_limit_n_per_m", r.paper_k_limit},
          {"paper_criterion_ok", r.paper_criterion_ok}};
}

nlohmann::json CoarseTaskInfo(const CoarseTask& c) {
  const EmbeddedPoint& f = c.setup.feature;
  return {{"nodes", c.mesh.num_nodes()},
          {"tets", c.mesh.num_tets()},
          {"springs", c.mesh.num_edges()},
          {"node_mass_g", 1e3 * c.model->mass[0]},
          {"damping_ns_per_m", c.model->damping[0]},
          {"dt_s", c.model->dt},
          {"fixed_nodes", c.model->fixed.size()},
          {"manipulated_node", c.manipulated_node},
          // the task's identity (softservo compare checks two runs share it): the feature's
          // embedding and the rest shape's hash (HashState: every node's position)
          {"feature", {{"nodes", {f.nodes[0], f.nodes[1], f.nodes[2]}}, {"weights", {f.weights[0], f.weights[1], f.weights[2]}}}},
          {"rest_state_hash", RestHash(c.setup.state)},
          {"stability", StabilityInfo(c.model->stability)}};
}

}  // namespace softservo

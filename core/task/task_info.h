// What a built coarse task is, as the JSON of a run's summary.json (`model.coarse`) and
// of a rig's: its sizes, its numbers, its stability, and its identity — the feature's
// embedding and the rest shape's hash — by which `softservo compare` checks that two
// runs share one task. A description of values, no I/O.
#pragma once

#include <nlohmann/json.hpp>

#include "core/model/msm.h"
#include "core/task/coarse_task.h"

namespace softservo {

// nodes, tets, springs, node_mass_g, damping_ns_per_m, dt_s, fixed_nodes,
// manipulated_node, feature {nodes, weights}, rest_state_hash, stability.
nlohmann::json CoarseTaskInfo(const CoarseTask& task);

// A model's stability check (StabilityReport) as JSON (the coarse model's, the truth's).
nlohmann::json StabilityInfo(const StabilityReport& report);

}  // namespace softservo

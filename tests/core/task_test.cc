// The coarse task (core/task): the target as one value — a fixed desired point, or the
// first observed feature - e(0) in the control frame as given — and the task built on a
// mesh the same way for every command.
#include "core/task/coarse_task.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "core/model/embedding.h"
#include "core/task/target.h"
#include "core/task/task_info.h"
#include "tests/sim/box_mesh.h"

namespace softservo {
namespace {

using ::testing::HasSubstr;

const Eigen::Vector3d kE0(0.035, -0.030, 0.010);         // [m] L-F's e(0)
const Eigen::Vector3d kSeen(0.0101, 0.0022, 0.0398);    // [m] a first observed feature

// From the first observation: x_f^des = x_f(first) - e(0), exactly, with e(0) as given
// (a mirrored rule, x_f + e(0), or one that rotated e(0), gives another point); nothing
// is known before the observation.
TEST(TaskTarget, FromTheFirstObservationIsTheFeatureMinusTheInitialError) {
  const TaskTarget target = DesiredFromFirstObservation{kE0};
  EXPECT_FALSE(KnownDesired(target).has_value());
  const Eigen::Vector3d desired = DesiredAt(target, kSeen);
  EXPECT_EQ(desired, Eigen::Vector3d(kSeen.x() - kE0.x(), kSeen.y() - kE0.y(), kSeen.z() - kE0.z()));
  EXPECT_LT((kSeen - desired - kE0).norm(), 1e-15) << "the first frame's error is e(0) itself";
  const Eigen::Vector3d other = kSeen + Eigen::Vector3d(0.001, 0, 0);
  EXPECT_LT((DesiredAt(target, other) - desired - (other - kSeen)).norm(), 1e-15) << "it follows the observation";
  const FixedDesired resolved = ResolveTarget(target, kSeen);
  EXPECT_EQ(resolved.point, desired);
}

// A fixed desired point ignores the observation: the same point whatever is seen first,
// known before any observation, and resolving it changes nothing.
TEST(TaskTarget, AFixedPointIgnoresTheObservation) {
  const Eigen::Vector3d point(-0.020, 0.005, 0.040);
  const TaskTarget target = FixedDesired{point};
  ASSERT_TRUE(KnownDesired(target).has_value());
  EXPECT_EQ(*KnownDesired(target), point);
  EXPECT_EQ(DesiredAt(target, kSeen), point);
  EXPECT_EQ(DesiredAt(target, -kSeen), point);
  EXPECT_EQ(ResolveTarget(target, kSeen).point, point);
}

// A small task on a 60 x 40 x 30 mm box: the nodes below fixed_below_x fixed, the
// boundary node nearest the manipulated point manipulated, the feature embedded on the
// top surface at its point, the target and the state at rest handed to the loop's setup.
CoarseTaskSpec BoxTask() {
  CoarseTaskSpec spec;
  spec.params.stiffness = Eigen::Vector3d(30, 10, 30);
  spec.params.damping = 0.35;
  spec.params.dt = 1.0 / 600;
  spec.fixed_below_x = -0.02;
  spec.manipulated_point = Eigen::Vector3d(0.021, 0.001, 0.031);
  spec.feature_point = Eigen::Vector3d(-0.004, 0.002, 0.030);
  spec.target = DesiredFromFirstObservation{kE0};
  spec.stick = {.radius = 0.004, .length = 0.25};
  return spec;
}

TEST(CoarseTask, BuiltOnAMeshFromItsSpec) {
  const TetMesh mesh = testing::MakeBoxMesh(0.03, 0.02, 0.03, 6, 4, 3);
  const CoarseTaskSpec spec = BoxTask();
  const CoarseTask task = BuildCoarseTask(spec, mesh);
  ASSERT_NE(task.model, nullptr);
  EXPECT_EQ(task.setup.model, task.model.get());
  EXPECT_EQ(task.manipulated_node, NearestBoundaryNode(mesh, mesh.nodes, spec.manipulated_point));
  EXPECT_TRUE(task.mesh.nodes.col(task.manipulated_node).isApprox(Eigen::Vector3d(0.02, 0, 0.03)))
      << task.mesh.nodes.col(task.manipulated_node).transpose();
  ASSERT_EQ(task.model->manipulated.size(), 1u);
  EXPECT_EQ(task.model->manipulated[0], task.manipulated_node);
  EXPECT_EQ(task.model->fixed, NodesBelow(mesh.nodes, 0, spec.fixed_below_x));
  EXPECT_FALSE(task.model->fixed.empty());
  EXPECT_LT((task.setup.feature.Position(task.setup.state.x) - spec.feature_point).norm(), 1e-12);
  EXPECT_EQ(task.setup.state.x, task.model->rest_position);
  ASSERT_TRUE(std::holds_alternative<DesiredFromFirstObservation>(task.setup.target));
  EXPECT_EQ(std::get<DesiredFromFirstObservation>(task.setup.target).initial_error, kE0);
  EXPECT_EQ(task.model->dt, spec.params.dt);
  EXPECT_EQ(task.model->damping[0], spec.params.damping);
  const nlohmann::json info = CoarseTaskInfo(task);
  EXPECT_EQ(info["manipulated_node"], task.manipulated_node);
  EXPECT_EQ(info["nodes"], mesh.num_nodes());
  EXPECT_EQ(info["fixed_nodes"], task.model->fixed.size());
  EXPECT_EQ(info["rest_state_hash"].get<std::string>().size(), 16u);
}

TEST(CoarseTask, AManipulatedPointInTheFixedRegionIsRefused) {
  CoarseTaskSpec spec = BoxTask();
  spec.manipulated_point = Eigen::Vector3d(-0.03, 0, 0.03);
  try {
    BuildCoarseTask(spec, testing::MakeBoxMesh(0.03, 0.02, 0.03, 6, 4, 3));
    FAIL() << "expected a refusal";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("/task/manipulated_xy_mm: the manipulated point lies in the fixed region"));
  }
}

// Perception's settings for camera sensing: the stick removed over its length plus
// kStickRemovalAbove (the default 0.25 m stick: 0.5 m), the crop box and the marker's
// radius as given.
TEST(CoarseTask, CameraPerceptionFromTheCropBoxAndTheStick) {
  const PerceptionConfig c = CameraPerception(Eigen::Vector3d(-0.08, -0.06, 0.002), Eigen::Vector3d(0.09, 0.06, 0.12),
                                              StickGeometry{.radius = 0.006, .length = 0.18}, 0.005);
  EXPECT_EQ(c.stick_length_m, 0.18 + kStickRemovalAbove);
  EXPECT_EQ(c.marker_radius_m, 0.005);
  EXPECT_EQ(c.crop_min_m, Eigen::Vector3d(-0.08, -0.06, 0.002));
  EXPECT_EQ(c.crop_max_m, Eigen::Vector3d(0.09, 0.06, 0.12));
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  EXPECT_EQ(CameraPerception(zero, zero, StickGeometry{.radius = 0.004, .length = 0.25}, 0.006).stick_length_m, 0.5);
}

}  // namespace
}  // namespace softservo

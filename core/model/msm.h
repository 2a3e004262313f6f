// Mass-spring model (MSM) of the paper, equations (1)-(4).
//
//   m_i a_i = f_s,i + f_D,i + f_G,i + f_g,i + f_c,i                     (1)
//   f_s,i   = sum_j K_ij (|x_i - x_j| - l0_ij) (x_j - x_i)/|x_j - x_i|  (2)
//   f_D,i   = -D_v v_i,  f_G,i = weight_i,  f_g,i = table support,  f_c,i = constraint
//   v <- v + dt f/m;  x <- x + dt v          (semi-implicit Euler, (3)-(4))
//
// K_ij = diag(kx, ky, kz) multiplies the force vector component-wise, as (2) is
// written. With kx != ky != kz the spring force is not the gradient of a potential
// (its Jacobian (12) is K S with S symmetric, K S is not), so energy conservation is
// only a property of the isotropic model; the anisotropic one is still dissipative
// through D_v in practice.
//
// Mass and gravity (see docs/findings.md#mass-and-gravity): each node carries an inertial
// mass m_i (what (3) divides by) and, separately, a weight w_i (the gravity force).
// The paper's coarse model uses a numerical mass m_1 = D_v^2/(4 k_max) ~ 1.02 g per
// node - chosen for numerical stability, not the object's mass (7103 nodes x 1 g =
// 7.2 kg for a ~0.9 kg ball). Giving it that weight crushes the ball, so weight is
// set from a physical density (weight_i = rho V_i g, lumped volumes) or off.
//
// Immutable model + mutable state + free step functions; scratch allocated up front,
// nothing allocated inside a step. The spring force (2) and its tangent (12) are written
// once, in core/model/spring_kernel.{h,cc}.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <array>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/mesh/tet_mesh.h"
#include "core/util/enum_names.h"

namespace softservo {

enum class NodeKind : uint8_t { kFree = 0, kFixed = 1, kManipulated = 2 };

// Parameters from which an MsmModel is built. Units SI.
struct MsmParams {
  Eigen::Vector3d stiffness{30.0, 10.0, 30.0};  // [N/m] K = diag(kx, ky, kz), every spring
  // Optional per-spring multiplier of K (num_springs), for non-uniform "truth" objects.
  std::vector<double> spring_stiffness_scale;
  double node_mass = 0.0;   // [kg] inertial mass m_1 per node; <= 0: derived, see below
  double damping = 0.35;    // [N s/m] D_v; < 0: 2 sqrt(m_1 k_max) (paper II-B)
  // If node_mass <= 0 and damping > 0: m_1 = D_v^2 / (4 k_max) (paper: D_v = 2 sqrt(m_1 k_max)).
  double weight_density = 0.0;                  // [kg/m^3] weight_i = rho V_i g; 0: no gravity
  Eigen::Vector3d gravity{0.0, 0.0, -9.81};     // [m/s^2]
  bool table = true;                            // support plane z = table_z, normal +z
  double table_z = 0.0;                         // [m]
  double table_stiffness = 0.0;                 // [N/m] per node penalty; <= 0: 4 k_max
  double dt = 1.0 / 600.0;                      // [s] model step
  double divergence_radius = 1.0;               // [m] a node this far from rest = fault
};

// Result of the stability check made when a model is built.
//
// Semi-implicit Euler on a linear mode m u'' = -lambda m u - D u' has the amplification
// matrix [[1-a, -b],[dt(1-a), 1-b]] (a = dt D/m, b = dt^2 lambda), stable iff
// b + 2a < 4. Two bounds on lambda are checked:
//  1. per node (sufficient): lambda_i <= Gershgorin row bound of M^-1 dF/dx at rest,
//     (sum_j k_max,ij [2 if j free else 1] + k_table) / m_i; with D = 0 this is the
//     the bound dt^2 2 sum_j k_ij / m_i < 4.
//  2. spectral: lambda_max of M^-1 dF/dx at rest by power iteration (deterministic
//     start), +5 % safety margin, + k_table / m. Gershgorin is very pessimistic on
//     tetrahedral meshes (nodes with ~20 springs, most of them nearly orthogonal to any
//     given mode), so a model failing bound 1 is accepted when it passes bound 2 and
//     the report says so. A model failing both is refused.
// The check assumes D_i/m_i uniform (true for the paper's homogeneous model).
struct StabilityReport {
  double worst_margin = 0.0;   // max over nodes of dt^2 lambda_i + 2 dt D_i/m_i (bound 1)
  int worst_node = -1;
  bool per_node_ok = false;    // bound 1 passes on every node
  double spectral_lambda = 0.0;  // [1/s^2] estimate of lambda_max(M^-1 K), incl. margin
  double spectral_margin = 0.0;  // dt^2 lambda + 2 dt D/m (bound 2)
  bool spectral_ok = false;
  double max_stable_dt = 0.0;  // [s] largest dt for the bound that decides (1 if it passes, else 2)
  double per_node_max_dt = 0.0;  // [s] largest dt for bound 1
  // The paper's criterion k_max < m_1 / (pi^2 dt^2), reported for comparison.
  double paper_k_limit = 0.0;  // [N/m] m_min / (pi^2 dt^2)
  bool paper_criterion_ok = false;
  bool ok = false;
  std::string Describe() const;
};

class MsmBuildError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct MsmModel {
  int num_nodes = 0;
  int num_springs = 0;
  double dt = 0.0;                        // [s]
  Eigen::Matrix3Xd rest_position;         // [m] (3 x num_nodes)
  std::vector<int32_t> spring_a, spring_b;  // node indices, (num_springs)
  Eigen::VectorXd rest_length;            // [m] (num_springs)
  Eigen::Matrix3Xd spring_k;              // [N/m] diag of K_ij (3 x num_springs)
  Eigen::VectorXd mass;                   // [kg] inertial (num_nodes)
  Eigen::VectorXd inv_mass;               // [1/kg] 0 on fixed and manipulated nodes
  Eigen::VectorXd damping;                // [N s/m] D_v per node (num_nodes)
  Eigen::Matrix3Xd weight;                // [N] constant gravity force (3 x num_nodes)
  std::vector<NodeKind> kind;             // (num_nodes)
  std::vector<int32_t> manipulated;       // manipulated node indices
  std::vector<int32_t> fixed;             // fixed node indices
  bool table = false;
  double table_z = 0.0;                   // [m]
  double table_stiffness = 0.0;           // [N/m]
  double divergence_radius = 1.0;         // [m]
  double k_max = 0.0;                     // [N/m]
  StabilityReport stability;
};

// Builds and validates a model. `fixed` and `manipulated` are node indices (disjoint).
// Throws MsmBuildError naming the parameter, or the node and bound when unstable,
// unless `allow_unstable` (tests only: shows the bound is meaningful).
MsmModel BuildMsmModel(const TetMesh& mesh, const MsmParams& params,
                       const std::vector<int32_t>& fixed, const std::vector<int32_t>& manipulated,
                       bool allow_unstable = false);

// Same from raw springs (used by the 1-D chain and single-spring tests).
MsmModel BuildMsmModelFromSprings(const Eigen::Matrix3Xd& rest_position,
                                  const std::vector<std::array<int32_t, 2>>& springs,
                                  const Eigen::VectorXd& node_volume, const MsmParams& params,
                                  const std::vector<int32_t>& fixed,
                                  const std::vector<int32_t>& manipulated,
                                  bool allow_unstable = false);

StabilityReport CheckStability(const MsmModel& model);

// Nodes whose rest position satisfies `axis` coordinate < threshold (axis 0,1,2).
std::vector<int32_t> NodesBelow(const Eigen::Matrix3Xd& rest_position, int axis, double threshold);

enum class FaultKind : uint8_t { kNone = 0, kNonFinite, kDivergence, kDegenerateSpring };
inline constexpr EnumName<FaultKind> kFaultKindNames[] = {{FaultKind::kNone, "none"},
                                                          {FaultKind::kNonFinite, "non-finite"},
                                                          {FaultKind::kDivergence, "divergence"},
                                                          {FaultKind::kDegenerateSpring, "degenerate-spring"}};
static_assert(NamesEveryValue(kFaultKindNames));
constexpr const char* FaultKindName(FaultKind kind) { return NameOf(kFaultKindNames, kind); }

struct Fault {
  FaultKind kind = FaultKind::kNone;
  int64_t step = -1;  // step index at which it was detected
  int node = -1;      // node (or spring for kDegenerateSpring)
  explicit operator bool() const { return kind != FaultKind::kNone; }
  std::string Describe() const;
};

struct MsmState {
  double t = 0.0;           // [s]
  int64_t step = 0;         // substeps taken
  Eigen::Matrix3Xd x;       // [m] positions (3 x num_nodes)
  Eigen::Matrix3Xd v;       // [m/s] velocities (3 x num_nodes)
  Fault fault;              // first fault; once set, steps do nothing
};

MsmState MakeRestState(const MsmModel& model);

// Scratch for the force pass; sized once from the model.
struct MsmScratch {
  Eigen::Matrix3Xd force;  // [N] (3 x num_nodes)
  explicit MsmScratch(const MsmModel& model) : force(3, model.num_nodes) {}
};

// Total force on every node at `x`, `v` (springs (2), damping, weight, table,
// constraint) into `force`. `constraint_force` may be null. `spring_alpha` (may be null;
// resized to num_springs if needed) receives alpha_s = (|d_s| - l0_s) / |d_s| of every
// spring (not meaningful for a zero-length spring): the propagation's tangent pass
// takes it instead of a sqrt and a division. The springs are the plain reference of
// core/model/spring_kernel.h. Returns the index of a zero-length spring, or -1.
int ComputeForces(const MsmModel& model, const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& v,
                  const Eigen::Matrix3Xd* constraint_force, Eigen::Matrix3Xd& force,
                  Eigen::VectorXd* spring_alpha = nullptr);

// (2) summed over `springs` (springs of `node`) at x: the force the springs exert on the
// node [N] (the truth's force sensor: the force on the tool tip).
Eigen::Vector3d SpringForceOnNode(const MsmModel& model, const Eigen::Matrix3Xd& x, int node,
                                  const std::vector<int32_t>& springs);

// One semi-implicit Euler substep (3)-(4). Manipulated nodes are kinematic: their
// positions during this substep are those in state.x; `manipulated_next` (3 x M, may
// be null = stay) gives their positions at t + dt. Fixed nodes never move.
// Returns false (and records state.fault) on a non-finite or diverging state.
bool StepMsm(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd* manipulated_next,
             const Eigen::Matrix3Xd* constraint_force, MsmScratch& scratch);

// The integration half of StepMsm: applies `force` (from ComputeForces) to free nodes,
// moves manipulated nodes, checks finiteness/divergence. StepMsm = ComputeForces + this.
bool IntegrateStep(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& force,
                   const Eigen::Matrix3Xd* manipulated_next);

// Imposes manipulated node positions now (3 x M), velocities from the jump over dt.
void SetManipulatedPositions(const MsmModel& model, MsmState& state, const Eigen::Matrix3Xd& pos);

// Energies [J]: kinetic, spring potential (isotropic-K meaning; for anisotropic K the
// potential uses per-axis k as 0.5 k (l - l0)^2 with k = |K d/|d||), gravity and table.
struct Energy {
  double kinetic = 0, spring = 0, gravity = 0, table = 0;
  double total() const { return kinetic + spring + gravity + table; }
};
Energy ComputeEnergy(const MsmModel& model, const MsmState& state);

// The settling test of Settle (propagation.h): every node's speed below v_tol [m/s],
// checked after every kSettleCheckSteps steps.
constexpr int kSettleCheckSteps = 50;
bool SettledAt(const MsmState& state, double v_tol);

// FNV-1a hash of the bytes of t, x, v: bit-identical states give equal hashes.
uint64_t HashState(const MsmState& state);

}  // namespace softservo

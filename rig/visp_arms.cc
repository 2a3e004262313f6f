// The ViSP arms of rig/visp_arms.h. ViSP's headers stay in this file.
#include "rig/visp_arms.h"

#include "rig/timed_arm.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <thread>
#include <visp3/core/vpConfig.h>
#include <visp3/core/vpException.h>
#include <visp3/core/vpThetaUVector.h>
#include <visp3/robot/vpSimulatorViper850.h>
#include <visp3/robot/vpViper850.h>
#ifdef VISP_HAVE_VIPER850
#include <visp3/robot/vpRobotViper850.h>
#endif

namespace softservo::rig {
namespace {

vpHomogeneousMatrix ToVisp(const Eigen::Isometry3d& X) {
  vpHomogeneousMatrix M;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) M[i][j] = X.matrix()(i, j);
  return M;
}

vpColVector ToVisp(const Eigen::VectorXd& v) {
  vpColVector c(static_cast<unsigned>(v.size()));
  for (int i = 0; i < v.size(); ++i) c[i] = v[i];
  return c;
}

Eigen::VectorXd FromVisp(const vpColVector& c) {
  Eigen::VectorXd v(c.size());
  for (unsigned i = 0; i < c.size(); ++i) v[i] = c[i];
  return v;
}

Eigen::Vector3d Translation(const vpHomogeneousMatrix& M) { return {M[0][3], M[1][3], M[2][3]}; }

// q5: the spherical wrist's middle joint (s5 = 0 is the singularity vpViper's inverse
// kinematics handles apart, joints 4 and 6 aligned)
constexpr int kViperWristJoint = 4;

// The kinematics the three arms share: the model (with the stick as eMc), the mount in
// b, the joint limits (the model's, narrowed by the mount's).
class ViperKinematics {
 public:
  ViperKinematics(const ArmMount& mount, const vpViper& limits_from) : mount_(mount) {
    model_.set_eMc(ToVisp(mount.eMc));
    q_min_ = FromVisp(limits_from.getJointMin());
    q_max_ = FromVisp(limits_from.getJointMax());
    for (const JointRange& r : mount.joint_limits) {
      if (r.joint < 0 || r.joint >= q_min_.size()) throw ArmError("joint limit for joint " + std::to_string(r.joint + 1) + ": the Viper 850 has 6");
      q_min_[r.joint] = std::max(q_min_[r.joint], r.min_rad);
      q_max_[r.joint] = std::min(q_max_[r.joint], r.max_rad);
    }
  }
  Eigen::Vector3d Tip(const vpColVector& q) const { return mount_.X_b_ref * Translation(model_.get_fMc(q)); }
  Eigen::Vector3d Stick(const vpColVector& q) const {
    vpHomogeneousMatrix fMe;
    model_.get_fMe(q, fMe);
    const Eigen::Vector3d d = Translation(fMe) - Translation(model_.get_fMc(q));
    return (mount_.X_b_ref.linear() * d).normalized();
  }
  ArmJoints Joints(const vpColVector& q) const { return {FromVisp(q), q_min_, q_max_, kViperWristJoint}; }
  // the tip frame in b
  Eigen::Isometry3d TipPose(const vpColVector& q) const {
    const vpHomogeneousMatrix fMc = model_.get_fMc(q);
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) X.matrix()(i, j) = fMc[i][j];
    return mount_.X_b_ref * X;
  }
  // The joint velocities that give the tip the twist (v_b, w_b): the flange moves with
  // v_e = v - w x (tip - flange) (in the reference frame), q' = fJe+ [v_e; w].
  vpColVector JointVelocity(const vpColVector& q, const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) const {
    const Eigen::Matrix3d R = mount_.X_b_ref.linear().transpose();
    const Eigen::Vector3d w = R * w_b;
    vpHomogeneousMatrix fMe;
    model_.get_fMe(q, fMe);
    const Eigen::Vector3d v_e = R * v_b - w.cross(Translation(model_.get_fMc(q)) - Translation(fMe));
    vpColVector t(6, 0.0);
    for (int i = 0; i < 3; ++i) t[i] = v_e[i], t[3 + i] = w[i];
    vpMatrix J;
    model_.get_fJe(q, J);
    return J.pseudoInverse() * t;
  }
  // [v; 0] in the arm's reference frame
  vpColVector Twist(const Eigen::Vector3d& v_b) const {
    const Eigen::Vector3d v = mount_.X_b_ref.linear().transpose() * v_b;
    vpColVector t(6, 0.0);
    for (int i = 0; i < 3; ++i) t[i] = v[i];
    return t;
  }
  void Clamp(vpColVector& q) const {
    for (unsigned i = 0; i < q.size(); ++i) q[i] = std::clamp(q[i], q_min_[i], q_max_[i]);
  }
  const vpViper850& model() const { return model_; }

 private:
  ArmMount mount_;
  vpViper850 model_;
  Eigen::VectorXd q_min_, q_max_;
};

class KinematicArm final : public Arm {
 public:
  explicit KinematicArm(const ArmMount& mount)
      : kin_(mount, vpViper850()), q_(ToVisp(mount.q_home)), read_only_(mount.read_only) {
    kin_.model().get_fMe(q_, target_);
  }
  std::string Name() const override { return "kinematic"; }
  void SetTipVelocity(const Eigen::Vector3d& v_b) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (read_only_) throw ArmError(kReadOnly);
    if (stopped_.load()) throw ArmError("kinematic arm: stopped");
    v_ = v_b;
    w_.setZero();
  }
  void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (read_only_) throw ArmError(kReadOnly);
    if (stopped_.load()) throw ArmError("kinematic arm: stopped");
    v_ = v_b;
    w_ = w_b;
  }
  // Without a turn, the flange's pose follows its target (the orientation where the last
  // turn left it, the position moved by the commanded velocity): Euler substeps of h <= 1 ms along J+ [v; 0], then Newton
  // steps onto the target, so that the tip makes the commanded motion to round-off
  // (Euler alone misses it by ~3e-5 of the motion and turns the stick). A target the
  // joint limits make unreachable is moved to the pose reached.
  void Wait(double dt) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if ((v_.isZero() && w_.isZero()) || stopped_.load()) return;
    const int n = std::max(1, static_cast<int>(std::ceil(dt / kMaxSubstep - 1e-9)));
    const double h = dt / n;
    if (!w_.isZero()) {  // turning: the tip's twist, the joints' velocity anew each substep
      for (int k = 0; k < n && !stopped_.load(); ++k) {
        q_ += h * kin_.JointVelocity(q_, v_, w_);
        kin_.Clamp(q_);
      }
      kin_.model().get_fMe(q_, target_);  // the pose reached is the next target
      return;
    }
    const vpColVector twist = kin_.Twist(v_);
    for (int i = 0; i < 3; ++i) target_[i][3] += dt * twist[i];
    vpMatrix J;
    for (int k = 0; k < n && !stopped_.load(); ++k) {  // (a stop ends the motion at its substep)
      kin_.model().get_fJe(q_, J);
      q_ += h * (J.pseudoInverse() * twist);
      kin_.Clamp(q_);
    }
    vpHomogeneousMatrix fMe;
    bool reached = false;
    for (int k = 0; k < kNewtonSteps && !reached; ++k) {
      kin_.model().get_fMe(q_, fMe);
      const vpThetaUVector turn(target_.getRotationMatrix() * fMe.getRotationMatrix().inverse());
      vpColVector error(6);
      for (int i = 0; i < 3; ++i) error[i] = target_[i][3] - fMe[i][3], error[3 + i] = turn[i];
      reached = error.frobeniusNorm() < kReached;
      if (reached) break;
      kin_.model().get_fJe(q_, J);
      q_ += J.pseudoInverse() * error;
      kin_.Clamp(q_);
    }
    if (!reached) kin_.model().get_fMe(q_, target_);
  }
  bool RealTime() const override { return false; }
  Eigen::Vector3d TipPosition() override {
    std::lock_guard<std::mutex> lock(mutex_);
    return kin_.Tip(q_);
  }
  Eigen::Vector3d StickDirection() override {
    std::lock_guard<std::mutex> lock(mutex_);
    return kin_.Stick(q_);
  }
  ArmJoints Joints() override {
    std::lock_guard<std::mutex> lock(mutex_);
    return kin_.Joints(q_);
  }
  Eigen::Isometry3d TipPose() override {
    std::lock_guard<std::mutex> lock(mutex_);
    return kin_.TipPose(q_);
  }
  // lock-free: the flag alone stops the motion (Wait integrates nothing after it)
  void Stop() noexcept override { stopped_.store(true); }
  Eigen::Vector3d LastCommand() const override {
    if (stopped_.load()) return Eigen::Vector3d::Zero();
    std::lock_guard<std::mutex> lock(mutex_);
    return v_;
  }

 private:
  static constexpr double kMaxSubstep = 1e-3;  // [s]
  static constexpr int kNewtonSteps = 8;
  static constexpr double kReached = 1e-13;  // [m, rad] the pose error a Newton step ends
  static constexpr const char* kReadOnly = "kinematic: made to read poses only (ArmMount::read_only): not moved";
  ViperKinematics kin_;
  mutable std::mutex mutex_;  // q_, v_, w_
  vpColVector q_;
  const bool read_only_;
  vpHomogeneousMatrix target_;  // the flange's, in the arm's reference frame
  Eigen::Vector3d v_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d w_ = Eigen::Vector3d::Zero();  // [rad/s] b
  std::atomic<bool> stopped_{false};
};

// vpSimulatorViper850 without a display, its joints set directly (positioning never
// returned here: docs/architecture.md, rig/).
class HeadlessViper850 : public vpSimulatorViper850 {
 public:
  HeadlessViper850() : vpSimulatorViper850(false) {}
  using vpRobotWireFrameSimulator::set_artCoord;
};

// Paces an arm in wall time: Wait(dt) returns dt after the previous Wait returned.
class WallPacer {
 public:
  void Wait(double dt) {
    const auto now = std::chrono::steady_clock::now();
    if (!started_) last_ = now, started_ = true;
    const auto deadline = last_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(dt));
    if (deadline > now) std::this_thread::sleep_until(deadline);
    last_ = std::max(deadline, now);
  }

 private:
  bool started_ = false;
  std::chrono::steady_clock::time_point last_;
};

// What the simulator and the real robot share: velocity in REFERENCE_FRAME, joints read
// back, STATE_STOP. `Robot` is vpSimulatorViper850 or vpRobotViper850.
//
// Single-threaded: every call that reaches the robot (setVelocity, getPosition,
// setRobotState) comes from the arm's driver thread (the TimedArm its factory wraps it
// in, rig/timed_arm.h), the stop too, so no two driver calls overlap. Wait (the pacer)
// and LastCommand, which make no driver call, come from the caller's thread.
template <class Robot>
class ViperRobotArm final : public Arm {
 public:
  ViperRobotArm(std::unique_ptr<Robot> robot, const ArmMount& mount, std::string name)
      : robot_(std::move(robot)), kin_(mount, *robot_), name_(std::move(name)), read_only_(mount.read_only) {
    // (read only: left in the state the driver starts in, STATE_STOP; its joints are read
    // while the operator jogs the arm)
    if (!read_only_) robot_->setRobotState(vpRobot::STATE_VELOCITY_CONTROL);
  }
  ~ViperRobotArm() override { Stop(); }
  std::string Name() const override { return name_; }
  void SetTipVelocity(const Eigen::Vector3d& v_b) override {
    RefuseIfReadOnly();
    if (stopped_.load()) throw ArmError(name_ + ": stopped");
    robot_->setVelocity(vpRobot::REFERENCE_FRAME, kin_.Twist(v_b));
    std::lock_guard<std::mutex> lock(v_mutex_);
    v_ = v_b;
  }
  // turning: joint velocities from the Jacobian at the measured joints (held until the
  // next command, as the linear command is)
  void SetTipTwist(const Eigen::Vector3d& v_b, const Eigen::Vector3d& w_b) override {
    if (w_b.isZero()) return SetTipVelocity(v_b);
    RefuseIfReadOnly();
    if (stopped_.load()) throw ArmError(name_ + ": stopped");
    robot_->setVelocity(vpRobot::ARTICULAR_FRAME, kin_.JointVelocity(ReadJoints(), v_b, w_b));
    std::lock_guard<std::mutex> lock(v_mutex_);
    v_ = v_b;
  }
  Eigen::Isometry3d TipPose() override { return kin_.TipPose(ReadJoints()); }
  void Wait(double dt) override { pacer_.Wait(dt); }
  bool RealTime() const override { return true; }
  Eigen::Vector3d TipPosition() override { return kin_.Tip(ReadJoints()); }
  Eigen::Vector3d StickDirection() override { return kin_.Stick(ReadJoints()); }
  ArmJoints Joints() override { return kin_.Joints(ReadJoints()); }
  void Stop() noexcept override {
    stopped_.store(true);
    if (read_only_) return;  // (never moved: nothing to stop, and the operator's jog is left alone)
    try {
      robot_->setVelocity(vpRobot::REFERENCE_FRAME, vpColVector(6, 0.0));
      robot_->setRobotState(vpRobot::STATE_STOP);
    } catch (...) {  // the driver's own stop is all that is left
    }
    std::lock_guard<std::mutex> lock(v_mutex_);
    v_.setZero();
  }
  Eigen::Vector3d LastCommand() const override {
    std::lock_guard<std::mutex> lock(v_mutex_);
    return v_;
  }

 private:
  void RefuseIfReadOnly() const {
    if (read_only_) throw ArmError(name_ + ": made to read poses only (ArmMount::read_only): not moved");
  }
  vpColVector ReadJoints() {
    vpColVector q;
    robot_->getPosition(vpRobot::ARTICULAR_FRAME, q);
    return q;
  }

  std::unique_ptr<Robot> robot_;
  ViperKinematics kin_;
  std::string name_;
  mutable std::mutex v_mutex_;  // v_ (LastCommand comes from any thread)
  Eigen::Vector3d v_ = Eigen::Vector3d::Zero();  // [m/s] b, the velocity the robot holds
  std::atomic<bool> stopped_{false};
  const bool read_only_;
  WallPacer pacer_;
};

// The arm behind its driver thread.
template <class Robot>
std::unique_ptr<Arm> Driven(std::unique_ptr<Robot> robot, const ArmMount& mount, const char* name) {
  return std::make_unique<TimedArm>(std::make_unique<ViperRobotArm<Robot>>(std::move(robot), mount, name),
                                    kDriverCallTimeoutS);
}

}  // namespace

Eigen::VectorXd Viper850HomeJoints() {
  Eigen::VectorXd q(6);
  q << 0, -1.45, 3.35, 0, 1.45, 0;
  return q;
}

ArmMount PlaceViper850(const Eigen::Vector3d& tip_b, const Eigen::Vector3d& stick_direction_b, double stick_length_m,
                       Eigen::VectorXd q_home) {
  ArmMount mount;
  mount.q_home = std::move(q_home);
  const Eigen::Vector3d d = stick_direction_b.normalized();
  // the base faces the tip: its x axis along the stick's horizontal part, toward the tip
  const double yaw = std::atan2(-d.y(), -d.x());
  const Eigen::Matrix3d R_b_ref = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  vpViper850 model;
  vpHomogeneousMatrix fMe;
  model.get_fMe(ToVisp(mount.q_home), fMe);
  Eigen::Matrix3d R_ref_e;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R_ref_e(i, j) = fMe[i][j];
  // tip = flange - L d (in b); eMc's translation in the flange's frame, its rotation none
  const Eigen::Vector3d t_e = -(R_b_ref * R_ref_e).transpose() * (stick_length_m * d);
  mount.eMc = Eigen::Isometry3d::Identity();
  mount.eMc.translation() = t_e;
  const Eigen::Vector3d flange_b = R_b_ref * Translation(fMe);
  mount.X_b_ref = Eigen::Isometry3d::Identity();
  mount.X_b_ref.linear() = R_b_ref;
  mount.X_b_ref.translation() = tip_b + stick_length_m * d - flange_b;
  return mount;
}

namespace {
// vpViper850's Denavit-Hartenberg parameters (protected in vpViper).
struct Viper850Geometry : vpViper850 {
  double ShoulderHeight() const { return d1; }
  double WristReach() const { return a1 + a2 + std::hypot(a3, d4); }
};
}  // namespace

ArmReach Viper850Reach(const ArmMount& mount) {
  const Viper850Geometry model;
  vpHomogeneousMatrix wMe;
  model.get_wMe(wMe);
  ArmReach reach;
  reach.shoulder_b = mount.X_b_ref * Eigen::Vector3d(0, 0, model.ShoulderHeight());
  reach.wrist_reach_m = model.WristReach();
  reach.radius_m = reach.wrist_reach_m + Translation(wMe).norm() + mount.eMc.translation().norm();
  return reach;
}

std::unique_ptr<Arm> MakeKinematicArm(const ArmMount& mount) { return std::make_unique<KinematicArm>(mount); }

std::unique_ptr<Arm> MakeViperSimArm(const ArmMount& mount) {
  try {
    auto robot = std::make_unique<HeadlessViper850>();
    robot->setVerbose(false);
    robot->set_eMc(ToVisp(mount.eMc));
    robot->set_artCoord(ToVisp(mount.q_home));
    return Driven(std::move(robot), mount, "viper850-sim");
  } catch (const vpException& e) {
    throw ArmError(std::string("viper850-sim: ") + e.what());
  }
}

bool Viper850DriverBuilt() {
#ifdef VISP_HAVE_VIPER850
  return true;
#else
  return false;
#endif
}

std::unique_ptr<Arm> MakeViper850Arm(const ArmMount& mount) {
#ifdef VISP_HAVE_VIPER850
  try {
    // (vpRobotViper850 installs its own signal handlers, which SIGKILL the process: the
    // caller installs the program's again, tools/signals.h)
    auto robot = std::make_unique<vpRobotViper850>();
    robot->init(vpViper850::TOOL_CUSTOM, ToVisp(mount.eMc));
    return Driven(std::move(robot), mount, "viper850");
  } catch (const vpException& e) {
    throw ArmError(std::string("viper850: ") + e.what());
  }
#else
  (void)mount;
  throw ArmError(
      "viper850: this build has no vpRobotViper850 (ViSP without VISP_HAVE_VIPER850: it needs Inria's Viper 850 "
      "controller library; see README.md, \"On a real rig\")");
#endif
}

}  // namespace softservo::rig

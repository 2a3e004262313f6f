#include "rig/calibration.h"

#include <fcntl.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpImage.h>
#include <visp3/core/vpImageConvert.h>
#include <visp3/detection/vpDetectorAprilTag.h>
#include <visp3/vision/vpHandEyeCalibration.h>

namespace softservo::rig {
namespace {

vpHomogeneousMatrix ToVisp(const Eigen::Isometry3d& X) {
  vpHomogeneousMatrix M;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) M[r][c] = X.linear()(r, c);
    M[r][3] = X.translation()(r);
  }
  return M;
}

Eigen::Isometry3d FromVisp(const vpHomogeneousMatrix& M) {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R(r, c) = M[r][c];
    t(r) = M[r][3];
  }
  // re-orthonormalise (ViSP's matrices are orthonormal to ~1e-15; Eigen's Isometry
  // assumes exactly)
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  X.translation() = t;
  return X;
}

// Runs f with the process's stdout sent to /dev/null (ViSP's solver prints its
// iterations there).
template <typename F>
auto WithoutStdout(F&& f) {
  std::cout.flush();
  std::fflush(stdout);
  const int saved = dup(STDOUT_FILENO);
  const int null_fd = open("/dev/null", O_WRONLY);
  if (saved >= 0 && null_fd >= 0) dup2(null_fd, STDOUT_FILENO);
  struct Restore {
    int saved, null_fd;
    ~Restore() {
      std::cout.flush();
      std::fflush(stdout);
      if (saved >= 0) {
        dup2(saved, STDOUT_FILENO);
        close(saved);
      }
      if (null_fd >= 0) close(null_fd);
    }
  } restore{saved, null_fd};
  return f();
}

}  // namespace

Eigen::Vector2d PoseDifference(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B) {
  const Eigen::Isometry3d D = A.inverse() * B;
  return {1e3 * D.translation().norm(), Eigen::AngleAxisd(D.linear()).angle() * 180.0 / M_PI};
}

TagDetection DetectTag(const RgbdFrame& frame, const CameraIntrinsics& intrinsics, const TagSpec& spec) {
  TagDetection out;
  const size_t pixels = static_cast<size_t>(frame.width) * frame.height;
  if (frame.width != intrinsics.width || frame.height != intrinsics.height || frame.rgb.size() != 3 * pixels) {
    out.reason = "image of " + std::to_string(frame.width) + " x " + std::to_string(frame.height) +
                 " px does not match the intrinsics' " + std::to_string(intrinsics.width) + " x " +
                 std::to_string(intrinsics.height);
    return out;
  }
  vpImage<unsigned char> grey(static_cast<unsigned>(frame.height), static_cast<unsigned>(frame.width));
  vpImageConvert::RGBToGrey(const_cast<unsigned char*>(frame.rgb.data()), grey.bitmap, static_cast<unsigned>(pixels));
  vpCameraParameters cam;
  cam.initPersProjWithoutDistortion(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy);
  vpDetectorAprilTag detector(vpDetectorAprilTag::TAG_36h11, vpDetectorAprilTag::HOMOGRAPHY_VIRTUAL_VS);
  detector.setAprilTagQuadDecimate(1.0f);
  detector.setAprilTagNbThreads(1);
  std::vector<vpHomogeneousMatrix> poses;
  detector.detect(grey, spec.size_m, cam, poses);
  const std::vector<int> ids = detector.getTagsId();
  out.tags_seen = static_cast<int>(ids.size());
  int found_at = -1;
  for (size_t i = 0; i < ids.size(); ++i) {
    if (ids[i] != spec.id) continue;
    if (found_at >= 0) {
      out.reason = "tag36h11 id " + std::to_string(spec.id) + " seen twice";
      return out;
    }
    found_at = static_cast<int>(i);
  }
  if (found_at < 0 || static_cast<size_t>(found_at) >= poses.size()) {
    out.reason = "tag36h11 id " + std::to_string(spec.id) + " not found (" + std::to_string(ids.size()) +
                 " other tags seen)";
    return out;
  }
  out.found = true;
  out.X_ct = FromVisp(poses[static_cast<size_t>(found_at)]);
  return out;
}

void EyeToHandResiduals(const std::vector<Eigen::Isometry3d>& X_be, const std::vector<Eigen::Isometry3d>& X_ct,
                        EyeToHandResult& result) {
  const size_t n = X_be.size();
  std::vector<Eigen::Isometry3d> X_et(n);
  Eigen::Vector3d t_sum = Eigen::Vector3d::Zero();
  Eigen::Vector4d q_sum = Eigen::Vector4d::Zero();
  for (size_t i = 0; i < n; ++i) {
    X_et[i] = X_be[i].inverse() * result.X_bc * X_ct[i];
    t_sum += X_et[i].translation();
    Eigen::Quaterniond q(X_et[i].linear());
    if (i > 0 && q.coeffs().dot(Eigen::Quaterniond(X_et[0].linear()).coeffs()) < 0) q.coeffs() *= -1;
    q_sum += q.coeffs();
  }
  result.X_et = Eigen::Isometry3d::Identity();
  result.X_et.linear() = Eigen::Quaterniond(q_sum).normalized().toRotationMatrix();
  result.X_et.translation() = t_sum / static_cast<double>(n);
  double t2 = 0, r2 = 0;
  result.max_residual_translation_mm = result.max_residual_rotation_deg = 0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d d = PoseDifference(result.X_et, X_et[i]);
    t2 += d(0) * d(0);
    r2 += d(1) * d(1);
    result.max_residual_translation_mm = std::max(result.max_residual_translation_mm, d(0));
    result.max_residual_rotation_deg = std::max(result.max_residual_rotation_deg, d(1));
  }
  result.views = static_cast<int>(n);
  result.residual_translation_mm = std::sqrt(t2 / n);
  result.residual_rotation_deg = std::sqrt(r2 / n);
}

EyeToHandResult SolveEyeToHand(const std::vector<Eigen::Isometry3d>& X_be, const std::vector<Eigen::Isometry3d>& X_ct) {
  EyeToHandResult result;
  result.views = static_cast<int>(X_be.size());
  if (X_be.size() != X_ct.size() || X_be.size() < 3) {
    result.reason = "needs at least 3 views with a tool pose and a tag pose each (got " +
                    std::to_string(X_be.size()) + " tool poses, " + std::to_string(X_ct.size()) + " tag poses)";
    return result;
  }
  std::vector<vpHomogeneousMatrix> cMo, eMr;
  for (size_t i = 0; i < X_be.size(); ++i) {
    cMo.push_back(ToVisp(X_ct[i]));
    eMr.push_back(ToVisp(X_be[i].inverse()));  // eye-to-hand: eMr in place of rMe
  }
  vpHomogeneousMatrix rMc;
  const int code = WithoutStdout([&] { return vpHandEyeCalibration::calibrate(cMo, eMr, rMc); });
  if (code != 0) {
    result.reason = "vpHandEyeCalibration::calibrate failed (code " + std::to_string(code) +
                    "): the tool rotations must span two non-parallel axes";
    return result;
  }
  result.ok = true;
  result.X_bc = FromVisp(rMc);
  EyeToHandResiduals(X_be, X_ct, result);
  return result;
}

}  // namespace softservo::rig

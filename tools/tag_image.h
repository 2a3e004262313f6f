// A printed AprilTag in a rendered image, for the simulated calibration (docs/commands.md#calibrate):
// the tag (libapriltag's own bitmap of tag36h11 #id, with its white border) is a flat
// square at a pose in the camera frame, drawn by projecting its corners with the pinhole
// intrinsics and warping the bitmap (OpenCV, bilinear, coverage-weighted edges) over the
// colour image. Depth is left as it is (the detector reads the colour image only).
//
// Tag frame t (ViSP's, as vpDetectorAprilTag returns it): origin at the tag's centre, x
// right and y up on the printed face, z out of it (a tag facing the camera has X_ct's z
// against the optical axis: X_ct's rotation is a half turn about x). size_m is the side of
// the black square (ViSP's tag size); the white border makes the plate 10/8 of it.
// OpenCV and libapriltag only in tag_image.cc.
#pragma once

#include <Eigen/Geometry>

#include "core/perception/rgbd.h"

namespace softservo {

// Draws the tag into frame.rgb (frame.width x frame.height, 8-bit RGB). Returns false
// (nothing drawn) when a corner of the plate is behind the camera or the plate is not
// entirely inside the image.
bool DrawAprilTag(RgbdFrame& frame, const CameraIntrinsics& intrinsics, const Eigen::Isometry3d& X_ct, double size_m,
                  int id);

}  // namespace softservo

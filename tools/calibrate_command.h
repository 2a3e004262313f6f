// `softservo calibrate --views DIR | --simulate SCENARIO --poses N --out calib.json [...]`:
// eye-to-hand calibration (docs/commands.md#calibrate; rig/calibration.h) from saved views, or end to
// end on the virtual camera.
#pragma once

#include <CLI/CLI.hpp>

namespace softservo {

// Registers the `calibrate` subcommand. With --views DIR: DIR/views.json (intrinsics, tag,
// views: an image file and the tool pose X_be the robot reported) and its images. With
// --simulate (and --save-views DIR to write such a folder): the scenario's virtual camera
// (its true pose /camera/eye_mm -> /camera/target_mm, its intrinsics and image noise)
// renders a tag36h11 carried by the tool at N tool poses; the tag is detected, the poses
// (optionally perturbed: --pose-noise-mm/-deg, the robot's kinematic error) are solved for
// the camera's pose and the calibration file is written with its residuals and its error
// against the true pose. Exit codes: 0 done, 2 bad input, 3 the calibration failed (too few
// views with the tag, a degenerate set of poses), 4 built without ViSP.
void AddCalibrateCommand(CLI::App& app);

}  // namespace softservo

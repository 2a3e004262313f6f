// `softservo replay SESSION --out DIR`: a recorded session run offline (docs/commands.md#record).
#pragma once

#include <CLI/CLI.hpp>

namespace softservo {

// Registers the `replay` subcommand: checks the whole session (every frame's record and
// images; a bad one: exit 2 with the frame and the file), rebuilds the session's scenario
// (config.json: the coarse model, the law, the loop), and runs the loop on the recorded
// frames through the same camera sensing with the recorded camera pose, desired point,
// tool tips and forces; Act returns the recorded tool displacement. Writes
// DIR/commands.csv (per frame: the recorded and the replayed command, their difference),
// DIR/timeseries.csv and DIR/summary.json (the replayed loop's, with
// max_command_diff_mps). Exit codes: 0 replayed (whatever the difference), 2 bad session
// or arguments, 3 the replay could not be set up.
void AddReplayCommand(CLI::App& app);

}  // namespace softservo

// `softservo run ... --record SESSION` (docs/commands.md#record): the simulated camera's frames,
// as perception saw them, with the tool pose, force and command of each frame, written
// into a session folder (rig/session.h) that `softservo replay` runs offline.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "rig/session.h"
#include "sim/experiment.h"
#include "sim/scenario.h"

namespace softservo {

// Why the scenario cannot be recorded ("" if it can): it needs the camera, and the
// camera's 1 mm depth quantisation (a session stores depth as 16-bit mm), and a new folder.
std::string RecordRefusal(const Scenario& scenario, const std::string& session_dir);

// The recording of one run: its writer and the backend the loop runs against (the
// experiment's world, recorded).
struct RunRecording {
  std::unique_ptr<rig::SessionWriter> writer;
  std::unique_ptr<rig::RecordingBackend> backend;
  nlohmann::json Summary() const;  // for summary.json: folder, frames, write time
  std::string dir;
};

// Starts the recording of `exp` (camera sensing) into `dir`: session.json, config.json.
std::unique_ptr<RunRecording> StartRunRecording(const std::string& dir, const Scenario& scenario, SimulatedRun& exp,
                                                const std::string& config_text);

}  // namespace softservo

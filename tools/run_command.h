// `softservo run SCENARIO.json --out DIR [--set /pointer=value ...]`
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

namespace softservo {

struct RunOptions {
  std::string scenario;
  std::string out;
  std::vector<std::string> overrides;
  std::string cache_dir;
  bool overwrite = false;
  bool quiet = false;
  bool vtu = false;  // also write the meshes' start and end states as .vtu
  bool video = false;  // also write video.mp4 of the camera's view (needs /sensing = camera)
  int threads = 0;     // worker threads of the loop (0: the CPUs this process may use)
  std::string record;  // --record SESSION: store every camera frame for `softservo replay` (tools/run_recording.h)
};

// Exit codes: 0 run done (whatever its status), 2 bad input (nothing written),
// 3 the run could not be set up or written (a summary with status "error" is left
// when the folder could be made), 130 interrupted (summary written).
int RunScenario(const RunOptions& options);

void AddRunCommand(CLI::App& app);

}  // namespace softservo

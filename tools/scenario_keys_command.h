// `softservo scenario-keys [--docs FILE]`: the scenario key table (scenario/scenario_keys.h)
// as Markdown on stdout, or written into FILE (docs/scenario.md) between its markers.
#pragma once

#include <CLI/CLI.hpp>

namespace softservo {

// Exit codes: 0 done; 3 FILE could not be read, lacks the markers or could not be written.
void AddScenarioKeysCommand(CLI::App& app);

}  // namespace softservo

// `softservo scan SCENARIO --out FILE.msh|FILE.vtu [--views N] [--set /pointer=value ...]`
#pragma once

#include <CLI/CLI.hpp>

namespace softservo {

// Registers the `scan` subcommand: settles the scenario's truth, scans it with the
// virtual RGB-D camera from --views poses (default 4: the scenario's camera and three
// more around the object), reconstructs the closed surface and meshes it at
// /coarse/nodes (tools/scan.h); writes the mesh (.msh: MSH 4.1 ASCII; .vtu) and prints
// the volumes (scan vs settled truth), node and tet counts and the time per stage.
// Exit codes: 0 done, 2 bad input (invalid scenario, unsupported --out), 3 the scan failed.
void AddScanCommand(CLI::App& app);

}  // namespace softservo

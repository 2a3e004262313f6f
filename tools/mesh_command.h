// `softservo mesh`: generate a mesh with Gmsh, or convert/validate a .msh file.
#pragma once

#include <CLI/CLI.hpp>

namespace softservo {

// Registers the `mesh` subcommand on `app`:
//   softservo mesh --shape half-ellipsoid|slab --nodes N [--size a,b,c] [--cache DIR]
//                  --out FILE.msh|FILE.vtu
//   softservo mesh --in FILE.msh --out FILE.msh|FILE.vtu
// --size is in mm (half-ellipsoid: semi-axes; slab: full extents). Prints node, tet,
// spring (edge) and boundary-node counts and the volume in cm^3. .msh output is MSH 4.1
// ASCII. Errors are printed to stderr and reported as CLI::RuntimeError(2) (exit code 2).
void AddMeshCommand(CLI::App& app);

}  // namespace softservo

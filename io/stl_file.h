// STL files of closed surfaces (core/mesh/closed_surface.h), for viewing a scan's surface.
#pragma once

#include <string>

#include "core/mesh/closed_surface.h"

namespace softservo::io {

// Writes the surface as binary STL [m] (for viewing; temp file + rename). Throws
// std::runtime_error naming the path if it cannot be written.
void WriteStl(const std::string& path, const ClosedSurface& surface);

}  // namespace softservo::io

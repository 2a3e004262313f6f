// The version recorded in every run summary and sweep: PROJECT_VERSION + git describe
// of the source tree at build time (cmake/version.cmake), e.g. "0.1.0+be04af4-dirty".
#pragma once

namespace softservo {
const char* SoftservoVersion();
}

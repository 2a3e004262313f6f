#include "tools/version.h"

#include "softservo_version.h"  // generated in the build tree at every build

namespace softservo {
const char* SoftservoVersion() { return SOFTSERVO_VERSION; }
}  // namespace softservo

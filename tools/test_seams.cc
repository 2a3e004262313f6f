#include "tools/test_seams.h"

#include <cstdlib>

namespace softservo::test_seams {

void CrashRunIfRequested(const std::filesystem::path& run_out) {
  if (const char* crash = std::getenv("SOFTSERVO_TEST_CRASH_RUN");
      crash && *crash && run_out.lexically_normal().filename() == crash)
    std::abort();
}

}  // namespace softservo::test_seams

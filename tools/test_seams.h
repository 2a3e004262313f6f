// Test seams: behaviour that exists only for the test suite, in one place, named as such.
// Each is inert unless its environment variable is set; tests/tools/*.sh set them.
#pragma once

#include <filesystem>

namespace softservo::test_seams {

// $SOFTSERVO_TEST_CRASH_RUN=<run_id>: a `softservo run` whose --out folder is named
// <run_id> aborts (SIGABRT, no summary) here, as a crash would. Called right after
// config.json is written. Used by tests/tools/sweep_test.sh and slurm_cluster.sh to check
// that a sweep records a crashed run as such and goes on (docs/sweep.md, "Test hook").
void CrashRunIfRequested(const std::filesystem::path& run_out);

}  // namespace softservo::test_seams

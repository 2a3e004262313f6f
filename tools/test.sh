#!/usr/bin/env bash
# Build softservo (Release, with benchmarks) and run its CTest suite.
#
#   tools/test.sh                      # build dir <repo>/build
#   SOFTSERVO_BUILD_DIR=/tmp/b tools/test.sh
#   tools/test.sh -L unit              # extra arguments go to ctest
#
# Installs missing Debian packages first (tools/install-deps.sh; ~0.1 s when
# nothing is missing). Re-runnable: configure and build are incremental.
# Tests labelled `rig` (real robot + camera) never run here.
# The last line printed is CTest's summary; the exit code is CTest's.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${SOFTSERVO_BUILD_DIR:-$repo/build}"
jobs="$(nproc 2>/dev/null || echo 2)"

cd "$repo"
"$repo/tools/install-deps.sh"

echo "test.sh: configuring $build (Release, SOFTSERVO_BUILD_BENCH=ON)"
cmake -S "$repo" -B "$build" -DCMAKE_BUILD_TYPE=Release \
  -DSOFTSERVO_BUILD_TESTS=ON -DSOFTSERVO_BUILD_BENCH=ON

echo "test.sh: building with -j$jobs"
cmake --build "$build" --parallel "$jobs"

echo "test.sh: running ctest (label 'rig' excluded)"
cd "$build"
# CTest prints its label-time summary, total time and the list of failed tests
# after the "N% tests passed, M tests failed out of K" line; hold that line back
# and print it last, so it closes the output. Exit with CTest's own code.
set +e
ctest --output-on-failure -j"$jobs" --timeout 1500 --label-exclude '^rig$' "$@" 2>&1 |
  awk '/^[0-9]+% tests passed, [0-9]+ tests? failed out of [0-9]+/ { summary = $0; next }
       { print; fflush() }
       END { if (summary != "") print summary }'
rc=${PIPESTATUS[0]}
exit "$rc"

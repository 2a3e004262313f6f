#!/usr/bin/env bash
# Install softservo's build/test dependencies (Debian 12 packages).
#
# Idempotent and fast: every package is checked with dpkg-query first, and apt
# is only touched (apt-get update + install) when something is missing.
# Runs as root directly; otherwise through sudo when sudo exists.
#
# Usage: tools/install-deps.sh [-q]      (-q: print nothing when all is present)
set -euo pipefail

# One package per line; add a dependency by adding one line here.
PACKAGES=(
  cmake                 # build system (>= 3.25, top-level CMakeLists.txt); ships ctest
  g++                   # C++20 compiler
  make                  # default CMake generator
  ninja-build           # optional faster generator (cmake -G Ninja)
  git                   # `git describe` version string recorded in run summaries
  libeigen3-dev         # Eigen 3.4: all linear algebra (models, controllers, FEM)
  libgmsh-dev           # Gmsh C++ API: meshing + .msh I/O (io/, `softservo mesh`)
  libssl-dev            # OpenSSL libcrypto: SHA-256 of resolved scenarios (io/digest.cc)
  libcli11-dev          # CLI11: the softservo command-line parser
  nlohmann-json3-dev    # nlohmann/json: scenarios, config.json, summary.json
  libgtest-dev          # GoogleTest: the CTest suite (tests/)
  libgmock-dev          # GoogleMock: matchers/mocks in the test suite
  libbenchmark-dev      # Google Benchmark: bench/ (SOFTSERVO_BUILD_BENCH=ON)
  python3               # /usr/bin/python3: plots and the outcome test
  python3-matplotlib    # tools/plot_run.py, run with /usr/bin/python3 (Debian's python)
  libpcl-dev            # PCL: point clouds, RANSAC plane, prism, ICP (core/perception)
  libopencv-dev         # OpenCV: marker detection, background subtraction, video (core/perception, tools)
  libapriltag-dev       # AprilTag: tag36h11 bitmaps drawn for the simulated calibration (tools/tag_image.cc)
  libosmesa6-dev        # OSMesa: off-screen OpenGL rendering of the virtual camera (render/)
  libvisp-dev           # ViSP 3.5: the rig's Viper 850 arms (kinematics, simulator) and ATI Net F/T (rig/)
  libnanoflann-dev      # nanoflann: kd-trees for the correction's ICP and correspondences
  slurm-wlm             # Slurm: the sweep's cluster backend, tested on a localhost cluster
  munge                 # MUNGE: Slurm's authentication daemon
)

quiet=0
[[ "${1:-}" == "-q" ]] && quiet=1

say() { if [[ $quiet -eq 0 ]]; then echo "install-deps: $*"; fi; }
die() { echo "install-deps: ERROR: $*" >&2; exit 1; }

command -v dpkg-query >/dev/null 2>&1 || die "dpkg-query not found: this script supports Debian/Ubuntu only."

missing=()
for pkg in "${PACKAGES[@]}"; do
  status="$(dpkg-query -W -f='${db:Status-Status}' "$pkg" 2>/dev/null || true)"
  [[ "$status" == "installed" ]] || missing+=("$pkg")
done

if [[ ${#missing[@]} -eq 0 ]]; then
  say "all ${#PACKAGES[@]} packages present, nothing to install."
  exit 0
fi

SUDO=()
if [[ "$(id -u)" -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1; then
    SUDO=(sudo)
  else
    die "not root and sudo not found; install these packages as root: ${missing[*]}"
  fi
fi

export DEBIAN_FRONTEND=noninteractive
echo "install-deps: installing ${#missing[@]} missing package(s): ${missing[*]}"
# apt's chatter goes to a log; its tail is shown if apt fails.
log="$(mktemp "${TMPDIR:-/tmp}/softservo-install-deps.XXXXXX.log")"
apt_fail() {
  echo "install-deps: ---- last lines of $log ----" >&2
  tail -n 40 "$log" >&2 || true
  die "$1"
}
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q >>"$log" 2>&1 \
  || apt_fail "'apt-get update' failed (network or apt sources?). Missing: ${missing[*]}"
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
  apt-get install -y -q --no-install-recommends "${missing[@]}" >>"$log" 2>&1 \
  || apt_fail "'apt-get install' failed for: ${missing[*]}"

# Verify: apt can exit 0 while a package stays unconfigured.
still=()
for pkg in "${missing[@]}"; do
  status="$(dpkg-query -W -f='${db:Status-Status}' "$pkg" 2>/dev/null || true)"
  [[ "$status" == "installed" ]] || still+=("$pkg")
done
[[ ${#still[@]} -eq 0 ]] || die "still not installed after apt-get: ${still[*]}"
echo "install-deps: installed: ${missing[*]} (apt log: $log)"

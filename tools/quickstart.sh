#!/usr/bin/env bash
# Quickstart: build softservo and run the paper's hardest case (L-F: large
# deformation, manipulated point far from the feature), simulated with oracle
# sensing, with the proposed approach (PA) and the PID baseline, then plot both.
#
#   tools/quickstart.sh              # everything (build + two runs + plot)
#   tools/quickstart.sh --dry-run    # check paths and print the commands only
#
# Environment:
#   SOFTSERVO_BUILD_DIR  build folder (default <repo>/build)
#   QUICKSTART_SET       extra scenario overrides for quick trials, space separated,
#                        each passed as `--set ITEM`, e.g.
#                        QUICKSTART_SET="/run/duration_s=5 /controller/gain=2"
#
# Outputs (replaced on every run): results/quickstart/L-F-pa/, results/quickstart/L-F-pid/,
# results/quickstart/L-F.png, results/quickstart/report.md (+ plots/).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${SOFTSERVO_BUILD_DIR:-$repo/build}"
jobs="$(nproc 2>/dev/null || echo 2)"
py=/usr/bin/python3
out_root="results/quickstart"
cases=(L-F-pa L-F-pid)

dry=0
case "${1:-}" in
  "") ;;
  -n|--dry-run) dry=1 ;;
  -h|--help) sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
  *) echo "quickstart: unknown argument '$1' (try --help)" >&2; exit 2 ;;
esac

die() { echo "quickstart: ERROR: $*" >&2; exit 1; }
run() {  # print a command, then run it unless --dry-run
  { printf 'quickstart: +'; printf ' %q' "$@"; printf '\n'; } >&2
  if [[ $dry -eq 0 ]]; then "$@"; fi
}

cd "$repo"

# Check inputs before spending minutes on a build.
for c in "${cases[@]}"; do
  [[ -f "scenarios/paper/$c.json" ]] \
    || die "scenario file missing: $repo/scenarios/paper/$c.json (needed for the $c run)"
done
[[ -f tools/plot_run.py ]] || die "missing $repo/tools/plot_run.py"
[[ -x "$py" ]] || die "$py not found (plots use Debian's python3 + python3-matplotlib)"

set_args=()
read -r -a set_items <<<"${QUICKSTART_SET:-}"
for item in "${set_items[@]}"; do
  [[ "$item" == "--set" ]] && continue   # accept "--set /a=1 --set /b=2" too
  [[ "$item" == /*=* ]] || die "QUICKSTART_SET item '$item' is not /json/pointer=value"
  set_args+=(--set "$item")
done

if [[ $dry -eq 1 ]]; then
  echo "quickstart: dry run: paths OK ($repo, build dir $build); commands:"
fi
run "$repo/tools/install-deps.sh"
run cmake -S "$repo" -B "$build" -DCMAKE_BUILD_TYPE=Release
run cmake --build "$build" --parallel "$jobs" --target softservo

exe="$build/tools/softservo"
[[ $dry -eq 1 || -x "$exe" ]] || die "build finished but $exe is not there"

run mkdir -p "$out_root"
for c in "${cases[@]}"; do
  echo "quickstart: running $c (simulated; this takes a few minutes)"
  rc=0
  run "$exe" run "scenarios/paper/$c.json" --out "$out_root/$c" --overwrite "${set_args[@]}" || rc=$?
  [[ $rc -eq 0 ]] || die "softservo run of scenarios/paper/$c.json failed (exit $rc)"
done

png="$out_root/L-F.png"
echo "quickstart: plotting"
table="$(mktemp)"
trap 'rm -f "$table"' EXIT
run "$py" tools/plot_run.py "$out_root/L-F-pa" "$out_root/L-F-pid" --out "$png" \
  --title "L-F: PA vs PID (simulated, oracle sensing)" --table >"$table" \
  || die "plot_run.py failed"
# the same two runs as the harness reports a sweep: Table I rows beside the paper's
run "$exe" report "$out_root" -q || die "softservo report $out_root failed"
[[ $dry -eq 1 ]] && exit 0

echo
cat "$table"
echo
echo "quickstart: outputs:"
for c in "${cases[@]}"; do
  echo "  $repo/$out_root/$c/  (config.json, timeseries.csv, summary.json)"
done
echo "  $repo/$png"
echo "  $repo/$out_root/report.md  (softservo report: the L-F row of Table I beside the paper's, plots in plots/)"

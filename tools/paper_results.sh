#!/usr/bin/env bash
# Regenerate results/paper/ from the paper's sweeps: run each sweep (resumable: a sweep
# interrupted or run before keeps its finished runs), write its report into
# results/paper/NAME/, keep each run's summary.json and run.json there, then the report
# over Table I and Fig. 7 together (results/paper/report.md).
#
#   tools/paper_results.sh                     # table1 table1-camera fig7 fig7-camera
#   tools/paper_results.sh table1-camera       # one sweep (any scenarios/paper/NAME.json)
#   tools/paper_results.sh --dry-run           # the commands only
#
# Environment:
#   SOFTSERVO_BUILD_DIR  build folder with tools/softservo (default <repo>/build; tools/test.sh builds it)
#   PAPER_RUNS           where the run folders go (default ~/softservo-paper-runs: ~25 MB of
#                        time series per 100 runs, not committed)
#   PAPER_JOBS           runs at a time (default: the number of cores)
#
# Times on this machine (2 cores): table1 (108 oracle runs) 11 min, table1-camera (144
# runs through the camera) ~60 min, fig7 and fig7-camera (15 runs each) ~6 and ~8 min.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${SOFTSERVO_BUILD_DIR:-$repo/build}"
runs_root="${PAPER_RUNS:-$HOME/softservo-paper-runs}"
jobs="${PAPER_JOBS:-$(nproc 2>/dev/null || echo 2)}"
bin="$build/tools/softservo"

dry=0
sweeps=()
for a in "$@"; do
  case "$a" in
    -n|--dry-run) dry=1 ;;
    -h|--help) sed -n '2,19p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "paper_results: unknown option '$a' (try --help)" >&2; exit 2 ;;
    *) sweeps+=("$a") ;;
  esac
done
[[ ${#sweeps[@]} -gt 0 ]] || sweeps=(table1 table1-camera fig7 fig7-camera)

die() { echo "paper_results: ERROR: $*" >&2; exit 1; }
run() {
  { printf 'paper_results: +'; printf ' %q' "$@"; printf '\n'; } >&2
  if [[ $dry -eq 0 ]]; then "$@"; fi
}

[[ -x "$bin" ]] || die "$bin not found: build first (tools/test.sh, or set SOFTSERVO_BUILD_DIR)"
for s in "${sweeps[@]}"; do
  [[ -f "$repo/scenarios/paper/$s.json" ]] || die "no sweep file $repo/scenarios/paper/$s.json"
done

for s in "${sweeps[@]}"; do
  dir="$runs_root/$s"
  out="$repo/results/paper/$s"
  resume=()
  [[ -f "$dir/sweep.json" ]] && resume=(--resume)
  run "$bin" sweep "$repo/scenarios/paper/$s.json" --out "$dir" --jobs "$jobs" "${resume[@]}"
  run "$bin" report "$dir" --out "$out"
  if [[ $dry -eq 0 ]]; then
    # each run's summary and labels, so the report can be recomputed from the repository
    rm -rf "$out/runs"
    for r in "$dir"/runs/*/; do
      id="$(basename "$r")"
      mkdir -p "$out/runs/$id"
      for f in summary.json run.json; do [[ -f "$r/$f" ]] && cp "$r/$f" "$out/runs/$id/"; done
    done
    cp "$dir/runs.csv" "$dir/sweep.json" "$out/"
  fi
done

# Table I and Fig. 7 in one report, when both have been run
if [[ -d "$runs_root/table1" && -d "$runs_root/fig7" ]]; then
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  ln -s "$runs_root/table1" "$tmp/table1"
  ln -s "$runs_root/fig7" "$tmp/fig7"
  run "$bin" report "$tmp" --out "$repo/results/paper"
fi
echo "paper_results: done: results/paper/{$(IFS=,; echo "${sweeps[*]}")}" >&2

#!/usr/bin/env bash
# `softservo report` as a user meets it: on a small fake sweep (run folders with
# summary.json, run.json, timeseries.csv) it writes report.md, report.json and three
# non-empty PNGs; the same input gives the same report.md; --no-plots writes none; an
# empty folder is exit 2; a corrupt summary.json is named in a warning and in report.md.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

# one run folder: $1 folder, $2 run.json labels (or ""), $3 status, $4 initial |e| mm,
# $5 time constant s, $6 force N, $7 time to 1 mm (or null), $8 frames
mkrun() {
  local d="$1"; mkdir -p "$d"
  [[ -n "$2" ]] && echo "{\"run_id\": \"$(basename "$d")\", \"labels\": $2, \"overrides\": {}, \"seed\": 1}" > "$d/run.json"
  awk -v e0="$4" -v tau="$5" -v f="$6" -v n="$8" 'BEGIN {
    print "t_s,err_x_mm,err_y_mm,err_z_mm,err_norm_mm,force_n"
    for (i = 0; i < n; i++) { t = i / 30.0; e = e0 * exp(-t / tau) + 0.2; fo = f * (1 - exp(-t));
      printf "%.9g,%.9g,0,0,%.9g,%.9g\n", t, e, e, fo }
    printf "%.9g\n", e > "/dev/stderr" }' > "$d/timeseries.csv" 2> "$d/final"
  local final; final="$(cat "$d/final")"; rm "$d/final"
  cat > "$d/summary.json" <<JSON
{"status": "$3", "reason": "fixture", "final_error_mm": $final, "max_force_n": $6, "time_to_1mm_s": $7,
 "frames": $8, "wall_s": 1.0, "seed": 1, "config_sha256": "x", "version": "0.1.0+fixture"}
JSON
}
s="$tmp/sweep"; r="$s/runs"
mkrun "$r/S-N-pa-s1"  '{"case": "S-N", "controller": "pa"}'  converged 18 2.0 5.0 6.2 300
mkrun "$r/S-N-pa-s2"  '{"case": "S-N", "controller": "pa"}'  converged 18 2.5 6.0 7.1 300
mkrun "$r/S-N-pid-s1" '{"case": "S-N", "controller": "pid"}' timeout 18 8.0 9.0 null 300
mkrun "$r/L-F-pa-s1"  '{"case": "L-F", "controller": "pa"}'  converged 47 4.0 13.0 16.5 600
mkrun "$r/L-F-jacobian-s1" '{"case": "L-F", "controller": "jacobian"}' timeout 47 40 20.0 null 600
mkrun "$r/fig7-pa-s1" '{"case": "L-F", "controller": "pa", "config": "pa"}' converged 47 4.0 13.0 16.5 600
mkrun "$r/fig7-pid-s1" '{"case": "L-F", "controller": "pid", "config": "pid"}' timeout 47 30 25.0 null 600
echo "run_id,status,exit" > "$s/runs.csv"
echo '{"runs": [{"run_id": "S-N-pa-s1"}]}' > "$s/sweep.json"

# report with plots
"$bin" report "$s" >"$tmp/out" 2>&1 || fail "report failed: $(cat "$tmp/out")"
for f in report.md report.json plots/error_vs_time.png plots/force_vs_time.png plots/fig7_error.png; do
  [[ -s "$s/$f" ]] || fail "$f missing or empty: $(cat "$tmp/out")"
done
for f in error_vs_time force_vs_time fig7_error; do
  head -c 8 "$s/plots/$f.png" | od -An -tx1 | grep -q "89 50 4e 47" || fail "$f.png is not a PNG"
  grep -q "](plots/$f.png)" "$s/report.md" || fail "report.md does not link $f.png"
done
grep -q "| S-N | PA | 2 | 2/2 (100 %) |" "$s/report.md" || fail "S-N PA row: $(grep 'S-N | PA' "$s/report.md")"
grep -q "| L-F | Jacobian (model-free) | 1 | 0/1 (0 %) |" "$s/report.md" || fail "L-F Jacobian row"
grep -q "## Fig. 7" "$s/report.md" || fail "no Fig. 7 section"
/usr/bin/python3 -c "import json,sys; j=json.load(open(sys.argv[1])); assert j['num_runs']==7, j['num_runs']" "$s/report.json" \
  || fail "report.json"

# same input, same report
cp "$s/report.md" "$tmp/first.md"
"$bin" report "$s" -q >"$tmp/out" 2>&1 || fail "second report failed: $(cat "$tmp/out")"
cmp -s "$s/report.md" "$tmp/first.md" || fail "report.md differs between two runs: $(diff "$tmp/first.md" "$s/report.md")"

# --no-plots into another folder: report.md, no PNGs
"$bin" report "$s" --out "$tmp/np" --no-plots -q >"$tmp/out" 2>&1 || fail "--no-plots failed: $(cat "$tmp/out")"
[[ -s "$tmp/np/report.md" && -s "$tmp/np/report.json" ]] || fail "--no-plots: report missing"
[[ ! -e "$tmp/np/plots" ]] || fail "--no-plots made plots"
grep -q "No plots: --no-plots." "$tmp/np/report.md" || fail "--no-plots not said in report.md"

# a folder of plain run folders (no run.json), as results/quickstart
mkrun "$tmp/quick/L-F-pa" "" timeout 47 20 17.4 null 300
mkrun "$tmp/quick/L-F-pid" "" timeout 47 30 18.8 null 300
echo '{"name": "L-F-pa", "controller": {"type": "pa"}}' > "$tmp/quick/L-F-pa/config.json"
echo '{"name": "L-F-pid", "controller": {"type": "pid"}}' > "$tmp/quick/L-F-pid/config.json"
"$bin" report "$tmp/quick" -q >"$tmp/out" 2>&1 || fail "quickstart-like report failed: $(cat "$tmp/out")"
grep -q "| L-F | PID | 1 | 0/1 (0 %) |" "$tmp/quick/report.md" || fail "quickstart-like: L-F PID row"
# only the case that ran: no row of another case in Table I
if grep -qE '^\| (S-N|S-F|L-N) \|' "$tmp/quick/report.md"; then fail "quickstart-like: rows of cases not run: $(grep -E '^\| (S-N|S-F|L-N) \|' "$tmp/quick/report.md")"; fi
[[ -s "$tmp/quick/plots/error_vs_time.png" ]] || fail "quickstart-like: no error plot"

# an empty folder: exit 2, a clear message, nothing written
mkdir -p "$tmp/empty"
"$bin" report "$tmp/empty" >"$tmp/out" 2>&1; code=$?
[[ $code -eq 2 ]] || fail "empty folder: exit $code"
grep -q "no run found" "$tmp/out" || fail "empty folder message: $(cat "$tmp/out")"
[[ ! -e "$tmp/empty/report.md" ]] || fail "empty folder: report.md written"

# a corrupt summary: warned with its path, listed in report.md, skipped; --strict refuses
mkdir -p "$r/S-N-pa-bad" && echo '{"status": ' > "$r/S-N-pa-bad/summary.json"
"$bin" report "$s" --no-plots --out "$tmp/c" >"$tmp/out" 2>&1 || fail "corrupt summary: exit $?"
grep -q "runs/S-N-pa-bad/summary.json: invalid JSON" "$tmp/out" || fail "corrupt summary not warned: $(cat "$tmp/out")"
grep -q "runs/S-N-pa-bad/summary.json" "$tmp/c/report.md" || fail "corrupt summary not in report.md"
grep -q "| S-N | PA | 2 |" "$tmp/c/report.md" || fail "corrupt summary counted"
"$bin" report "$s" --no-plots --strict --out "$tmp/strict" >"$tmp/out" 2>&1; code=$?
[[ $code -eq 2 ]] || fail "--strict with a corrupt summary: exit $code"
[[ ! -e "$tmp/strict/report.md" ]] || fail "--strict wrote a report"
echo "report_cli_test: all checks passed"

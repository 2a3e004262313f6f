#!/usr/bin/env bash
# `softservo rig` with the kinematic arm and the virtual camera: the rig path
# computes what `softservo run` with the camera does on L-F; each safety stop (force,
# workspace, joint limit, watchdog on a stalled loop, divergence, driver exception,
# SIGINT) ends the run with its own status/reason and zero velocity commanded; a dry run
# sends zero; a real arm is refused without --calibration and --confirm-limits.
# Reduced models (coarse 2059, truth 2059 nodes; 4000 beside `run`).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
scn="$src/scenarios/paper/L-F-pa.json"
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
short=("${small[@]}" --set /loop/duration_s=1.5)
fail=0

check() {  # check DIR STATUS STOP: summary status, rig.safety_stop, zero last command
  /usr/bin/python3 - "$@" <<'PY' || { echo "FAIL: $1"; fail=1; }
import json, sys
d, status, stop = sys.argv[1], sys.argv[2], sys.argv[3]
s = json.load(open(d + "/summary.json"))
r = s["rig"]
assert s["status"] == status, (s["status"], s["reason"])
assert r["safety_stop"] == stop, (r["safety_stop"], r["safety_reason"])
assert r["last_command_mm_per_s"] == [0, 0, 0], r["last_command_mm_per_s"]
print("rig_test: %-10s %-12s %-13s %s" % (d.split("/")[-1], s["status"], stop or "-", s["reason"][:90]))
PY
}

# refusals before anything runs
"$bin" rig "$scn" --arm viper850 --camera virtual --out "$tmp/real" -q 2>"$tmp/real.err"
[[ $? -eq 4 && ! -e "$tmp/real/summary.json" ]] && grep -q "confirm-limits" "$tmp/real.err" \
  || { echo "FAIL: a real arm without --calibration/--confirm-limits must be refused (exit 4)"; cat "$tmp/real.err"; fail=1; }
"$bin" rig "$scn" --arm kinematic --camera virtual --force bogus --out "$tmp/bad" -q 2>/dev/null
[[ $? -eq 2 ]] || { echo "FAIL: --force bogus must be bad input (exit 2)"; fail=1; }

# the safety stops
"$bin" rig "$scn" --out "$tmp/force" "${short[@]}" --force-cutoff 0.02 || fail=1
check "$tmp/force" safety_stop force_cutoff
"$bin" rig "$scn" --out "$tmp/workspace" "${short[@]}" --workspace-margin 0.002 || fail=1
check "$tmp/workspace" safety_stop workspace
"$bin" rig "$scn" --out "$tmp/joint" "${short[@]}" --joint-limit 1:-0.2:0.2 --joint-margin 0 || fail=1
check "$tmp/joint" safety_stop joint_limit
SOFTSERVO_TEST_RIG_FAULT=stall@5 "$bin" rig "$scn" --out "$tmp/watchdog" "${short[@]}" --watchdog-floor 1 || fail=1
check "$tmp/watchdog" safety_stop watchdog
"$bin" rig "$scn" --out "$tmp/diverged" "${short[@]}" --set /loop/divergence_mm=5 || fail=1
check "$tmp/diverged" diverged ""
SOFTSERVO_TEST_RIG_FAULT=driver@5 "$bin" rig "$scn" --out "$tmp/driver" "${short[@]}" || fail=1
check "$tmp/driver" safety_stop driver_error
SOFTSERVO_TEST_RIG_FAULT=sigint@5 "$bin" rig "$scn" --out "$tmp/sigint" "${short[@]}"
code=$?
[[ $code -eq 130 ]] || { echo "FAIL: SIGINT must exit 130, got $code"; fail=1; }
check "$tmp/sigint" safety_stop signal

# a dry run commands nothing: the tip stays where it started
"$bin" rig "$scn" --out "$tmp/dry" "${short[@]}" --set /loop/duration_s=0.5 --dry-run || fail=1
/usr/bin/python3 - "$tmp/dry" <<'PY' || { echo "FAIL: dry run"; fail=1; }
import json, sys
r = json.load(open(sys.argv[1] + "/summary.json"))["rig"]
assert r["dry_run"] and r["commands_sent"] > 0 and r["max_speed_sent_mm_per_s"] == 0, r
assert r["start_tip_mm"] == r["end_tip_mm"], (r["start_tip_mm"], r["end_tip_mm"])
PY

# deterministic: the same time series whatever the thread count
"$bin" rig "$scn" --out "$tmp/t1" "${small[@]}" --set /loop/duration_s=0.5 --threads 1 || fail=1
"$bin" rig "$scn" --out "$tmp/t2" "${small[@]}" --set /loop/duration_s=0.5 --threads 2 || fail=1
cmp -s "$tmp/t1/timeseries.csv" "$tmp/t2/timeseries.csv" || { echo "FAIL: rig runs differ between 1 and 2 threads"; fail=1; }

# the same computation as `softservo run` with the camera (same model, law, perception,
# correction; the kinematic arm makes the commanded motion to round-off): the first 8
# frames' records (0.27 s: the error, the command, the tool's motion, the model's drift,
# gamma_f) agree to 1e-6 mm. Later the loop's own sensitivity parts the two (at frame 11
# here; a 1e-12 relative change of the run's tool motion parts it from itself at frame
# 12); the whole 30 s of both: rig_convergence_test.sh.
conv=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q --set /loop/duration_s=0.5)
"$bin" rig "$scn" --out "$tmp/rig" "${conv[@]}" || fail=1
"$bin" run "$scn" --out "$tmp/run" "${conv[@]}" --set /sensing=camera || fail=1
/usr/bin/python3 - "$tmp/rig" "$tmp/run" <<'PY' || { echo "FAIL: rig vs run"; fail=1; }
import csv, json, sys
rig, run = (json.load(open(d + "/summary.json")) for d in sys.argv[1:3])
ts = [list(csv.DictReader(open(d + "/timeseries.csv"))) for d in sys.argv[1:3]]
assert rig["frames"] == run["frames"] == len(ts[0]) == len(ts[1]) == 15, (rig["frames"], run["frames"])
assert rig["rig"]["safety_stop"] == "", rig["reason"]
cols = [c for c in ts[0][0] if c not in ("t_s", "sensing_note")]
bad = lambda a, b: [(c, a[c], b[c]) for c in cols if abs(float(a[c]) - float(b[c])) > 1e-6]
part = next((i for i, (a, b) in enumerate(zip(*ts)) if bad(a, b)), None)
print("rig_test: rig and run agree to 1e-6 mm up to frame %s" % ("14 (all)" if part is None else part - 1))
assert part is None or part >= 8, "rig and run differ at frame %d: %s" % (part, bad(ts[0][part], ts[1][part]))
PY
exit $fail

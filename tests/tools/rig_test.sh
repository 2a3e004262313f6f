#!/usr/bin/env bash
# `softservo rig` with the kinematic arm and the virtual camera: the rig path
# computes what `softservo run` with the camera does on L-F; each safety stop (force, workspace, joint
# limit, watchdog on a stalled loop, divergence, driver exception, SIGINT, SIGHUP) ends
# the run with its own status/reason and zero velocity commanded; a dry run sends zero; a
# real arm is refused without --calibration and --confirm-limits, and with a virtual
# force sensor; a malformed --force netft: is refused before any setup (exit 2), an
# unreachable sensor before the arm is made (exit 3). With ViSP's simulated Viper 850
# (it moves in wall time) and the fake Net F/T (tests/tools/fake_netft.py): a sensor
# that falls silent, a lateral force past the cutoff, a position read that hangs,
# SIGHUP and frame overruns each end with zero velocity and STATE_STOP within the stated
# detection time (the force timeout, the watchdog's period, overrun_frames frames) plus
# one frame, the figure printed; the sensor saw only well-formed requests, lost packets
# are counted.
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

# refusals before anything runs (a real arm: never with the simulated object's camera or
# force, never with a calibration lacking the table's pose or the stick)
"$bin" rig "$scn" --arm viper850 --camera virtual --out "$tmp/real" -q 2>"$tmp/real.err"
[[ $? -eq 4 && ! -e "$tmp/real/summary.json" ]] && grep -q "confirm-limits" "$tmp/real.err" \
  || { echo "FAIL: a real arm without --calibration/--confirm-limits must be refused (exit 4)"; cat "$tmp/real.err"; fail=1; }
"$bin" rig "$scn" --arm kinematic --camera virtual --force bogus --out "$tmp/bad" -q 2>/dev/null
[[ $? -eq 2 ]] || { echo "FAIL: --force bogus must be bad input (exit 2)"; fail=1; }
echo '{"format": "softservo-calibration", "version": 1, "X_bc": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]}' > "$tmp/c.json"
refuse() {  # refuse WHAT TEXT ARGS...: exit 4, nothing written, the message holds TEXT
  local what="$1" text="$2"; shift 2
  rm -rf "$tmp/refused"
  "$bin" rig "$scn" --out "$tmp/refused" -q "$@" 2>"$tmp/refused.err"; local code=$?
  [[ $code -eq 4 && ! -e "$tmp/refused/summary.json" ]] && grep -qF -- "$text" "$tmp/refused.err" \
    || { echo "FAIL: $what: exit $code (expected 4 and '$text')"; cat "$tmp/refused.err"; fail=1; }
}
real=(--arm viper850 --calibration "$tmp/c.json" --confirm-limits)
refuse "real arm, virtual camera" "a real arm is not driven by the simulated object's camera" "${real[@]}" --camera virtual
refuse "real arm, virtual force" "needs a real force sensor" "${real[@]}" --camera realsense --force virtual


# the safety stops
"$bin" rig "$scn" --out "$tmp/force" "${short[@]}" --force-cutoff 0.02 || fail=1
check "$tmp/force" safety_stop force_cutoff
"$bin" rig "$scn" --out "$tmp/workspace" "${short[@]}" --workspace-margin-mm 2 || fail=1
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
check "$tmp/sigint" killed signal
SOFTSERVO_TEST_RIG_FAULT=sighup@5 "$bin" rig "$scn" --out "$tmp/sighup" "${short[@]}"
code=$?
[[ $code -eq 129 ]] || { echo "FAIL: SIGHUP must exit 129, got $code"; fail=1; }
check "$tmp/sighup" killed signal
[[ $(($(wc -l < "$tmp/sighup/timeseries.csv") - 1)) -ge 5 ]] || { echo "FAIL: SIGHUP: the time series is lost"; fail=1; }

# refusals of the force sensor: a malformed address before any setup (nothing written),
# a real arm with the virtual sensor, an unreachable sensor before the arm is made
for spec in netft:127.0.0.1:99999 netft:127.0.0.1:x netft: "netft:a b"; do
  "$bin" rig "$scn" --out "$tmp/badft" "${short[@]}" --force "$spec" 2>"$tmp/badft.err"; code=$?
  [[ $code -eq 2 && ! -e "$tmp/badft" ]] && grep -q "expected netft:HOST\[:PORT\]" "$tmp/badft.err" \
    || { echo "FAIL: --force $spec: exit $code, $(cat "$tmp/badft.err")"; fail=1; }
done
echo '{}' > "$tmp/calib.json"
"$bin" rig "$scn" --arm viper850 --camera realsense --force virtual --calibration "$tmp/calib.json" --confirm-limits \
  --out "$tmp/realv" -q 2>"$tmp/realv.err"; code=$?
[[ $code -eq 4 && ! -e "$tmp/realv" ]] && grep -q "needs a real force sensor" "$tmp/realv.err" \
  || { echo "FAIL: a real arm with the virtual force sensor: exit $code, $(cat "$tmp/realv.err")"; fail=1; }
"$bin" rig "$scn" --out "$tmp/noft" "${short[@]}" --force netft:127.0.0.1:9 --force-counts 1000000:1000000 \
  2>"$tmp/noft.err"; code=$?
[[ $code -eq 3 ]] && grep -q "no RDT record within" "$tmp/noft/summary.json" \
  || { echo "FAIL: an unreachable sensor: exit $code, $(cat "$tmp/noft.err")"; fail=1; }

# --- the simulated Viper 850 (wall time) and the fake Net F/T
fake() {  # NAME ARGS...: starts the fake sensor; sets rdt, http, srv
  local name="$1"; shift
  rm -f "$tmp/$name.ports"
  /usr/bin/python3 "$src/tests/tools/fake_netft.py" --port-file "$tmp/$name.ports" --log "$tmp/$name.netft" "$@" &
  srv=$!
  for i in $(seq 200); do [[ -s "$tmp/$name.ports" ]] && break; sleep 0.05; done
  read -r rdt http < "$tmp/$name.ports"
}
sim=("${short[@]}" --arm viper850-sim --overrun-frames 100000)
timed() {  # DIR STATUS STOP LIMIT_MS: check, then the stop's latency after the last command <= LIMIT_MS
  check "$1" "$2" "$3"
  /usr/bin/python3 - "$@" <<'PY' || { echo "FAIL: $1: latency"; fail=1; }
import json, sys
d, limit = sys.argv[1], float(sys.argv[4])
r = json.load(open(d + "/summary.json"))["rig"]
ms = r["stop_after_last_command_ms"]
print("rig_test: %-10s stopped %.0f ms after the last command (stated: %.0f ms + one frame)" % (d.split("/")[-1], ms, limit - 33.3))
assert ms is not None and ms <= limit + 60, (ms, limit)  # (+ 60 ms: a loaded machine's scheduler)
PY
}
# a sensor that falls silent: stopped within the force timeout (250 ms) + the reader's
# poll (10 ms) + one frame
fake silent --force 0,0,0 --silent-after 600
"$bin" rig "$scn" --out "$tmp/silent" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" || fail=1
kill -TERM $srv; wait $srv || { echo "FAIL: silent: the sensor saw a malformed request"; cat "$tmp/silent.netft"; fail=1; }
check "$tmp/silent" safety_stop force_sensor
/usr/bin/python3 - "$tmp/silent" <<'PY' || { echo "FAIL: silent sensor: detection"; fail=1; }
import json, re, sys
r = json.load(open(sys.argv[1] + "/summary.json"))["rig"]
age = float(re.search(r"silent for ([0-9.]+) s", r["safety_reason"]).group(1))
print("rig_test: silent     stopped when the last reading was %.0f ms old (stated: 250 ms + 10 ms poll + one frame)" % (1e3 * age))
assert age <= 0.25 + 0.01 + 0.0333 + 0.06, age
assert r["force_samples"] >= 500 and r["netft"]["counts_per_force"] == 1000000, r
PY
# a contact preload at the start tare (3 N, served in lbf): refused before motion (exit 4,
# --max-preload 2 N); 1 N served in lbf starts, its bias and units in summary.json
fake preload --force 0,0,3 --force-unit lbf --torque-unit lbf-in
"$bin" rig "$scn" --out "$tmp/preload" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" \
  > "$tmp/preload.out" 2> "$tmp/preload.err"
code=$?
kill -TERM $srv; wait $srv
if [[ $code -eq 4 ]] && grep -q "start tare" "$tmp/preload.err" && grep -q -- "--max-preload" "$tmp/preload.err"; then
  echo "rig_test: preload    refused (exit 4): $(grep -m1 "start tare" "$tmp/preload.err" | cut -c1-110)"
else
  echo "FAIL: a 3 N preload at the tare: exit $code (expected 4)"; cat "$tmp/preload.err"; fail=1
fi
fake unbiased --force 0,0,1 --force-unit lbf --torque-unit lbf-in --silent-after 300
"$bin" rig "$scn" --out "$tmp/unbiased" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" \
  > /dev/null 2>&1
kill -TERM $srv; wait $srv
/usr/bin/python3 - "$tmp/unbiased" <<'PY' || { echo "FAIL: unbiased: the bias in summary.json"; fail=1; }
import json, sys
n = json.load(open(sys.argv[1] + "/summary.json"))["rig"]["netft"]
print("rig_test: unbiased   tared on %s N in %s / %s" % (n["bias_force_n"], n["force_unit"], n["torque_unit"]))
assert n["force_unit"] == "lbf" and n["torque_unit"] == "lbf-in", n
assert abs(n["bias_force_n"][2] - 1.0) < 1e-3 and n["max_preload_n"] == 2, n
PY
# a lateral force past the cutoff, from the sensor's thread; lost packets counted
fake lateral --force 0,0,0 --force-after 500:0,3,0 --drop-every 50
"$bin" rig "$scn" --out "$tmp/lateral" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" \
  --force-cutoff 2 --set /loop/force_limit_n=100 || fail=1
kill -TERM $srv; wait $srv || { echo "FAIL: lateral: the sensor saw a malformed request"; cat "$tmp/lateral.netft"; fail=1; }
check "$tmp/lateral" safety_stop force_cutoff
/usr/bin/python3 - "$tmp/lateral" <<'PY' || { echo "FAIL: lateral force"; fail=1; }
import json, sys
r = json.load(open(sys.argv[1] + "/summary.json"))["rig"]
assert "(0.000, 3.000, 0.000)" in r["safety_reason"], r["safety_reason"]
assert r["force_lost_packets"] >= 1 and abs(r["force_lost_packets"] * 49 - r["force_samples"]) <= 60, r
print("rig_test: lateral    %s; %d samples, %d lost" % (r["safety_reason"], r["force_samples"], r["force_lost_packets"]))
PY
# a position read that hangs: the watchdog's period (10 frames, 333 ms) + one frame
SOFTSERVO_TEST_RIG_FAULT=hang@10 "$bin" rig "$scn" --out "$tmp/hang" "${sim[@]}" || fail=1
timed "$tmp/hang" safety_stop watchdog 366.7
# SIGHUP: the arm stopped from the signal's hook, within one frame
SOFTSERVO_TEST_RIG_FAULT=sighup@10 "$bin" rig "$scn" --out "$tmp/simhup" "${sim[@]}"
code=$?
[[ $code -eq 129 ]] || { echo "FAIL: viper850-sim, SIGHUP: exit $code"; fail=1; }
timed "$tmp/simhup" killed signal 33.3
# overruns: every frame from the 10th 2 frames too long; 5 in a row stop the arm
SOFTSERVO_TEST_RIG_FAULT=slow@10 "$bin" rig "$scn" --out "$tmp/overrun" "${short[@]}" --arm viper850-sim \
  --overrun-frames 5 || fail=1
check "$tmp/overrun" safety_stop overrun
/usr/bin/python3 - "$tmp/overrun" <<'PY' || { echo "FAIL: overrun"; fail=1; }
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
r = s["rig"]
print("rig_test: overrun    %s (frame %d; %d overruns, longest frame %.0f ms)" % (
    r["safety_reason"], s["frames"], r["overruns"], r["max_frame_wall_ms"]))
assert r["max_overruns_in_row"] == 5 and s["frames"] <= 10 + 5 + 1, (r, s["frames"])
PY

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

# the task from what the rig sees, recorded; the recording played into the kinematic arm
# open loop (--camera SESSION) builds no truth, sees the same errors and forces and
# commands the same velocities within 1e-6 m/s (the arm mounted anew at the recorded tip
# and stick follows them as it did, to rounding: 4e-8 m/s measured); the replay agrees; a session whose start tip is
# 30 mm above the object is refused
"$bin" rig "$scn" --out "$tmp/rec" "${small[@]}" --set /loop/duration_s=1 --record "$tmp/session" || fail=1
"$bin" rig "$scn" --out "$tmp/play" "${small[@]}" --set /loop/duration_s=1 --camera "$tmp/session" || fail=1
"$bin" replay "$tmp/session" --out "$tmp/replay" --cache "$tmp/cache" -q >/dev/null || fail=1
refuse "real arm, no table pose" "then \`softservo calibrate --table-points table.json --out" "${real[@]}" \
  --camera realsense --force netft:127.0.0.1:1
refuse "real arm, no stick" "then \`softservo calibrate --pivot pivot.json --out" "${real[@]}" \
  --camera realsense --force netft:127.0.0.1:1
cp -r "$tmp/session" "$tmp/lifted"
/usr/bin/python3 - "$tmp/lifted/frames/000000.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1])); f["tool_tip_m"][2] += 0.03; json.dump(f, open(sys.argv[1], "w"))
PY
"$bin" rig "$scn" --out "$tmp/lifted-run" "${small[@]}" --camera "$tmp/lifted" 2>"$tmp/lifted.err"; code=$?
[[ $code -eq 4 ]] && grep -q "mm from the coarse model's nearest surface node (at most 10 mm)" "$tmp/lifted.err" \
  || { echo "FAIL: a start tip off the model: exit $code"; cat "$tmp/lifted.err"; fail=1; }
/usr/bin/python3 - "$tmp" <<'PY' || { echo "FAIL: rig --record / --camera SESSION"; fail=1; }
import csv, json, math, sys
d = sys.argv[1]
rec, play, rep = (json.load(open(d + "/%s/summary.json" % n)) for n in ("rec", "play", "replay"))
assert rec["rig"]["truth_builds"] == 1 and play["rig"]["truth_builds"] == 0, (rec["rig"]["truth_builds"], play["rig"]["truth_builds"])
assert play["model"]["truth"] is None and play["rig"]["camera"].endswith("session"), play["rig"]["camera"]
assert play["rig"]["force"] == "session", play["rig"]["force"]
assert rec["record"]["frames"] == rec["frames"] == play["frames"], (rec["record"], rec["frames"], play["frames"])
assert rec["rig"]["desired_mm"] == play["rig"]["desired_mm"] and not any(map(math.isnan, rec["rig"]["desired_mm"]))
assert rec["model"]["coarse"]["start_tip_to_node_mm"] < 10, rec["model"]["coarse"]
session = json.load(open(d + "/session/session.json"))
assert session["source"] == "rig" and session["frames"] == rec["frames"], session
a, b = (list(csv.DictReader(open(d + "/%s/timeseries.csv" % n))) for n in ("rec", "play"))
for c in ("err_norm_mm", "force_n", "sensing_note"):
    assert [r[c] for r in a] == [r[c] for r in b], c
dv = max(abs(float(x[c]) - float(y[c])) for x, y in zip(a, b) for c in ("vel_x_mps", "vel_y_mps", "vel_z_mps"))
assert dv < 1e-6, dv
assert rep["max_command_diff_mps"] == 0, rep["max_command_diff_mps"]
print("rig_test: --record %d frames; --camera SESSION: the same |e| and |F|, commands within %.1e m/s, no truth "
      "built; replay diff 0; start tip %.2f mm from the model's node; desired %s mm" % (
      rec["frames"], dv, rec["model"]["coarse"]["start_tip_to_node_mm"], [round(v, 2) for v in rec["rig"]["desired_mm"]]))
PY

# given the run's desired point, the same computation as `softservo run` with the camera
# (same model, law, perception, correction; the kinematic arm makes the commanded motion
# to round-off): the first 8
# frames' records (0.27 s: the error, the command, the tool's motion, the model's drift,
# gamma_f) agree to 1e-6 mm (an arm missing its command by 3e-5 of the motion parts
# them at frame 0); the whole 30 s of both: rig_convergence_test.sh.
conv=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q --set /loop/duration_s=0.5)
"$bin" run "$scn" --out "$tmp/run" "${conv[@]}" --set /sensing=camera || fail=1
desired=$(/usr/bin/python3 -c 'import json, sys; print(*json.load(open(sys.argv[1]))["desired_mm"])' "$tmp/run/summary.json")
"$bin" rig "$scn" --out "$tmp/rig" "${conv[@]}" --desired-mm $desired || fail=1
/usr/bin/python3 - "$tmp/rig" "$tmp/run" <<'PY' || { echo "FAIL: rig vs run"; fail=1; }
import csv, json, sys
rig, run = (json.load(open(d + "/summary.json")) for d in sys.argv[1:3])
ts = [list(csv.DictReader(open(d + "/timeseries.csv"))) for d in sys.argv[1:3]]
assert rig["frames"] == run["frames"] == len(ts[0]) == len(ts[1]) == 15, (rig["frames"], run["frames"])
assert rig["rig"]["safety_stop"] == "", rig["reason"]
cols = [c for c in ts[0][0] if c not in ("t_s", "sensing_note", "feature_source")]
bad = lambda a, b: [(c, a[c], b[c]) for c in cols if abs(float(a[c]) - float(b[c])) > 1e-6]
part = next((i for i, (a, b) in enumerate(zip(*ts)) if bad(a, b)), None)
print("rig_test: rig and run agree to 1e-6 mm up to frame %s" % ("14 (all)" if part is None else part - 1))
assert part is None or part >= 8, "rig and run differ at frame %d: %s" % (part, bad(ts[0][part], ts[1][part]))
PY
exit $fail

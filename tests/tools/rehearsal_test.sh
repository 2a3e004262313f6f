#!/usr/bin/env bash
# The lab's procedure end to end with stand-ins (README.md, "On a real rig"): the
# kinematic arm for the Viper 850, the virtual camera for the D435 (a recorded session
# for the scan), a fake Net F/T on 127.0.0.1 (tests/tools/fake_netft.py: RDT + HTTP) for
# the force sensor. L-F, reduced models (2059 / 4000 nodes):
#   1. calibrate --capture (the arm moves the tag through 12 poses), calibrate --views -> calib.json
#   2. a recorded session of the object -> scan --camera SESSION --calibration calib.json -> coarse.msh
#   3. rig --arm kinematic --camera virtual --force netft:127.0.0.1:PORT on coarse.msh (30 s)
#   4. its session replayed: max_command_diff_mps = 0
#   5. run (the simulator's prediction: same scenario, coarse mesh and the rig's desired point,
#      the camera where calib.json says), compare (one task checked, curves by the stamps) -> compare.md
# Deterministic: the rig run twice gives the same timeseries.csv.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"
server=""
cleanup() { [[ -n "$server" ]] && kill "$server" 2>/dev/null; wait 2>/dev/null; rm -rf "$tmp"; }
trap cleanup EXIT
scenario="$src/scenarios/paper/L-F-pa.json"
models=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache")
step() { echo "rehearsal_test: $*"; }

# 1. calibration
"$bin" calibrate --capture --arm kinematic --camera virtual --scenario "$scenario" --poses 12 --out "$tmp/views" \
  "${models[@]}" -q || { echo "FAIL: calibrate --capture"; exit 1; }
"$bin" calibrate --views "$tmp/views" --out "$tmp/calib.json" -q || { echo "FAIL: calibrate --views"; exit 1; }
step "calibration: $(/usr/bin/python3 -c 'import json,sys; c=json.load(open(sys.argv[1])); print("%d views, X_bc %.3f mm / %.3f deg from the true pose" % (c["views"], c["translation_error_mm"], c["rotation_error_deg"]))' "$tmp/calib.json")"

# 2. the object recorded before a model exists, then scanned
"$bin" rig "$scenario" --arm kinematic --camera virtual --dry-run --out "$tmp/scan-run" --record "$tmp/scan-session" \
  "${models[@]}" --set /loop/duration_s=0.1 --calibration "$tmp/calib.json" -q 2> "$tmp/err.txt" \
  || { echo "FAIL: rig --dry-run --record (scan session)"; cat "$tmp/err.txt"; exit 1; }
step "scan session: rig --dry-run --record"
"$bin" scan --camera "$tmp/scan-session" --calibration "$tmp/calib.json" --out "$tmp/coarse.msh" -q > "$tmp/scan.txt" \
  || { echo "FAIL: scan --camera SESSION"; cat "$tmp/scan.txt"; exit 1; }
step "scan: $(grep -E '^(mesh volume|nodes)' "$tmp/scan.txt" | tr -s ' ' | paste -sd';')"
coarse=(--set "/coarse/mesh_file=$tmp/coarse.msh" --set "/truth/nodes=4000" --cache "$tmp/cache")

# 3. the rig against the fake Net F/T
/usr/bin/python3 "$src/tests/tools/fake_netft.py" --port-file "$tmp/netft.ready" --log "$tmp/netft.log" & server=$!
for _ in $(seq 50); do [[ -e "$tmp/netft.ready" ]] && break; sleep 0.1; done
[[ -e "$tmp/netft.ready" ]] || { echo "FAIL: the fake Net F/T did not start"; exit 1; }
read -r rdt_port http_port < "$tmp/netft.ready"
force=(--force "netft:127.0.0.1:$rdt_port")
# a rig that reads the counts from the sensor's netftapi2.xml asks the fake's web server
"$bin" rig --help | grep -q -- "--force-http-port" && force+=(--force-http-port "$http_port")
rig=(rig "$scenario" --arm kinematic --camera virtual "${force[@]}" --calibration "$tmp/calib.json"
     "${coarse[@]}" --set /loop/duration_s=30 -q)
"$bin" "${rig[@]}" --out "$tmp/rig" --record "$tmp/rig-session" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 0 ]] || { echo "FAIL: rig against the fake Net F/T: exit $code"; cat "$tmp/err.txt"; exit 1; }
"$bin" "${rig[@]}" --out "$tmp/rig2" || { echo "FAIL: rig (second run)"; exit 1; }
cmp -s "$tmp/rig/timeseries.csv" "$tmp/rig2/timeseries.csv" || { echo "FAIL: two rig runs differ"; exit 1; }
grep -q "1234000200000000" "$tmp/netft.log" \
  || { echo "FAIL: the rig never asked the sensor to stream"; cat "$tmp/netft.log"; exit 1; }

# 4. the rig's session replayed
"$bin" replay "$tmp/rig-session" --out "$tmp/replay" --cache "$tmp/cache" -q || { echo "FAIL: replay"; exit 1; }

# 5. the simulator's prediction of the same task (the rig's desired point), and the comparison
desired=$(/usr/bin/python3 -c 'import json, sys; print(json.dumps(json.load(open(sys.argv[1]))["rig"]["desired_mm"]))' "$tmp/rig/summary.json")
"$bin" run "$scenario" --out "$tmp/sim" "${coarse[@]}" --set /sensing=camera --set /loop/duration_s=30 \
  --set "/camera/calibration_file=$tmp/calib.json" --set "/task/desired_mm=$desired" -q || { echo "FAIL: run (prediction)"; exit 1; }
"$bin" compare "$tmp/rig" "$tmp/sim" --out "$tmp/compare" -q || { echo "FAIL: compare"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, os, sys
d = sys.argv[1]
rig, c = json.load(open(d + "/rig/summary.json")), json.load(open(d + "/compare/compare.json"))
print("rehearsal_test: rig: %s, final |e| %.3f mm, time to 1 mm %s s, max |F| %.3f N, force %s, stop '%s'" % (
    rig["status"], rig["final_error_mm"], rig["time_to_1mm_s"], rig["max_force_n"], rig["rig"]["force"],
    rig["rig"]["safety_stop"]))
r, s, diff = c["rig"], c["sim"], c["difference"]
print("rehearsal_test: compare: final |e| rig %.3f / sim %.3f mm (%+.3f), time to 1 mm %s / %s s, drift %.3f / %.3f mm, "
      "error curves %.3f mm RMS apart" % (r["final_error_mm"], s["final_error_mm"], diff["final_error_mm"],
      r["time_to_1mm_s"], s["time_to_1mm_s"], r["model_drift_final_mm"], s["model_drift_final_mm"],
      c["error_curves"]["rms_diff_mm"]))
assert rig["rig"]["force"].startswith("netft"), rig["rig"]
assert rig["rig"]["safety_stop"] == "", rig["rig"]
assert rig["rig"]["last_command_mm_per_s"] == [0, 0, 0], rig["rig"]
assert rig["status"] == "converged", ("the rig did not converge on L-F", rig["status"], rig["reason"])
assert c["plot"] == "compare.png" and os.path.getsize(d + "/compare/compare.png") > 20000
assert c["task"]["desired_gap_mm"] < 1e-9, c["task"]  # the prediction took the rig's desired point
sim = json.load(open(d + "/sim/summary.json"))
assert sim["model"]["camera"]["pose_source"] == "calibration_file", sim["model"]["camera"]
calib = json.load(open(d + "/calib.json"))
assert max(abs(a - b) for a, b in zip(sim["model"]["camera"]["eye_mm"], calib["camera_position_mm"])) < 1e-9
rep = json.load(open(d + "/replay/summary.json"))
print("rehearsal_test: replay: %d frames, max_command_diff_mps = %r" % (rep["replay"]["frames_replayed"],
                                                                        rep["max_command_diff_mps"]))
assert rep["replay"]["frames_replayed"] == len(open(d + "/rig/timeseries.csv").readlines()) - 1, rep["replay"]
assert rep["max_command_diff_mps"] == 0.0, rep["max_command_diff_mps"]
PY
echo "rehearsal_test: OK"

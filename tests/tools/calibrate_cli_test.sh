#!/usr/bin/env bash
# `softservo calibrate --simulate` end to end (issue 14, item 5): the virtual camera renders
# a tag36h11 carried by the tool at N poses, the camera's pose is recovered within 2 mm
# and 0.5 deg without pose noise; with pose noise the residual is reported (and larger);
# a run reads the file through /camera/calibration_file; `--capture` with the kinematic arm and
# the virtual camera, then `--views`, recovers it as well; a capture stops cleanly on a signal.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
"$bin" calibrate --simulate "$src/scenarios/paper/L-F-pa.json" --poses 12 --out "$tmp/exact.json" "${small[@]}" \
  || { echo "FAIL: calibrate (no pose noise)"; exit 1; }
"$bin" calibrate --simulate "$src/scenarios/paper/L-F-pa.json" --poses 12 --pose-noise-mm 1 --pose-noise-deg 0.2 \
  --out "$tmp/noisy.json" "${small[@]}" --save-views "$tmp/views" || { echo "FAIL: calibrate (pose noise)"; exit 1; }
# the rig's procedure: the saved images and reported tool poses give the same calibration
"$bin" calibrate --views "$tmp/views" --out "$tmp/from-views.json" -q || { echo "FAIL: calibrate --views"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
exact, noisy = (json.load(open(d + "/%s.json" % n)) for n in ("exact", "noisy"))
for name, c in (("no pose noise", exact), ("1 mm / 0.2 deg pose noise", noisy)):
    print("calibrate_cli_test: %-26s %d views: error %.3f mm / %.3f deg, residual %.3f mm / %.3f deg RMS" % (
        name, c["views"], c["translation_error_mm"], c["rotation_error_deg"],
        c["residual_translation_mm"], c["residual_rotation_deg"]))
assert exact["format"] == "softservo-calibration" and len(exact["X_bc"]) == 4, exact
assert exact["views"] == 12, exact["views"]
assert exact["translation_error_mm"] < 2.0, exact["translation_error_mm"]
assert exact["rotation_error_deg"] < 0.5, exact["rotation_error_deg"]
assert noisy["residual_translation_mm"] > exact["residual_translation_mm"], (noisy, exact)
assert noisy["residual_translation_mm"] > 0.5, noisy["residual_translation_mm"]
views = json.load(open(d + "/from-views.json"))
assert views["views"] == noisy["views"] and "translation_error_mm" not in views, views
diff = max(abs(a - b) for ra, rb in zip(views["X_bc"], noisy["X_bc"]) for a, b in zip(ra, rb))
assert diff < 1e-9, ("calibrate --views differs from the simulated run it saved", diff)
print("calibrate_cli_test: --views of the saved views: same X_bc (max |diff| %.2g)" % diff)
PY
# bad input: exit 2, nothing written
"$bin" calibrate --simulate "$src/scenarios/paper/L-F-pa.json" --poses 12 --out "$tmp/bad.json" "${small[@]}" \
  --set /camera/fx_px=-3 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 && ! -e "$tmp/bad.json" ]] && grep -q "/camera/fx_px" "$tmp/err.txt" \
  || { echo "FAIL: bad scenario: exit $code"; cat "$tmp/err.txt"; exit 1; }
# a camera run through the calibration: perception uses the file's camera pose
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/run" "${small[@]}" --set /sensing=camera \
  --set /loop/duration_s=0.5 --set "/camera/calibration_file=$tmp/exact.json" || { echo "FAIL: run with the calibration"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
c, s = json.load(open(d + "/exact.json")), json.load(open(d + "/run/summary.json"))
cam = s["model"]["camera"]
assert cam["calibration_file"].endswith("exact.json"), cam
err = max(abs(a - b) for a, b in zip(cam["calibrated_eye_mm"], c["camera_position_mm"]))
assert err < 1e-9, (cam["calibrated_eye_mm"], c["camera_position_mm"])
print("calibrate_cli_test: run with the calibration: calibrated eye %s mm (true %s)" % (
    [round(v, 2) for v in cam["calibrated_eye_mm"]], cam["eye_mm"]))
PY
# a bad calibration file: exit 2 naming the key, the file and the pointer
echo '{"format": "softservo-calibration", "version": 1, "X_bc": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}' > "$tmp/bad-calib.json"
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/run-bad" "${small[@]}" --set /sensing=camera \
  --set "/camera/calibration_file=$tmp/bad-calib.json" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 && ! -e "$tmp/run-bad" ]] && grep -q "/camera/calibration_file: .*bad-calib.json: /X_bc: expected a rotation" "$tmp/err.txt" \
  || { echo "FAIL: bad calibration file: exit $code"; cat "$tmp/err.txt"; exit 1; }
# the rig reads the file calibrate wrote: its camera pose is the file's
"$bin" rig "$src/scenarios/paper/L-F-pa.json" --arm kinematic --camera virtual --calibration "$tmp/exact.json" \
  --out "$tmp/rig" "${small[@]}" --set /loop/duration_s=0.3 || { echo "FAIL: rig with calibrate's file"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
c, r = json.load(open(d + "/exact.json")), json.load(open(d + "/rig/summary.json"))["rig"]
assert r["calibration_file"].endswith("exact.json"), r["calibration_file"]
err = max(abs(a - b) for a, b in zip(r["camera_eye_mm"], c["camera_position_mm"]))
assert err < 1e-9, (r["camera_eye_mm"], c["camera_position_mm"])
print("calibrate_cli_test: rig with the calibration: camera at %s mm" % [round(v, 2) for v in r["camera_eye_mm"]])
PY
# ... and refuses an ill-formed one before anything runs: exit 2 naming the file, the key, expected and got
echo '{"format": "softservo-calibration", "version": 1}' > "$tmp/no-xbc.json"
echo '{"format": "softservo-calibration", "version": 1, "X_bc": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}' \
  > "$tmp/flat.json"
expect=("no-xbc.json: /X_bc: required key missing (expected 4 rows of 4 numbers"
        "flat.json: /X_bc: expected 4 rows of 4 numbers, got array [1,0,0,0,0,1")
for k in 0 1; do
  f=$([[ $k -eq 0 ]] && echo no-xbc || echo flat)
  "$bin" rig "$src/scenarios/paper/L-F-pa.json" --calibration "$tmp/$f.json" --out "$tmp/rig-$f" "${small[@]}" \
    2> "$tmp/err.txt"; code=$?
  [[ $code -eq 2 && ! -e "$tmp/rig-$f" ]] && grep -qF "${expect[$k]}" "$tmp/err.txt" \
    || { echo "FAIL: rig with $f.json: exit $code"; cat "$tmp/err.txt"; exit 1; }
done
# the rig's capture with stand-ins: the kinematic arm carries the tag through 12 poses in
# front of the virtual camera, `--views` of what it stored recovers the camera's pose within
# the same 2 mm / 0.5 deg as above
"$bin" calibrate --capture --arm kinematic --camera virtual --scenario "$src/scenarios/paper/L-F-pa.json" --poses 12 \
  --out "$tmp/captured" "${small[@]}" || { echo "FAIL: calibrate --capture"; exit 1; }
"$bin" calibrate --views "$tmp/captured" --out "$tmp/captured.json" -q || { echo "FAIL: calibrate --views of the capture"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
v, c = json.load(open(d + "/captured/views.json")), json.load(open(d + "/captured.json"))
cap = v["capture"]
assert cap["arm"] == "kinematic" and len(v["views"]) == 12, (cap, len(v["views"]))
start = cap["start_tip_mm"]
for view in v["views"]:  # every reported tip inside the stated box around the start
    tip = [1e3 * view["X_be"][r][3] for r in range(3)]
    assert max(abs(a - b) for a, b in zip(tip, start)) <= cap["box_mm"], (tip, start)
print("calibrate_cli_test: --capture (kinematic arm, virtual camera) then --views: %d of 12 views, error %.3f mm / "
      "%.3f deg, residual %.3f mm RMS" % (c["views"], c["translation_error_mm"], c["rotation_error_deg"],
                                          c["residual_translation_mm"]))
assert c["views"] >= 8, c["views"]
assert c["translation_error_mm"] < 2.0 and c["rotation_error_deg"] < 0.5, c
PY
# a capture stopped by a signal: the arm stops, exit 3, no views.json (viper850-sim moves in wall time)
"$bin" calibrate --capture --arm viper850-sim --camera virtual --scenario "$src/scenarios/paper/L-F-pa.json" --poses 12 \
  --out "$tmp/stopped" "${small[@]}" 2> "$tmp/err.txt" & pid=$!
for _ in $(seq 100); do [[ -e "$tmp/stopped/view-000.png" ]] && break; sleep 0.2; done
kill -TERM $pid; wait $pid; code=$?
[[ $code -eq 3 && ! -e "$tmp/stopped/views.json" ]] && grep -q "arm stopped after .* poses: interrupted by SIGTERM" "$tmp/err.txt" \
  || { echo "FAIL: capture under SIGTERM: exit $code"; cat "$tmp/err.txt"; exit 1; }
echo "calibrate_cli_test: capture under SIGTERM -> $(grep 'arm stopped' "$tmp/err.txt")"
# refused before anything moves
"$bin" calibrate --capture --arm viper850 --camera realsense --out "$tmp/real" -q 2> "$tmp/err.txt"; code=$?
[[ $code -eq 4 || $code -eq 2 ]] && [[ ! -e "$tmp/real" ]] || { echo "FAIL: real arm without --confirm-limits: exit $code"; cat "$tmp/err.txt"; exit 1; }
"$bin" calibrate --capture --arm kinematic --camera virtual --out "$tmp/noscene" -q 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 && ! -e "$tmp/noscene" ]] && grep -q "needs --scenario FILE" "$tmp/err.txt" \
  || { echo "FAIL: --camera virtual without --scenario: exit $code"; cat "$tmp/err.txt"; exit 1; }
echo "calibrate_cli_test: OK"

#!/usr/bin/env bash
# `softservo calibrate --simulate` end to end (docs/commands.md#calibrate): the virtual camera renders
# a tag36h11 carried by the tool at N poses, the camera's pose is recovered within 2 mm
# and 0.5 deg without pose noise; with pose noise the residual is reported (and larger);
# a run reads the file through /camera/calibration_file (its virtual camera where the file
# says); `--pivot` and `--table-points` merge X_e_tip and X_b_table into the file, and the
# hand-eye step run again keeps both bit for bit; `--capture` with the kinematic arm and
# the virtual camera, then `--views`, recovers it as well; a capture stops cleanly on a signal.
set -u
bin="$1"; src="$2"
arms="${3:-arms}"  # "no-arms": this build has no ViSP arms (tests/CMakeLists.txt), the steps that move one not run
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
# the virtual camera itself sits where the file says (the prediction of a rig run)
assert cam["pose_source"] == "calibration_file", cam
err = max(abs(a - b) for a, b in zip(cam["eye_mm"], c["camera_position_mm"]))
assert err < 1e-9, (cam["eye_mm"], c["camera_position_mm"])
print("calibrate_cli_test: run with the calibration: calibrated eye %s mm (true %s)" % (
    [round(v, 2) for v in cam["calibrated_eye_mm"]], cam["eye_mm"]))
PY
# the arm-only steps: X_e_tip from a pivot, X_b_table from three touched points, each merged
# into the file calibrate --views wrote; the hand-eye step again keeps both, bit for bit
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, math, sys
d = sys.argv[1]
def rot(axis, deg):
    n = math.sqrt(sum(a * a for a in axis)); x, y, z = (a / n for a in axis)
    c, s, C = math.cos(math.radians(deg)), math.sin(math.radians(deg)), 1 - math.cos(math.radians(deg))
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s], [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]
mul = lambda A, B: [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
app = lambda A, v: [sum(A[i][k] * v[k] for k in range(3)) for i in range(3)]
tip, point = [0.002, -0.001, 0.1016 + 0.25], [0.5, 0.1, 0.02]  # past the Viper 850's 101.6 mm tool changer
poses = []
for i, (axis, deg) in enumerate([((1, 0, 0), 15), ((0, 1, 0), 15), ((-1, 0, 0), 20), ((0, -1, 0), 20), ((1, 1, 0), 10),
                                 ((1, -1, 0), 25)]):
    R = mul(rot(axis, deg), mul(rot((0, 0, 1), 30 * i), rot((1, 0, 0), 180)))
    t = [p - q for p, q in zip(point, app(R, tip))]
    poses.append([R[0] + [t[0]], R[1] + [t[1]], R[2] + [t[2]], [0, 0, 0, 1]])
json.dump({"X_be": poses}, open(d + "/pivot.json", "w"))
json.dump({"X_be": [poses[0]] * 5}, open(d + "/pivot-same.json", "w"))
table = [[400, 0, -20], [700, 0, -20], [500, 250, -20]]
json.dump({"points_mm": table}, open(d + "/table.json", "w"))
# the same points touched: the flange poses of three of the pivot's orientations, moved onto them
moved = []
for P, p in zip(poses[:3], table):
    R = [row[:3] for row in P[:3]]
    t = [1e-3 * a - b for a, b in zip(p, app(R, tip))]
    moved.append([R[0] + [t[0]], R[1] + [t[1]], R[2] + [t[2]], [0, 0, 0, 1]])
json.dump({"X_be": moved}, open(d + "/table-poses.json", "w"))
json.dump({"points_mm": [[400, 0, -20], [700, 0, -20], [1000, 1, -20]]}, open(d + "/table-line.json", "w"))
json.dump({"points_mm": [[400, 0, -20], [700, 0, -20]], "origin": 1}, open(d + "/table-bad.json", "w"))
PY
cp "$tmp/from-views.json" "$tmp/merged.json"
"$bin" calibrate --pivot "$tmp/pivot.json" --out "$tmp/merged.json" -q || { echo "FAIL: calibrate --pivot"; exit 1; }
"$bin" calibrate --table-points "$tmp/table.json" --out "$tmp/merged.json" -q || { echo "FAIL: calibrate --table-points"; exit 1; }
cp "$tmp/merged.json" "$tmp/merged-before.json"
"$bin" calibrate --views "$tmp/views" --out "$tmp/merged.json" -q || { echo "FAIL: calibrate --views into a merged file"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
before, after, views = (json.load(open(d + "/%s.json" % n)) for n in ("merged-before", "merged", "from-views"))
for key in ("X_b_table", "X_e_tip", "pivot", "table_points"):
    assert after[key] == before[key], (key, before[key], after[key])  # the doubles exactly
assert after["X_bc"] == views["X_bc"], "the hand-eye step's own X_bc"
tip = [after["X_e_tip"][r][3] for r in range(3)]
assert max(abs(a - b) for a, b in zip(tip, [0.002, -0.001, 0.1016 + 0.25])) < 1e-9, tip
assert after["pivot"]["rms_residual_mm"] < 1e-6, after["pivot"]
T = after["X_b_table"]
want = [[1, 0, 0, 0.4], [0, 1, 0, 0.0], [0, 0, 1, -0.02], [0, 0, 0, 1]]
assert max(abs(a - b) for r, w in zip(T, want) for a, b in zip(r, w)) < 1e-12, T
print("calibrate_cli_test: --pivot tip %s mm, --table-points, then --views again: X_b_table, X_e_tip kept bit for bit" %
      [round(1e3 * v, 3) for v in tip])
PY
# ... the same points as flange poses through the file's X_e_tip give the same frame
cp "$tmp/merged.json" "$tmp/merged-points.json"
"$bin" calibrate --table-points "$tmp/table-poses.json" --out "$tmp/merged.json" -q || { echo "FAIL: --table-points X_be"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
a, b = json.load(open(d + "/merged-points.json")), json.load(open(d + "/merged.json"))
diff = max(abs(x - y) for r, s in zip(a["X_b_table"], b["X_b_table"]) for x, y in zip(r, s))
assert diff < 1e-8 and b["table_points"]["source"].startswith("X_be through"), (diff, b["table_points"])
assert b["X_e_tip"] == a["X_e_tip"] and b["X_bc"] == a["X_bc"], "the table step wrote another step's entries"
print("calibrate_cli_test: --table-points from flange poses through X_e_tip: X_b_table within %.1g" % diff)
PY
# refused, the file unchanged
cp "$tmp/merged.json" "$tmp/merged-kept.json"
"$bin" calibrate --table-points "$tmp/table-line.json" --out "$tmp/merged.json" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 3 ]] && grep -q "nearly collinear: the triangle's smallest angle is 0.10 deg, expected at least 15 deg" "$tmp/err.txt" \
  && cmp -s "$tmp/merged.json" "$tmp/merged-kept.json" || { echo "FAIL: collinear table points: exit $code"; cat "$tmp/err.txt"; exit 1; }
"$bin" calibrate --pivot "$tmp/pivot-same.json" --out "$tmp/merged.json" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 3 ]] && grep -q "the flange rotations do not span two axes" "$tmp/err.txt" && cmp -s "$tmp/merged.json" "$tmp/merged-kept.json" \
  || { echo "FAIL: pivot on one rotation: exit $code"; cat "$tmp/err.txt"; exit 1; }
"$bin" calibrate --table-points "$tmp/table-bad.json" --out "$tmp/merged.json" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 ]] && grep -q "table-bad.json: /origin: unknown key" "$tmp/err.txt" && cmp -s "$tmp/merged.json" "$tmp/merged-kept.json" \
  || { echo "FAIL: a bad table-points file: exit $code"; cat "$tmp/err.txt"; exit 1; }
echo "calibrate_cli_test: refused: $(head -c 150 "$tmp/err.txt")"
# a bad calibration file: exit 2 naming the key, the file and the pointer
echo '{"format": "softservo-calibration", "version": 1, "X_bc": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}' > "$tmp/bad-calib.json"
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/run-bad" "${small[@]}" --set /sensing=camera \
  --set "/camera/calibration_file=$tmp/bad-calib.json" 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 && ! -e "$tmp/run-bad" ]] && grep -q "/camera/calibration_file: .*bad-calib.json: /X_bc: expected a rotation" "$tmp/err.txt" \
  || { echo "FAIL: bad calibration file: exit $code"; cat "$tmp/err.txt"; exit 1; }
if [[ "$arms" == "no-arms" ]]; then
  echo "calibrate_cli_test: OK (this build has no ViSP arms: the rig and --capture steps not run)"
  exit 0
fi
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

#!/usr/bin/env bash
# `calibrate --pivot` / `--table-points` with the poses read from an arm
# (tools/calibrate_points.cc, docs/commands.md#calibrate-live). On a pseudo-terminal
# (script(1)) the operator's Enter takes each pose, while the tests' jog
# ($SOFTSERVO_TEST_JOG, tools/test_seams.h) moves the simulated arm between the poses as a
# pendant would; the command itself only reads poses (the arm is made read-only).
#   * kinematic arm: a pivot about a point 150 mm along the flange's z, from 6
#     orientations, gives X_e_tip = (0, 0, 150) mm, merged into calib.json (X_bc kept); each
#     pose is shown; the poses file beside calib.json re-solves to the same X_e_tip bit for
#     bit. Three table points (that tip moved 100 mm along +x, then 80 mm along +y) give
#     X_b_table: the base's axes, the origin at the first point less
#     --first-point-in-table-mm; X_e_tip kept.
#   * viper850-sim (wall time): the same table points, within 0.05 mm and 0.05 deg.
#   * refused, writing nothing: no terminal (exit 4), too few poses asked for (exit 2),
#     collinear points and rotations about one axis (exit 3, the solvers' checks), the input
#     ended before the last pose (exit 3; an answer other than Enter or q asks again), table points without X_e_tip in calib.json
#     (exit 2), --arm with a FILE of poses (exit 2), a real arm with the jog set (exit 4).
set -u
bin="$1"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
fail=0
command -v script >/dev/null || { echo "calibrate_poses_test: no script(1): skipped"; exit 0; }
json() {  # json FILE EXPR: prints EXPR of the JSON in FILE (d)
  /usr/bin/python3 -c 'import json, sys; d = json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$@"
}
jog() {  # jog NAME MOVES: writes the jog file $tmp/NAME.jog ({"moves": MOVES})
  echo "{\"moves\": $2}" > "$tmp/$1.jog"
}
on_tty() {  # on_tty INPUT JOGFILE OUTFILE ARGS...: `calibrate ARGS` on a terminal fed INPUT; sets code
  local input="$1" jogfile="$2" outfile="$3"; shift 3
  printf "$input" | SOFTSERVO_TEST_JOG="$jogfile" script -qec "$(printf '%q ' "$bin" calibrate "$@")" /dev/null \
    >"$outfile" 2>&1; code=$?
}
state() { (cd "$1" && find . -type f | sort | xargs sha256sum); }  # a folder's files and contents
expect_refused() {  # WHAT CODE TEXT DIR OUTFILE: the last command exited CODE, said TEXT, left DIR as it was
  local what="$1" want="$2" text="$3" dir="$4" outfile="$5"
  if [[ $code -eq $want ]] && grep -qF -- "$text" "$outfile" && [[ "$(state "$dir")" == "$before" ]]; then
    echo "calibrate_poses_test: $what: exit $code, $(grep -F -- "$text" "$outfile" | head -1 | tr -d '\r' | cut -c1-170)"
  else
    echo "FAIL: $what: exit $code (expected $want, '$text', nothing written)"; cat "$outfile"; fail=1
  fi
}

mkdir -p "$tmp/ok"
echo '{"format": "softservo-calibration", "version": 1, "X_bc": [[1,0,0,0.1],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]}' \
  > "$tmp/ok/calib.json"

# --- the pivot on the kinematic arm: the tip 150 mm along the flange's z held on one point
jog pivot '[{}, {"turn_deg": [15, 0, 0], "about_mm": [0, 0, 150]}, {"turn_deg": [-15, 0, 0], "about_mm": [0, 0, 150]},
  {"turn_deg": [0, 15, 0], "about_mm": [0, 0, 150]}, {"turn_deg": [0, -15, 0], "about_mm": [0, 0, 150]},
  {"turn_deg": [10, 10, 5], "about_mm": [0, 0, 150]}]'
on_tty '\n\n\n\n\n\n' "$tmp/pivot.jog" "$tmp/pivot.txt" --pivot --arm kinematic --out "$tmp/ok/calib.json"
[[ $code -eq 0 ]] || { echo "FAIL: the pivot on the arm: exit $code"; cat "$tmp/pivot.txt"; fail=1; }
for text in "pose 6 of 6: the tip on the pivot point" "pose 2: flange at (" ", turned 15.00 deg from pose 1" \
    "poses only: this command never moves the arm" "calib.pivot-poses.json"; do
  grep -qF -- "$text" "$tmp/pivot.txt" || { echo "FAIL: the pivot's terminal lacks '$text'"; cat "$tmp/pivot.txt"; fail=1; }
done
/usr/bin/python3 - "$tmp/ok" <<'PY' || { echo "FAIL: the pivot's calib.json"; fail=1; }
import json, sys
d = json.load(open(sys.argv[1] + "/calib.json"))
assert d["X_bc"] == [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]], d["X_bc"]  # kept
t = [d["X_e_tip"][i][3] * 1e3 for i in range(3)]
assert max(abs(a - b) for a, b in zip(t, [0, 0, 150])) < 1e-6, t
p = d["pivot"]
assert p["poses"] == 6 and p["rms_residual_mm"] < 1e-6 and p["file"].endswith("calib.pivot-poses.json"), p
assert p["capture"]["arm"] == "kinematic", p
poses = json.load(open(sys.argv[1] + "/calib.pivot-poses.json"))
assert len(poses["X_be"]) == 6 and poses["capture"]["poses"] == 6, poses.keys()
print("calibrate_poses_test: pivot on the arm: tip (%.7f, %.7f, %.7f) mm, residual %.2g mm RMS, spread %.1f deg"
      % (t[0], t[1], t[2], p["rms_residual_mm"], p["rotation_spread_deg"]))
PY
# the poses file re-solves to the same X_e_tip
"$bin" calibrate --pivot "$tmp/ok/calib.pivot-poses.json" --out "$tmp/resolved.json" -q \
  || { echo "FAIL: the poses file does not re-solve"; fail=1; }
[[ "$(json "$tmp/ok/calib.json" 'd["X_e_tip"]')" == "$(json "$tmp/resolved.json" 'd["X_e_tip"]')" ]] \
  && echo "calibrate_poses_test: calib.pivot-poses.json re-solves to the same X_e_tip" \
  || { echo "FAIL: re-solved X_e_tip $(json "$tmp/resolved.json" 'd["X_e_tip"]')"; fail=1; }

# --- the table points on the kinematic arm, through the X_e_tip just written
jog table '[{}, {"move_mm": [100, 0, 0]}, {"move_mm": [0, 80, 0]}]'
table_check() {  # DIR TOLERANCE_MM TOLERANCE_DEG LABEL
  /usr/bin/python3 - "$@" <<'PY'
import json, math, sys
d = json.load(open(sys.argv[1] + "/calib.json"))
tol_mm, tol_deg, label = float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
X = d["X_b_table"]
pivot = d["pivot"]["pivot_point_mm"]  # the tip at the arm's start: the first point
origin = [X[i][3] * 1e3 for i in range(3)]
want = [pivot[0] - 10, pivot[1] + 5, pivot[2]]  # less --first-point-in-table-mm 10 -5
assert max(abs(a - b) for a, b in zip(origin, want)) < tol_mm, (origin, want)
tr = sum(X[i][i] for i in range(3))
angle = math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1) / 2))))
assert angle < tol_deg, ("the table's axes are not the base's", X)
assert "X_e_tip" in d and "X_bc" in d, d.keys()  # kept
t = d["table_points"]
assert t["first_point_in_table_mm"] == [10, -5] and t["capture"]["arm"] == label, t
assert t["file"].endswith("calib.table-points-poses.json"), t["file"]
print("calibrate_poses_test: table points on %s: origin %.4f mm off, axes %.4f deg off the base's (smallest angle %.1f deg)"
      % (label, max(abs(a - b) for a, b in zip(origin, want)), angle, t["smallest_angle_deg"]))
PY
}
on_tty '\n\n\n' "$tmp/table.jog" "$tmp/table.txt" --table-points --arm kinematic --first-point-in-table-mm 10 -5 \
  --out "$tmp/ok/calib.json"
[[ $code -eq 0 ]] || { echo "FAIL: the table points on the arm: exit $code"; cat "$tmp/table.txt"; fail=1; }
grep -qF "point 2: tip at (" "$tmp/table.txt" && grep -qF "100.0 mm from the first" "$tmp/table.txt" \
  || { echo "FAIL: the table points not shown"; cat "$tmp/table.txt"; fail=1; }
table_check "$tmp/ok" 1e-6 1e-6 kinematic || { echo "FAIL: the table points' calib.json"; fail=1; }

# --- viper850-sim (wall time): the same table points
mkdir -p "$tmp/sim" && cp "$tmp/ok/calib.json" "$tmp/sim/calib.json"
on_tty '\n\n\n' "$tmp/table.jog" "$tmp/sim.txt" --table-points --arm viper850-sim --first-point-in-table-mm 10 -5 \
  --out "$tmp/sim/calib.json"
[[ $code -eq 0 ]] || { echo "FAIL: the table points on viper850-sim: exit $code"; cat "$tmp/sim.txt"; fail=1; }
table_check "$tmp/sim" 0.05 0.05 viper850-sim || { echo "FAIL: viper850-sim's table points"; fail=1; }

# --- refused, nothing written
mkdir -p "$tmp/bad" && cp "$tmp/ok/calib.json" "$tmp/bad/calib.json"
before="$(state "$tmp/bad")"
"$bin" calibrate --table-points --arm kinematic --out "$tmp/bad/calib.json" </dev/null >"$tmp/o.txt" 2>&1; code=$?
expect_refused "no terminal" 4 "each pose is taken when the operator presses Enter on a terminal, and stdin is not one" "$tmp/bad" "$tmp/o.txt"
"$bin" calibrate --pivot --arm kinematic --capture-poses 3 --out "$tmp/bad/calib.json" </dev/null >"$tmp/o.txt" 2>&1; code=$?
expect_refused "a pivot of 3 poses" 2 "--capture-poses 3: expected at least 4 with --pivot" "$tmp/bad" "$tmp/o.txt"
"$bin" calibrate --table-points --arm kinematic --capture-poses 4 --out "$tmp/bad/calib.json" </dev/null >"$tmp/o.txt" 2>&1; code=$?
expect_refused "4 table points" 2 "--capture-poses 4: expected 3 with --table-points" "$tmp/bad" "$tmp/o.txt"
"$bin" calibrate --table-points "$tmp/ok/calib.table-points-poses.json" --arm kinematic --out "$tmp/bad/calib.json" \
  </dev/null >"$tmp/o.txt" 2>&1; code=$?
expect_refused "--arm with a FILE" 2 "--arm kinematic: expected with --capture, or with --table-points / --pivot without a FILE" "$tmp/bad" "$tmp/o.txt"
"$bin" calibrate --pivot --out "$tmp/bad/calib.json" </dev/null >"$tmp/o.txt" 2>&1; code=$?
expect_refused "no FILE, no --arm" 2 "--pivot without a FILE reads the poses from the arm: expected --arm kinematic, viper850-sim or viper850" "$tmp/bad" "$tmp/o.txt"
jog collinear '[{}, {"move_mm": [50, 0, 0]}, {"move_mm": [100, 0.5, 0]}]'
on_tty '\n\n\n' "$tmp/collinear.jog" "$tmp/o.txt" --table-points --arm kinematic --out "$tmp/bad/calib.json"
expect_refused "collinear table points" 3 "smallest angle" "$tmp/bad" "$tmp/o.txt"
jog one_axis '[{}, {"turn_deg": [10, 0, 0], "about_mm": [0, 0, 150]}, {"turn_deg": [-10, 0, 0], "about_mm": [0, 0, 150]},
  {"turn_deg": [20, 0, 0], "about_mm": [0, 0, 150]}]'
on_tty '\n\n\n\n' "$tmp/one_axis.jog" "$tmp/o.txt" --pivot --arm kinematic --capture-poses 4 --out "$tmp/bad/calib.json"
expect_refused "a pivot about one axis" 3 "the flange rotations do not span two axes" "$tmp/bad" "$tmp/o.txt"
on_tty '\nq\n' "$tmp/table.jog" "$tmp/o.txt" --table-points --arm kinematic --out "$tmp/bad/calib.json"
expect_refused "the input ended early" 3 "the input was q after 1 of 3 poses" "$tmp/bad" "$tmp/o.txt"
on_tty '\n\n\nx\nq\n' "$tmp/pivot.jog" "$tmp/o.txt" --pivot --arm kinematic --out "$tmp/bad/calib.json"
expect_refused "an answer other than Enter" 3 "expected Enter (take the pose) or q (quit), got 'x'" "$tmp/bad" "$tmp/o.txt"
grep -qF "the input was q after 3 of 6 poses" "$tmp/o.txt" || { echo "FAIL: x then q: not asked again"; cat "$tmp/o.txt"; fail=1; }
mkdir -p "$tmp/notip" && echo '{"format": "softservo-calibration", "version": 1}' > "$tmp/notip/calib.json"
before="$(state "$tmp/notip")"
on_tty '\n\n\n' "$tmp/table.jog" "$tmp/o.txt" --table-points --arm kinematic --out "$tmp/notip/calib.json"
expect_refused "table points without X_e_tip" 2 "/X_e_tip: required key missing (run calibrate --pivot --out" "$tmp/notip" "$tmp/o.txt"
before="$(state "$tmp/bad")"
on_tty '\n\n\n' "$tmp/table.jog" "$tmp/o.txt" --table-points --arm viper850 --out "$tmp/bad/calib.json"
expect_refused "a real arm with the jog set" 4 "the tests' jog is for the simulated arms only" "$tmp/bad" "$tmp/o.txt"

[[ $fail -eq 0 ]] && echo "calibrate_poses_test: OK"
exit $fail

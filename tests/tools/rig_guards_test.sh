#!/usr/bin/env bash
# The rig's guards before and around motion (tools/rig_command.cc), on the kinematic arm
# and the virtual camera: the workspace box is the scenario's /robot/workspace_*_mm (an
# inverted one refused when the scenario is read, exit 2; one out of the arm's reach or
# without the start tip refused before motion, exit 4; a real arm without one refused),
# and it stops the arm at its face. A real arm is refused, when the options are read
# (exit 4, before the scenario is: a broken one is not reported), with a recorded
# session's frames (open loop) and with the tests' fault injection set. --confirm-limits
# prints the box, speed, acceleration, force cutoff, watchdog and start tip before motion;
# without a terminal a real arm needs it; on a terminal (script(1)) anything but y stops
# the run before the arm moves. SIGTSTP (Ctrl-Z) stops the arm before the process is
# suspended: resumed after 2 s, the run ends `killed` (exit 148) with the stop's latency
# after the last command well under the suspension. An arm that moves in wall time
# lowers the process's OOM and paging risks where it may (summary.json rig.memory).
# The wrist's margins (--wrist-slow-deg, --wrist-stop-deg) are shown by --confirm-limits
# and summary.json; a start within the slow margin is refused before motion (exit 4).
# /task/desired_mm is the desired point of `rig` and `run` (`rig --desired-mm` sets it);
# a non-finite or absurd one is refused when the scenario is read (exit 2), naming it.
# Reduced models (coarse 2059, truth 2059 nodes).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
scn="$src/scenarios/paper/L-F-pa.json"
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
fail=0
expect() {  # expect WHAT CODE TEXT ARGS...: `rig ARGS` exits CODE, its stderr holds TEXT
  local what="$1" want="$2" text="$3"; shift 3
  rm -rf "$tmp/o"
  "$bin" rig "$scn" --out "$tmp/o" "${small[@]}" "$@" 2>"$tmp/err" </dev/null; local code=$?
  if [[ $code -eq $want ]] && grep -qF -- "$text" "$tmp/err"; then
    echo "rig_guards_test: $what: exit $code, $(grep -F -- "$text" "$tmp/err" | head -1 | cut -c1-150)"
  else
    echo "FAIL: $what: exit $code (expected $want and '$text')"; cat "$tmp/err"; fail=1
  fi
}
json() {  # json FILE EXPR: prints EXPR of the JSON in FILE (d)
  /usr/bin/python3 -c 'import json, sys; d = json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$@"
}

# --- the workspace box
# where the arm starts (a dry run: the lab's settled tip)
"$bin" rig "$scn" --out "$tmp/dry" "${small[@]}" --set /loop/duration_s=0.1 --dry-run || fail=1
read -r x y z < <(json "$tmp/dry/summary.json" '" ".join("%.3f" % v for v in d["rig"]["start_tip_mm"])')
echo "rig_guards_test: the start tip ($x, $y, $z) mm"
expect "an inverted box" 2 "/robot/workspace_min_mm: expected below /robot/workspace_max_mm on every axis, got 100 >= 0 mm on x" \
  --set '/robot/workspace_min_mm=[100, -50, 0]' --set '/robot/workspace_max_mm=[0, 50, 100]'
expect "a box in metres" 2 "expected the tool's start (55, 0, 50.11) mm inside the box" \
  --set '/robot/workspace_min_mm=[-0.2, -0.2, -0.1]' --set '/robot/workspace_max_mm=[0.2, 0.2, 0.3]'
expect "a box beyond the arm's reach" 4 "has its corner (-10000.0, -10000.0, -10000.0) mm 17.895 m from the arm's shoulder" \
  --set '/robot/workspace_max_mm=[5000, 5000, 5000]'
# the scenario's manipulated point (55, 0) inside, the settled tip (x < 54) not
/usr/bin/python3 -c "import sys; sys.exit(0 if float('$x') < 54 else 1)" || { echo "FAIL: the start tip's x >= 54 mm"; fail=1; }
expect "the start tip outside the box" 4 "is outside the workspace box (the scenario's /robot/workspace_min_mm, workspace_max_mm) [54.0, 100.0]" \
  --set '/robot/workspace_min_mm=[54, -50, 0]' --set '/robot/workspace_max_mm=[100, 50, 100]'
I='[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]'
echo "{\"format\": \"softservo-calibration\", \"version\": 1, \"X_bc\": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]],
  \"X_b_table\": $I, \"X_e_tip\": $I}" > "$tmp/c.json"
real=(--arm viper850 --calibration "$tmp/c.json" --force netft:127.0.0.1:1)
expect "a real arm without a box" 4 "the scenario states no workspace box" "${real[@]}" --camera realsense --confirm-limits
# the box applied: 3 mm around the start in x and y, the arm stopped at its face
box_lo=$(/usr/bin/python3 -c "print([$x - 3, $y - 3, 40])"); box_hi=$(/usr/bin/python3 -c "print([55.5, $y + 3, 60])")
"$bin" rig "$scn" --out "$tmp/box" "${small[@]}" --set /loop/duration_s=1.5 \
  --set "/robot/workspace_min_mm=$box_lo" --set "/robot/workspace_max_mm=$box_hi" || fail=1
/usr/bin/python3 - "$tmp/box" "$x" <<'PY' || { echo "FAIL: the scenario's box"; fail=1; }
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
r = s["rig"]
assert s["status"] == "safety_stop" and r["safety_stop"] == "workspace", (s["status"], r["safety_stop"], r["safety_reason"])
assert r["last_command_mm_per_s"] == [0, 0, 0], r["last_command_mm_per_s"]
assert abs(r["limits"]["box_min_mm"][0] - (float(sys.argv[2]) - 3)) < 1e-9, r["limits"]
assert "outside the workspace box" in r["safety_reason"], r["safety_reason"]
# the tip never crossed a face
lo, hi = r["limits"]["box_min_mm"], r["limits"]["box_max_mm"]
assert all(lo[i] <= r["end_tip_mm"][i] <= hi[i] for i in range(3)), (r["end_tip_mm"], lo, hi)
print("rig_guards_test: the scenario's box: %s after %d frames" % (r["safety_reason"][:120], s["frames"]))
PY
# --- a real arm: never open loop, never with fault injection; refused before the
# scenario is read (this one would be exit 2) and so before any device is opened
echo '{"task": {"initial_error_mm": [1, 2, 3]}, "objcet": {}}' > "$tmp/broken.json"
mkdir -p "$tmp/session" && echo '{}' > "$tmp/session/session.json"
expect_on() {  # expect_on SCENARIO WHAT CODE TEXT ARGS...
  local s="$1"; shift; local saved="$scn"; scn="$s"; expect "$@"; scn="$saved"
}
expect_on "$tmp/broken.json" "a real arm, recorded frames" 4 "a recorded session's frames do not see the arm move" \
  "${real[@]}" --camera "$tmp/session" --confirm-limits
SOFTSERVO_TEST_RIG_FAULT=stall@5 expect_on "$tmp/broken.json" "a real arm, fault injection" 4 \
  "--arm viper850 with \$SOFTSERVO_TEST_RIG_FAULT=stall@5: the tests' fault injection is for the simulated arms only" \
  "${real[@]}" --camera realsense --confirm-limits
expect_on "$tmp/broken.json" "a real arm, no terminal, no --confirm-limits" 4 "expected --confirm-limits" \
  "${real[@]}" --camera realsense
expect_on "$tmp/broken.json" "the broken scenario itself" 2 "/objcet: unknown key" --dry-run

# --- --confirm-limits: the limits printed before motion (no terminal: the flag confirms)
"$bin" rig "$scn" --out "$tmp/confirm" "${small[@]}" --set /loop/duration_s=0.1 --confirm-limits --force-cutoff 12.5 \
  --watchdog-frames 7 --wrist-slow-deg 12.5 --wrist-stop-deg 4 </dev/null 2>"$tmp/confirm.err" \
  || { echo "FAIL: --confirm-limits"; cat "$tmp/confirm.err"; fail=1; }
wrist=$(json "$tmp/dry/summary.json" '"%.1f" % d["rig"]["start_wrist_deg"]')
for text in "workspace box  [$(/usr/bin/python3 -c "print('%.1f' % ($x - 150))")," "start tip      ($(/usr/bin/python3 -c "print('%.1f' % $x)")," \
    "speed          50.0 mm/s, acceleration 1000.0 mm/s^2, floor 5.0 mm" "force cutoff   12.50 N" \
    "watchdog       7 frames, 10.000 s" "limits confirmed by --confirm-limits (stdin is not a terminal)" \
    "wrist          joint 5 at " ", $wrist deg from its singularity (0 or 180 deg): slowed within 12.5 deg of it (a start there refused), stopped within 4.0 deg"; do
  grep -qF -- "$text" "$tmp/confirm.err" || { echo "FAIL: --confirm-limits does not print '$text'"; cat "$tmp/confirm.err"; fail=1; }
done
[[ $(json "$tmp/confirm/summary.json" 'd["status"]') != error ]] || { echo "FAIL: --confirm-limits run"; fail=1; }
# the desired point shown at the first sight is the one the run drove to, confirmed by the flag
grep -qF "desired point confirmed by --confirm-limits (stdin is not a terminal)" "$tmp/confirm.err" \
  || { echo "FAIL: --confirm-limits: the desired point not confirmed"; cat "$tmp/confirm.err"; fail=1; }
shown=$(sed -n 's/^softservo rig: the desired point (\([^)]*\)).*/\1/p' "$tmp/confirm.err")
[[ $(json "$tmp/confirm/summary.json" 'd["rig"]["desired_confirmed"] == "--confirm-limits" and max(abs(a - float(b)) for a, b in zip(d["rig"]["desired_mm"], "'"$shown"'".split(","))) < 0.051') == True ]] \
  || { echo "FAIL: the desired point shown ($shown) is not summary.json's"; fail=1; }
[[ $(json "$tmp/confirm/summary.json" '(d["rig"]["limits"]["wrist_slow_deg"], d["rig"]["limits"]["wrist_stop_deg"])') == "(12.5, 4.0)" ]] \
  || { echo "FAIL: the wrist margins in summary.json"; fail=1; }
echo "rig_guards_test: --confirm-limits printed:"; sed -n '/the limits of this run/,/wrist/p' "$tmp/confirm.err"

# --- the wrist's start check: a start within --wrist-slow-deg of the singularity is refused
# before motion (exit 4) as the other start checks are; the start itself passes a slow
# margin just below its angle; a stop margin at or above the slow one is refused (exit 2)
slow=$(/usr/bin/python3 -c "print(min(90.0, $wrist + 1))"); below=$(/usr/bin/python3 -c "print(max(0.6, $wrist - 1))")
stop=$(/usr/bin/python3 -c "print(min($below, 5) - 0.1)")
expect "a start within the wrist's slow margin ($slow deg)" 4 "refused: start pose refused: joint 5 at" \
  --set /loop/duration_s=0.1 --wrist-slow-deg "$slow"
[[ $(json "$tmp/o/summary.json" 'd["reason"].startswith("refused: start pose refused:") and d["frames"] == 0') == True ]] \
  || { echo "FAIL: the wrist's refusal in summary.json"; fail=1; }
rm -rf "$tmp/o"
"$bin" rig "$scn" --out "$tmp/o" "${small[@]}" --set /loop/duration_s=0.1 --wrist-slow-deg "$below" --wrist-stop-deg "$stop" \
  --dry-run 2>"$tmp/err" || { echo "FAIL: the start $wrist deg from the singularity refused at a slow margin of $below deg"; cat "$tmp/err"; fail=1; }
expect "a wrist stop margin above the slow one" 2 "--wrist-stop-deg: expected below --wrist-slow-deg (15 deg: the arm slows before it stops), got 20 deg" \
  --wrist-stop-deg 20
# on a terminal: asked the limits, then at the first sight the desired point; "n" (or
# anything but y / yes) to either refuses before motion, "y" to both runs
if command -v script >/dev/null; then
  for answer in n yn yy; do
    rm -rf "$tmp/tty-$answer"
    printf '%s\n' $(echo "$answer" | sed 's/./& /g') | script -qec "$(printf '%q ' "$bin" rig "$scn" --out "$tmp/tty-$answer" "${small[@]}" \
      --set /loop/duration_s=0.1 --confirm-limits)" /dev/null >"$tmp/tty-$answer.txt" 2>&1; code=$?
    grep -qF "Move the arm within these limits? [y/N]" "$tmp/tty-$answer.txt" \
      || { echo "FAIL: on a terminal: no question"; cat "$tmp/tty-$answer.txt"; fail=1; }
    case $answer in
      n) [[ $code -eq 4 ]] && [[ $(json "$tmp/tty-n/summary.json" 'd["frames"]') == 0 ]] \
           && grep -qF "the limits were not confirmed (answered 'n'" "$tmp/tty-n.txt" \
           && ! grep -qF "Drive the feature to this point?" "$tmp/tty-n.txt" \
           || { echo "FAIL: answered n: exit $code"; cat "$tmp/tty-n.txt"; fail=1; } ;;
      yn) [[ $code -eq 4 ]] && grep -qF "softservo rig: the desired point (" "$tmp/tty-yn.txt" \
           && grep -qF "Drive the feature to this point? [y/N]" "$tmp/tty-yn.txt" \
           && [[ $(json "$tmp/tty-yn/summary.json" '"the desired point was not confirmed (answered '"'"'n'"'"'" in d["reason"] and d["rig"]["desired_confirmed"] is None') == True ]] \
           || { echo "FAIL: answered y then n: exit $code"; cat "$tmp/tty-yn.txt"; fail=1; } ;;
      yy) [[ $code -eq 0 && $(json "$tmp/tty-yy/summary.json" 'd["frames"] > 0 and d["rig"]["desired_confirmed"] == "terminal"') == True ]] \
           || { echo "FAIL: answered y, y: exit $code"; cat "$tmp/tty-yy.txt"; fail=1; } ;;
    esac
    echo "rig_guards_test: on a terminal, answered $answer: exit $code"
  done
else
  echo "rig_guards_test: no script(1): the terminal's question is not tried"
fi
# --- /task/desired_mm
expect "--desired-mm, not finite" 2 "--desired-mm 0 0 nan: /task/desired_mm/2: expected a value in [-2000, 2000] mm, got nan" \
  --desired-mm 0 0 nan
expect "/task/desired_mm below the table" 2 "/task/desired_mm: expected a desired point above the table (z > 0 mm" \
  --set '/task/desired_mm=[0, 0, -5]'
expect "/task/desired_mm far from the feature" 2 "/task/desired_mm: expected a desired point within /loop/divergence_mm = 150 mm" \
  --set '/task/desired_mm=[900, 0, 60]'
"$bin" rig "$scn" --out "$tmp/desired" "${small[@]}" --set /loop/duration_s=0.1 --set '/task/desired_mm=[-54, -30, 67]' || fail=1
"$bin" run "$scn" --out "$tmp/desired-run" "${small[@]}" --set /loop/duration_s=0.1 --set '/task/desired_mm=[-54, -30, 67]' || fail=1
[[ $(json "$tmp/desired/summary.json" 'd["rig"]["desired_mm"]') == "[-54.0, -30.0, 67.0]" && \
   $(json "$tmp/desired-run/summary.json" 'd["desired_mm"]') == "[-54.0, -30.0, 67.0]" ]] \
  && echo "rig_guards_test: /task/desired_mm: rig and run take [-54, -30, 67] mm" \
  || { echo "FAIL: /task/desired_mm not used: rig $(json "$tmp/desired/summary.json" 'd["rig"]["desired_mm"]'), run $(json "$tmp/desired-run/summary.json" 'd["desired_mm"]')"; fail=1; }

# --- SIGTSTP: the arm stopped, then the process suspended
rm -rf "$tmp/tstp"
SOFTSERVO_TEST_RIG_FAULT=sigtstp@5 "$bin" rig "$scn" --out "$tmp/tstp" "${small[@]}" --set /loop/duration_s=1.5 &
pid=$!
state=""
for i in $(seq 1200); do state=$(awk '{print $3}' "/proc/$pid/stat" 2>/dev/null); [[ $state == T ]] && break; sleep 0.05; done
[[ $state == T ]] || { echo "FAIL: SIGTSTP: the process was not suspended (state '$state')"; fail=1; }
sleep 2
kill -CONT $pid; wait $pid; code=$?
[[ $code -eq 148 ]] || { echo "FAIL: SIGTSTP: exit $code, expected 148"; fail=1; }
/usr/bin/python3 - "$tmp/tstp" <<'PY' || { echo "FAIL: SIGTSTP"; fail=1; }
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
r = s["rig"]
assert s["status"] == "killed" and r["safety_stop"] == "signal", (s["status"], r["safety_stop"], s["reason"])
assert "stopped by SIGTSTP (the arm stopped before the process was suspended)" in s["reason"], s["reason"]
assert r["last_command_mm_per_s"] == [0, 0, 0], r["last_command_mm_per_s"]
# the arm was stopped before the 2 s suspension, not after it
assert r["stop_after_last_command_ms"] is not None and r["stop_after_last_command_ms"] < 1500, r["stop_after_last_command_ms"]
assert s["frames"] <= 7, s["frames"]
print("rig_guards_test: SIGTSTP: exit 148, %s; stopped %.0f ms after the last command, then suspended 2 s" % (
    s["reason"], r["stop_after_last_command_ms"]))
PY

# --- an arm that moves in wall time: the OOM score and the memory lock (where allowed)
"$bin" rig "$scn" --out "$tmp/mem" "${small[@]}" --arm viper850-sim --dry-run --set /loop/duration_s=0.2 >/dev/null || fail=1
/usr/bin/python3 - "$tmp/mem" "$tmp/dry" <<'PY' || { echo "FAIL: rig.memory"; fail=1; }
import json, sys
m = json.load(open(sys.argv[1] + "/summary.json"))["rig"]["memory"]
assert json.load(open(sys.argv[2] + "/summary.json"))["rig"]["memory"] is None  # (the kinematic arm)
notes = " ".join(m["notes"])
assert m["oom_score_adj"] == -1000 or "oom_score_adj not lowered to -1000" in notes, m
assert m["memory_locked"] or "memory not locked" in notes, m
print("rig_guards_test: viper850-sim: oom_score_adj %s, memory locked %s %s" % (m["oom_score_adj"], m["memory_locked"], m["notes"]))
PY
exit $fail

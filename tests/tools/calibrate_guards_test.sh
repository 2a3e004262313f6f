#!/usr/bin/env bash
# `softservo calibrate --capture` moves the arm under the rig's guards (rig/arm_guard.h),
# each shown missing-proof on the calibrate path with the kinematic arm or ViSP's
# simulated Viper 850, the virtual lab's camera and the fake Net F/T
# (tests/tools/fake_netft.py):
#   * a capture pose whose tip is outside the workspace box (the scenario's
#     /robot/workspace_*_mm) refused before the arm moves (exit 4, nothing written);
#   * a force over the cutoff from the Net F/T during the motion stops the arm (exit 3,
#     force_cutoff, no views.json);
#   * a driver call that hangs times out (TimedArm) and the watchdog stops the arm (exit 3);
#   * a stalled capture is stopped by the watchdog (exit 3, watchdog);
#   * a real arm refused without a real force sensor, without X_e_tip, with the tests'
#     fault injection set; unknown devices refused with the registered choices (exit 2).
# Reduced models (coarse and truth 2059 nodes).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"
server=""
cleanup() { [[ -n "$server" ]] && kill "$server" 2>/dev/null; wait 2>/dev/null; rm -rf "$tmp"; }
trap cleanup EXIT
scn="$src/scenarios/paper/L-F-pa.json"
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
cap=(calibrate --capture --camera virtual --scenario "$scn" "${small[@]}")
fail=0
expect() {  # expect WHAT CODE TEXT ARGS...: `softservo ARGS` exits CODE, its stderr holds TEXT
  local what="$1" want="$2" text="$3"; shift 3
  "$bin" "$@" 2>"$tmp/err" </dev/null; local code=$?
  if [[ $code -eq $want ]] && grep -qF -- "$text" "$tmp/err"; then
    echo "calibrate_guards_test: $what: exit $code, $(grep -F -- "$text" "$tmp/err" | head -1 | cut -c1-190)"
  else
    echo "FAIL: $what: exit $code (expected $want and '$text')"; cat "$tmp/err"; fail=1
  fi
}

# where the kinematic arm starts (a capture of 3 poses)
"$bin" "${cap[@]}" --arm kinematic --poses 3 --out "$tmp/start" || { echo "FAIL: a 3-pose capture"; exit 1; }
read -r z < <(/usr/bin/python3 -c 'import json, sys; print("%.3f" % json.load(open(sys.argv[1]))["capture"]["start_tip_mm"][2])' "$tmp/start/views.json")

# --- the box: the scenario's top face 5 mm above the start tip; the poses go up to 30 mm up
expect "a pose outside the box" 4 "is outside the workspace box" "${cap[@]}" --arm kinematic --out "$tmp/boxed" \
  --set '/robot/workspace_min_mm=[-300, -300, 0]' --set "/robot/workspace_max_mm=[300, 300, $(/usr/bin/python3 -c "print($z + 5)")]"
grep -qF "the arm did not move" "$tmp/err" || { echo "FAIL: the box refusal does not say the arm did not move"; fail=1; }
[[ ! -e "$tmp/boxed" ]] || { echo "FAIL: a refused capture wrote $tmp/boxed"; fail=1; }

# --- the force: 30 N from the 200th record on (after the tare), cutoff 10 N
/usr/bin/python3 "$src/tests/tools/fake_netft.py" --port-file "$tmp/ports" --log "$tmp/netft.log" \
  --force 0,0,0 --force-after 200:0,0,30 & server=$!
for _ in $(seq 200); do [[ -s "$tmp/ports" ]] && break; sleep 0.05; done
read -r rdt http < "$tmp/ports"
expect "a force over the cutoff" 3 "> cutoff 10.000 N (stop: force_cutoff)" "${cap[@]}" --arm kinematic \
  --force "netft:127.0.0.1:$rdt" --force-http-port "$http" --out "$tmp/force"
[[ ! -e "$tmp/force/views.json" ]] || { echo "FAIL: a capture stopped by the force wrote views.json"; fail=1; }
kill -TERM $server; wait $server || { echo "FAIL: the fake Net F/T saw a malformed request"; cat "$tmp/netft.log"; fail=1; }
server=""

# --- a hung position read (viper850-sim: the watchdog's period 10 x 33 ms is the calls' timeout)
SOFTSERVO_TEST_RIG_FAULT=hang@20 expect "a hung driver call" 3 "did not return within" "${cap[@]}" --arm viper850-sim \
  --out "$tmp/hang"
[[ ! -e "$tmp/hang/views.json" ]] || { echo "FAIL: a hung capture wrote views.json"; fail=1; }
# --- a stalled capture (4 s without a command)
SOFTSERVO_TEST_RIG_FAULT=stall@20 expect "a stalled capture" 3 "(stop: watchdog)" "${cap[@]}" --arm viper850-sim \
  --out "$tmp/stall"

# --- refusals before anything moves
I='[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]'
echo "{\"X_e_tip\": $I}" > "$tmp/tip.json"
real=(calibrate --capture --arm viper850 --camera realsense --confirm-limits -q)
expect "a real arm without a force sensor" 4 "needs a real force sensor" "${real[@]}" --out "$tmp/r1"
expect "a real arm without X_e_tip" 4 "needs --calibration FILE with X_e_tip" "${real[@]}" --force netft:127.0.0.1:1 \
  --out "$tmp/r2"
SOFTSERVO_TEST_RIG_FAULT=hang@1 expect "a real arm with the fault seam set" 4 \
  "the tests' fault injection is for the simulated arms only" "${real[@]}" --force netft:127.0.0.1:1 \
  --calibration "$tmp/tip.json" --out "$tmp/r3"
expect "an unknown arm" 2 "--arm: expected kinematic, viper850-sim or viper850, got 'ur5'" "${cap[@]}" --arm ur5 \
  --out "$tmp/r4"
mkdir -p "$tmp/session" && echo '{}' > "$tmp/session/session.json"
expect "a session as the capture's camera" 2 "--camera: expected virtual or realsense, got" calibrate --capture \
  --arm kinematic --camera "$tmp/session" --out "$tmp/r5" -q
for d in r1 r2 r3 r4 r5; do [[ ! -e "$tmp/$d" ]] || { echo "FAIL: refused $d wrote its folder"; fail=1; }; done
[[ $fail -eq 0 ]] && echo "calibrate_guards_test: OK"
exit $fail

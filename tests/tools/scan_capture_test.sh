#!/usr/bin/env bash
# `softservo scan --camera` from captures that need no model (docs/commands.md#scan):
# two camera placements of the same object (L-F's half ball, 4000-node truth), each
# recorded as a session by `rig --dry-run --record` with its own calibration
# (`calibrate --simulate` at that placement), scanned alone and merged:
#   - one view agrees with the virtual one-view scan from the same camera (2 %);
#   - the merged views' volume is nearer the settled truth's than either view alone's
#     (what one view cannot see, the other fills);
#   - a crop box around the object changes the volume by < 0.5 % and leaves points out (the
#     stick above it); one beside the object leaves nothing: exit 3, the frames' reasons;
#   - bad input: --camera virtual (the lab's camera needs an arm), a folder without
#     session.json, --camera realsense in a build without librealsense2, calibrations not
#     one per camera, an inverted crop box, a crop box without --camera: exit 2, named.
#   scan_capture_test.sh SOFTSERVO REPO
set -uo pipefail
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
S="$src/scenarios/paper/L-F-pa.json"
m=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache")
fail=0
second=(--set '/camera/eye_mm=[250,0,450]')
"$bin" calibrate --simulate "$S" --poses 12 --out "$tmp/c1.json" "${m[@]}" -q || { echo "FAIL: calibrate 1"; exit 1; }
"$bin" calibrate --simulate "$S" --poses 12 --out "$tmp/c2.json" "${m[@]}" "${second[@]}" -q || { echo "FAIL: calibrate 2"; exit 1; }
rec() {  # rec NAME CALIB ARGS...: a session of the object seen from the scenario's camera (+ ARGS)
  local name="$1" calib="$2"; shift 2
  "$bin" rig "$S" --arm kinematic --camera virtual --dry-run --out "$tmp/r-$name" --record "$tmp/$name" "${m[@]}" \
    --set /loop/duration_s=0.1 --calibration "$calib" -q "$@" 2>"$tmp/rec.err" \
    || { echo "FAIL: rig --record $name"; cat "$tmp/rec.err"; exit 1; }
}
rec s1 "$tmp/c1.json"
rec s2 "$tmp/c2.json" "${second[@]}"
"$bin" scan "$S" --views 1 "${m[@]}" --out "$tmp/v1.msh" -q > "$tmp/v1.txt" || { echo "FAIL: virtual scan"; exit 1; }
vol() { sed -n 's/^surface volume  \([0-9.]*\) cm^3.*/\1/p' "$1"; }
truth=$(sed -n 's/^truth volume    \([0-9.]*\) cm^3 settled.*/\1/p' "$tmp/v1.txt")
scan() {  # scan OUT ARGS...
  local out="$1"; shift
  "$bin" scan "$@" --nodes 2059 --out "$tmp/$out.msh" -q > "$tmp/$out.txt" 2>"$tmp/$out.err" \
    || { echo "FAIL: scan $*"; cat "$tmp/$out.err"; fail=1; }
}
scan one1 --camera "$tmp/s1" --calibration "$tmp/c1.json"
scan one2 --camera "$tmp/s2" --calibration "$tmp/c2.json"
scan both --camera "$tmp/s1" --camera "$tmp/s2" --calibration "$tmp/c1.json" --calibration "$tmp/c2.json"
box=(--crop-min-mm -120 -90 -1 --crop-max-mm 120 90 75)
scan crop --camera "$tmp/s1" --camera "$tmp/s2" --calibration "$tmp/c1.json" --calibration "$tmp/c2.json" "${box[@]}"
grep -q "^frames used     6 of 6, from 2 camera placements" "$tmp/both.txt" || { echo "FAIL: merged frames"; cat "$tmp/both.txt"; fail=1; }
/usr/bin/python3 - "$truth" "$(vol "$tmp/v1.txt")" "$(vol "$tmp/one1.txt")" "$(vol "$tmp/one2.txt")" "$(vol "$tmp/both.txt")" \
  "$(vol "$tmp/crop.txt")" "$(sed -n 's/.*: \([0-9]*\) points left out/\1/p' "$tmp/crop.txt")" <<'PY' || fail=1
import sys
truth, virtual, one1, one2, both, crop, left = map(float, sys.argv[1:])
err = lambda v: 100 * (v / truth - 1)
print("scan_capture_test: settled truth %.1f cm^3; virtual one view %.1f%%; session 1 %.1f%%, session 2 %.1f%%, merged %.1f%%, merged + crop %.1f%% (%d points left out)"
      % (truth, err(virtual), err(one1), err(one2), err(both), err(crop), left))
ok = True
if abs(one1 / virtual - 1) > 0.02: print("FAIL: session 1 against the virtual one-view scan"); ok = False
if not abs(err(both)) < min(abs(err(one1)), abs(err(one2))): print("FAIL: the merged views are not nearer the truth"); ok = False
if abs(crop / both - 1) > 0.005 or left <= 0: print("FAIL: the crop box around the object"); ok = False
sys.exit(0 if ok else 1)
PY
"$bin" scan --camera "$tmp/s1" --calibration "$tmp/c1.json" --crop-min-mm 200 200 0 --crop-max-mm 300 300 10 \
  --nodes 2059 --out "$tmp/x.msh" -q >/dev/null 2>"$tmp/err"; code=$?
[[ $code -eq 3 ]] && grep -q "no frame of .* showed the object" "$tmp/err" && grep -q "outside the crop box" "$tmp/err" \
  || { echo "FAIL: a crop box beside the object: exit $code"; cat "$tmp/err"; fail=1; }
bad() {  # bad WHAT TEXT ARGS...: exit 2, the message holds TEXT, nothing written
  local what="$1" text="$2"; shift 2
  rm -f "$tmp/bad.msh"
  "$bin" scan "$@" --nodes 2059 --out "$tmp/bad.msh" -q >/dev/null 2>"$tmp/err"; local code=$?
  [[ $code -eq 2 && ! -e "$tmp/bad.msh" ]] && grep -qF -- "$text" "$tmp/err" \
    || { echo "FAIL: $what: exit $code (expected 2 and '$text')"; cat "$tmp/err"; fail=1; }
  echo "scan_capture_test: $what: exit $code, $(head -c 160 "$tmp/err")"
}
bad "--camera virtual" "--camera: expected realsense or a recorded session's folder (with session.json), got 'virtual'" \
  --camera virtual --calibration "$tmp/c1.json"
bad "a folder without session.json" "got '$tmp/cache'" --camera "$tmp/cache" --calibration "$tmp/c1.json"
if "$bin" scan --help | grep -q "realsense" && ! "$bin" rig --help | grep -q "realsense: .*(not in this build)" ; then
  echo "scan_capture_test: this build has librealsense2: --camera realsense not tried without a camera"
else
  bad "--camera realsense, not built" "--camera realsense: this build has no librealsense2" --camera realsense \
    --calibration "$tmp/c1.json"
fi
bad "calibrations not one per camera" "--calibration: expected one file for every --camera (2) or one for all, got 3" \
  --camera "$tmp/s1" --camera "$tmp/s2" --calibration "$tmp/c1.json" --calibration "$tmp/c2.json" --calibration "$tmp/c1.json"
bad "an inverted crop box" "--crop-min-mm, --crop-max-mm: expected min < max on every axis" \
  --camera "$tmp/s1" --calibration "$tmp/c1.json" --crop-min-mm 0 0 0 --crop-max-mm 10 -10 10
bad "a crop box without --camera" "--crop-min-mm / --crop-max-mm: expected with --camera" "$S" "${box[@]}"
[[ $fail -eq 0 ]] && echo "scan_capture_test: passed"
exit $fail

#!/usr/bin/env bash
# Every command loads its scenario through one loader (LoadScenario, scenario/scenario_file.h),
# which carries where each value came from: a bad value given by --set names the --set, one
# in a file names the file (a base file as "B (base of F)") and the key, for `rig`,
# `calibrate` and `replay` (a recorded session's config.json) as for `run`. Each refusal is
# exit 2 before any arm moves or any loop runs.
set -u
bin="$1"; src="$2"
arms="${3:-arms}"  # "no-arms": this build has no ViSP arms or calibration (tests/CMakeLists.txt): rig and calibrate not run
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
scenario="$src/scenarios/paper/L-F-pa.json"
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
fail=0
# a bad /loop/duration_s in a base file, read through a child that changes something else
printf '{"base": "%s", "loop": {"duration_s": -1}}\n' "$scenario" > "$tmp/bad-base.json"
printf '{"base": "bad-base.json", "seed": 2}\n' > "$tmp/child.json"
printf '{"base": "%s", "loop": {"duration_s": -1}}\n' "$scenario" > "$tmp/bad.json"

# expect NAME WANT CMD...: exit 2 and WANT (a fixed string) in stderr
expect() {
  local name="$1" want="$2"; shift 2
  "$@" > /dev/null 2> "$tmp/err"; local code=$?
  if [[ $code -ne 2 ]]; then
    echo "FAIL: $name: exit $code, expected 2"; cat "$tmp/err"; fail=1
  elif ! grep -qF -- "$want" "$tmp/err"; then
    echo "FAIL: $name: the message does not name '$want':"; cat "$tmp/err"; fail=1
  else
    echo "ok: $name: $(grep -F -- "$want" "$tmp/err" | head -1)"
  fi
}
set_bad="--set /loop/duration_s=-1: /loop/duration_s:"
file_bad="$tmp/bad.json: /loop/duration_s:"
base_bad="$tmp/bad-base.json (base of $tmp/child.json): /loop/duration_s:"

if [[ "$arms" == arms ]]; then
  expect "rig --set" "$set_bad" "$bin" rig "$scenario" --arm kinematic --camera virtual --out "$tmp/o1" "${small[@]}" --set /loop/duration_s=-1
  expect "rig file" "$file_bad" "$bin" rig "$tmp/bad.json" --arm kinematic --camera virtual --out "$tmp/o2" "${small[@]}"
  expect "rig base file" "$base_bad" "$bin" rig "$tmp/child.json" --arm kinematic --camera virtual --out "$tmp/o3" "${small[@]}"
  expect "calibrate --set" "$set_bad" "$bin" calibrate --simulate "$scenario" --poses 12 --out "$tmp/c1.json" "${small[@]}" --set /loop/duration_s=-1
  expect "calibrate file" "$file_bad" "$bin" calibrate --simulate "$tmp/bad.json" --poses 12 --out "$tmp/c2.json" "${small[@]}"
fi
expect "run --set" "$set_bad" "$bin" run "$scenario" --out "$tmp/o4" "${small[@]}" --set /loop/duration_s=-1
expect "run base file" "$base_bad" "$bin" run "$tmp/child.json" --out "$tmp/o5" "${small[@]}"
for out in o1 o2 o3 o4 o5 c1.json c2.json; do
  [[ -e "$tmp/$out" ]] && { echo "FAIL: a refused command wrote $out"; fail=1; }
done

# replay: a short recorded camera run, its session's config.json made bad, or a bad --set
"$bin" run "$scenario" --out "$tmp/recorded" "${small[@]}" --set /sensing=camera --set /loop/duration_s=0.1 \
  --record "$tmp/session" || { echo "FAIL: the recorded run"; exit 1; }
"$bin" replay "$tmp/session" --out "$tmp/r0" --cache "$tmp/cache" -q --set /controller/gp=0.5 \
  || { echo "FAIL: replay with a good --set"; fail=1; }
expect "replay --set" "$set_bad" "$bin" replay "$tmp/session" --out "$tmp/r1" --cache "$tmp/cache" -q --set /loop/duration_s=-1
/usr/bin/python3 - "$tmp/session/config.json" <<'PY' || exit 1
import json, sys
c = json.load(open(sys.argv[1])); c["loop"]["duration_s"] = -1; json.dump(c, open(sys.argv[1], "w"), indent=2)
PY
expect "replay config.json" "$tmp/session/config.json: /loop/duration_s:" "$bin" replay "$tmp/session" --out "$tmp/r2" --cache "$tmp/cache" -q
exit $fail

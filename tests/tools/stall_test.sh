#!/usr/bin/env bash
# Runs that cannot make progress (docs/commands.md#exit) stop early as `stalled`, with the
# cause in the reason and on the console's last line; reduced models, /loop/stall_time_s
# shortened to 4 s so that each run stops within ~8 s of simulated time:
#  - a desired point out of reach at the table top (S-F, 55 mm down: 2 mm above the table,
#    under the tool's floor; 70 mm down, below the table, stalls the same way but is bad
#    input once desired points are validated): PA's command saturated along gamma^inf's
#    weak direction, with sigma_min/sigma_max;
#  - a manipulated point beside the fixed side (S-N with the tool at x = -82 mm, the
#    clamp below -85 mm): the tool held on its floor.
# The same cases with /loop/stall_time_s = 0 run to the time limit (timeout).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
base=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache")
small=("${base[@]}" --set /loop/duration_s=15 --set /loop/stall_time_s=4)
check() {  # name, expected words in the reason
  local name="$1"; shift
  /usr/bin/python3 - "$tmp/$name" "$@" <<'PY' || exit 1
import json, sys
d, words = sys.argv[1], sys.argv[2:]
s = json.load(open(d + "/summary.json"))
last = open(d + "/console.txt").read().rstrip("\n").split("\n")[-1]
assert s["status"] == "stalled", (d, s["status"], s["reason"])
assert s["frames"] < 15 * 30, ("it stopped early", s["frames"])
for w in words:
    assert w in s["reason"], (w, s["reason"])
assert last.strip() == s["reason"], ("the console's last line repeats the reason", last)
print("stall_test: %s stalled after %.1f s: %s" % (d.split("/")[-1], s["frames"] / 30.0, s["reason"]))
PY
}
"$bin" run "$src/scenarios/paper/S-F-pa.json" --out "$tmp/below" "${small[@]}" \
  --set '/task/initial_error_mm=[10,10,-55]' > "$tmp/below.txt" 2>/dev/null || { echo "FAIL: below run failed"; exit 1; }
mv "$tmp/below.txt" "$tmp/below/console.txt"
check below "no progress for 4.0 s" "saturated along gamma_f's weak direction" "sigma_min/sigma_max = "
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/beside" "${small[@]}" \
  --set '/task/manipulated_xy_mm=[-82,0]' > "$tmp/beside.txt" 2>/dev/null || { echo "FAIL: beside run failed"; exit 1; }
mv "$tmp/beside.txt" "$tmp/beside/console.txt"
check beside "no progress for 4.0 s" "the tool rested on its workspace floor"
# off: the same run goes to its time limit
"$bin" run "$src/scenarios/paper/S-F-pa.json" --out "$tmp/off" "${base[@]}" --set /loop/duration_s=6 \
  --set /loop/stall_time_s=0 --set '/task/initial_error_mm=[10,10,-55]' -q || { echo "FAIL: off run failed"; exit 1; }
/usr/bin/python3 -c "
import json, sys
s = json.load(open('$tmp/off/summary.json'))
assert s['status'] == 'timeout' and s['frames'] == 180, (s['status'], s['frames'])
print('stall_test: with /loop/stall_time_s = 0 the same run times out after 6 s')" || exit 1

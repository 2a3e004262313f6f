#!/usr/bin/env bash
# Bad sensing through the virtual camera (docs/scenario.md, /camera/faults): scripted faults — marker
# occluded, no object in view, all-NaN depth, a repeated (stale) frame — each give
# frames with no command (velocity 0), sensing_valid = 0 and a reason in the time
# series; a fault longer than /loop/max_invalid_s stops the run with sensing_lost.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
# the marker's frames as invalid as the others: the feature carried on the model is
# hidden_marker_test.sh's
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --set /sensing=camera --set /loop/feature_model/enabled=false
       --cache "$tmp/cache" -q)
faults='[{"kind":"occlude_marker","from_s":0.5,"to_s":0.8},{"kind":"no_object","from_s":1.2,"to_s":1.5},{"kind":"nan_depth","from_s":1.9,"to_s":2.2},{"kind":"repeat_frame","from_s":2.6,"to_s":2.9}]'
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/faults" "${small[@]}" --set /loop/duration_s=3.3 \
  --set "/camera/faults=$faults" || { echo "FAIL: fault run failed"; exit 1; }
/usr/bin/python3 - "$tmp/faults" <<'PY' || exit 1
import csv, json, sys
d = sys.argv[1]
s = json.load(open(d + "/summary.json"))
rows = list(csv.DictReader(open(d + "/timeseries.csv")))
assert s["status"] == "timeout", s  # ran to the end: every fault was shorter than max_invalid_s
windows = {"occlude_marker": (0.5, 0.8, "marker"), "no_object": (1.2, 1.5, "object"),
           "nan_depth": (1.9, 2.2, "depth"), "repeat_frame": (2.6, 2.9, "stale frame")}
eps = 1e-9
for kind, (a, b, word) in windows.items():
    inside = [r for r in rows if a - eps <= float(r["t_s"]) < b - eps]
    assert inside, kind
    for r in inside:
        v = sum(float(r[k]) ** 2 for k in ("vel_x_mps", "vel_y_mps", "vel_z_mps"))
        assert r["sensing_valid"] == "0", (kind, r["t_s"], r["sensing_valid"])
        assert v == 0.0, (kind, r["t_s"], "a command was sent on an invalid frame", v)
        assert word in r["sensing_note"], (kind, r["t_s"], r["sensing_note"])
    print("sensing_fault_test: %-14s %d frames without a command: %s" % (kind, len(inside), inside[0]["sensing_note"][:70]))
valid = [r for r in rows if not any(a - eps <= float(r["t_s"]) < b - eps for a, b, _ in windows.values())]
assert all(r["sensing_valid"] == "1" for r in valid), [r["t_s"] for r in valid if r["sensing_valid"] != "1"][:5]
moving = [r for r in valid if float(r["vel_x_mps"]) != 0.0]
assert len(moving) > 0.8 * len(valid), ("valid frames should command", len(moving), len(valid))
PY
# the quick-start plotter reads a time series whose sensing_note holds text (commas quoted)
/usr/bin/python3 "$src/tools/plot_run.py" "$tmp/faults" --out "$tmp/faults.png" --table > "$tmp/table.md" \
  || { echo "FAIL: plot_run.py on a camera run"; exit 1; }
[[ -s "$tmp/faults.png" ]] && grep -q "| S-N-pa | pa |" "$tmp/table.md" || { echo "FAIL: plot_run.py output"; cat "$tmp/table.md"; exit 1; }

# a fault that lasts: sensing_lost after max_invalid_s, and the summary says why
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/lost" "${small[@]}" --set /loop/duration_s=5 \
  --set /loop/max_invalid_s=1.0 --set '/camera/faults=[{"kind":"occlude_marker","from_s":1.0,"to_s":10}]' \
  || { echo "FAIL: lost run failed"; exit 1; }
/usr/bin/python3 - "$tmp/lost" <<'PY' || exit 1
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
assert s["status"] == "sensing_lost", s["status"]
assert "marker" in s["reason"], s["reason"]
assert 60 <= s["frames"] <= 64, s["frames"]  # 1 s of valid frames + 1 s without, then stop
print("sensing_fault_test: lasting occlusion -> %s after %d frames: %s" % (s["status"], s["frames"], s["reason"][:80]))
PY
echo "sensing_fault_test: OK"

#!/usr/bin/env bash
# `softservo compare RIG_RUN SIM_RUN --out DIR` on two run folders made here with known
# curves: the rig's error is the simulator's + 1 mm at the same recorded time, the rig's
# frames stamped 10 % farther apart than the simulator's and from another origin, one of
# them without a stamp (a grab that timed out; its error garbage): aligned by the stamps the
# curve difference is 1 mm RMS and at most over the 54 stamped rig frames the simulator
# covers (by frame index x dt it would not be); the drifts are linear in t (their final
# means over config.json's /loop/final_window_s are known); compare.json's figures and
# differences, compare.md's table and the PNG are checked. Bad run folders and runs of two
# tasks (another desired point, another coarse model or feature): exit 2, the file or the
# difference named, nothing written.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, os, sys
d = sys.argv[1]
header = ("t_s,stamp_s,err_x_mm,err_y_mm,err_z_mm,err_norm_mm,force_n,vel_x_mps,vel_y_mps,vel_z_mps,tool_dx_mm,tool_dy_mm,"
          "tool_dz_mm,model_drift_mm,model_feature_error_mm,sensing_valid,gamma_rank,static_gamma_ok,gamma_f_00,"
          "gamma_f_01,gamma_f_02,gamma_f_10,gamma_f_11,gamma_f_12,gamma_f_20,gamma_f_21,gamma_f_22,ind_r_f_x_mm,"
          "ind_r_f_y_mm,ind_r_f_z_mm,true_err_norm_mm,observed_nodes,tool_at_floor,sensing_note")
n = len(header.split(","))
model = {"nodes": 2059, "tets": 9000, "springs": 12000, "manipulated_node": 17,
         "feature": {"nodes": [3, 4, 5], "weights": [0.25, 0.5, 0.25]}, "rest_state_hash": "0123456789abcdef"}
def run(name, offset, drift_slope, final, t1mm, force, window, stamp0, spacing, desired_key):
    os.makedirs(f"{d}/{name}")
    rows = [header]
    for k in range(61):  # 0 .. 2 s at 30 Hz
        t = k / 30.0
        s = spacing * t  # the frame's recorded time
        e = 8.0 * (1.0 - s / 2.0) + 0.2 + offset
        stamp = stamp0 + s
        if name == "rig" and k == 10:
            stamp, e = float("nan"), 1000.0  # no frame: no stamp, the error not comparable
        row = [t, stamp, 0, 0, e, e, force * t / 2.0] + [0] * 6 + [drift_slope * t] + [0] * (n - 15) + ['""']
        rows.append(",".join(repr(v) if not isinstance(v, str) else v for v in row))
    open(f"{d}/{name}/timeseries.csv", "w").write("\n".join(rows) + "\n")
    summary = {"status": "converged" if t1mm is not None else "timeout", "reason": f"{name} reason",
               "final_error_mm": final, "time_to_1mm_s": t1mm, "max_force_n": force, "frames": 61,
               "scenario": "L-F-pa", "model": {"coarse": dict(model, observed_surface_nodes=700)}}
    if desired_key == "rig":
        summary["rig"] = {"desired_mm": [10.0, 0.5, 60.0]}
    else:
        summary["desired_mm"] = [10.0, 0.5, 60.25]
    json.dump(summary, open(f"{d}/{name}/summary.json", "w"))
    json.dump({"loop": {"final_window_s": window}}, open(f"{d}/{name}/config.json", "w"))
run("rig", 1.0, 0.3, 1.25, None, 2.5, 0.5, 1.7e9 + 5.0, 1.1, "rig")
run("sim", 0.0, 0.1, 0.25, 1.8, 2.0, 1.0, 0.0, 1.0, "run")
PY
"$bin" compare "$tmp/rig" "$tmp/sim" --out "$tmp/cmp" -q || { echo "FAIL: compare"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY' || exit 1
import json, sys
d = sys.argv[1]
c = json.load(open(d + "/cmp/compare.json"))
close = lambda a, b: abs(a - b) < 1e-9
mean = lambda xs: sum(xs) / len(xs)
ts = [k / 30.0 for k in range(61)]
assert c["format"] == "softservo-compare" and c["same_scenario"], c
rig, sim, diff = c["rig"], c["sim"], c["difference"]
assert rig["status"] == "timeout" and sim["status"] == "converged", (rig, sim)
assert rig["time_to_1mm_s"] is None and close(sim["time_to_1mm_s"], 1.8), (rig, sim)
assert close(diff["final_error_mm"], 1.0) and close(diff["max_force_n"], 0.5) and diff["time_to_1mm_s"] is None, diff
# drift: mean over the last final_window_s (0.5 s for the rig, 1 s for the simulator), max at t = 2 s
want_rig = mean([0.3 * t for t in ts if t > 2.0 - 0.5 - 1e-12])
want_sim = mean([0.1 * t for t in ts if t > 2.0 - 1.0 - 1e-12])
assert close(rig["model_drift_final_mm"], want_rig) and close(sim["model_drift_final_mm"], want_sim), (rig, sim)
assert close(rig["model_drift_max_mm"], 0.6) and close(sim["model_drift_max_mm"], 0.2), (rig, sim)
assert close(diff["model_drift_final_mm"], want_rig - want_sim), diff
cur = c["error_curves"]
# aligned by the stamps: the rig frames k <= 54 (1.1 k / 30 <= 2 s) but the stampless 10th
assert cur["frames"] == 54 and abs(cur["rms_diff_mm"] - 1.0) < 1e-5 and abs(cur["max_diff_mm"] - 1.0) < 1e-5, cur
assert close(c["task"]["desired_gap_mm"], 0.25) and c["task"]["model"]["feature"]["nodes"] == [3, 4, 5], c["task"]
assert c["plot"] == "compare.png", c
png = open(d + "/cmp/compare.png", "rb").read()
assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000, len(png)
md = open(d + "/cmp/compare.md").read()
for row in ("| final \\|e\\| (mm) | 1.250 | 0.250 | +1.000 |", "| time to 1 mm (s) | never | 1.80 | – |",
            "| max \\|F\\| (N) | 2.500 | 2.000 | +0.500 |", "![error, force and drift](compare.png)"):
    assert row in md, (row, md)
print("compare_cli_test: final |e| diff %.3f mm, drift %.4f / %.4f mm, curves %.3f mm RMS over %d frames" % (
    diff["final_error_mm"], rig["model_drift_final_mm"], sim["model_drift_final_mm"], cur["rms_diff_mm"], cur["frames"]))
PY
# bad run folders: exit 2, the file named, nothing written
bad() {  # name, folder setup command, words expected in the message
  local name="$1" setup="$2"; shift 2
  rm -rf "$tmp/bad" "$tmp/bad-out"; cp -r "$tmp/rig" "$tmp/bad"
  (cd "$tmp/bad" && eval "$setup")
  "$bin" compare "$tmp/bad" "$tmp/sim" --out "$tmp/bad-out" -q 2> "$tmp/err.txt"; local code=$?
  [[ $code -eq 2 && ! -e "$tmp/bad-out" ]] || { echo "FAIL: $name: exit $code"; cat "$tmp/err.txt"; exit 1; }
  for word in "$@"; do
    grep -qF -- "$word" "$tmp/err.txt" || { echo "FAIL: $name: message lacks '$word':"; cat "$tmp/err.txt"; exit 1; }
  done
  echo "compare_cli_test: $name -> $(head -c 160 "$tmp/err.txt")"
}
bad "no summary" "rm summary.json" "bad/summary.json: missing"
bad "no time series" "rm timeseries.csv" "bad/timeseries.csv: missing"
bad "summary not JSON" "echo '{\"status\": ' > summary.json" "bad/summary.json"
bad "no final error" "sed -i 's/\"final_error_mm\"/\"final\"/' summary.json" "bad/summary.json: /final_error_mm: expected a number"
bad "not a number" "sed -i '5s/^[^,]*,/zz,/' timeseries.csv" "bad/timeseries.csv:5: column t_s: not a number: 'zz'"
bad "short row" "sed -i '7s/,[^,]*\$//' timeseries.csv" "bad/timeseries.csv:7: expected 34 fields, got 33"
bad "no stamps" "sed -i '1s/stamp_s/stamp/' timeseries.csv" "bad/timeseries.csv:1: header lacks column stamp_s"
bad "stamps backwards" "sed -i '20s/^\\([^,]*\\),[^,]*,/\\1,1.0,/' timeseries.csv" "bad/timeseries.csv:20: stamp_s goes backwards"
# two runs of different tasks: refused before anything is written, the difference named
edit() { /usr/bin/python3 -c "import json, sys; s = json.load(open('summary.json')); $1; json.dump(s, open('summary.json', 'w'))"; }
bad "another desired point" "edit 's[\"rig\"][\"desired_mm\"][2] = 62.0'" \
  "not the same task: the desired points are 1.750 mm apart" "at most 1 mm, --desired-tolerance-mm" "/task/desired_mm=[10, 0.5, 62]"
bad "another feature" "edit 's[\"model\"][\"coarse\"][\"feature\"][\"weights\"][0] = 0.3'" \
  "not the same task: the coarse models differ in /model/coarse/feature"
bad "another mesh" "edit 's[\"model\"][\"coarse\"][\"rest_state_hash\"] = \"fedcba9876543210\"'" \
  "/model/coarse/rest_state_hash: rig \"fedcba9876543210\", sim \"0123456789abcdef\""
bad "no model" "edit 'del s[\"model\"]'" "cannot tell whether the runs are of one task: " "bad/summary.json: /model/coarse/nodes: missing"
bad "no desired point" "edit 'del s[\"rig\"]'" "bad/summary.json: no finite desired point"
# the desired points 1.75 mm apart within a wider tolerance, and another scenario name: compared (the name only reported)
rm -rf "$tmp/wide" "$tmp/wide-out"; cp -r "$tmp/rig" "$tmp/wide"
(cd "$tmp/wide" && edit 's["rig"]["desired_mm"][2] = 62.0; s["scenario"] = "L-F-rig"')
"$bin" compare "$tmp/wide" "$tmp/sim" --out "$tmp/wide-out" -q --no-plot --desired-tolerance-mm 2 \
  && /usr/bin/python3 -c "import json, sys; c = json.load(open(sys.argv[1])); assert not c['same_scenario'] and abs(c['task']['desired_gap_mm'] - 1.75) < 1e-9, c" "$tmp/wide-out/compare.json" \
  || { echo "FAIL: --desired-tolerance-mm 2"; exit 1; }
bad "no drift column" "sed -i '1s/model_drift_mm/drift/' timeseries.csv" "bad/timeseries.csv:1: header lacks column model_drift_mm"
"$bin" compare "$tmp/none" "$tmp/sim" --out "$tmp/bad-out" -q 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 && ! -e "$tmp/bad-out" ]] && grep -qF "RIG_RUN $tmp/none: no such run folder" "$tmp/err.txt" \
  || { echo "FAIL: missing folder: exit $code"; cat "$tmp/err.txt"; exit 1; }
"$bin" compare "$tmp/rig" "$tmp/rig/summary.json" --out "$tmp/bad-out" -q 2> "$tmp/err.txt"; code=$?
[[ $code -eq 2 ]] && grep -qF "SIM_RUN $tmp/rig/summary.json: not a folder" "$tmp/err.txt" \
  || { echo "FAIL: file as SIM_RUN: exit $code"; cat "$tmp/err.txt"; exit 1; }
echo "compare_cli_test: OK"

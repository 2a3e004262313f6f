#!/usr/bin/env bash
# Several feature points and tools through the command (docs/multipoint.md#wiring), on
# reduced models (coarse 2059 nodes, truth 4000), oracle sensing:
#  - the refusals: `rig` (one arm: /task/manipulated; one marker: /task/features), `plan`
#    and `run --plan`, the PID (named /controller/type), each with its message;
#  - F = M = 1 written as one entry each: the same timeseries.csv (sha256) as without the
#    keys, and no multipoint columns or summary entry;
#  - the ensemble (scenarios/multipoint/sweep.json, seeds 1-3, 15 s), each claim over the
#    seeds (a closed loop can turn on a rounding change, docs/findings.md):
#      consistent targets (reachable by construction), F = 2 > M = 1: both points within
#        the band for every seed (least squares meets reachable targets exactly);
#      inconsistent targets, F = 2 > M = 1: converged by the weighted-residual rule with
#        both points outside the band (the residual shared), and point 2 ten times
#        heavier ends nearer its target than with equal weights, seed by seed (M13: the
#        weights share the residual);
#      F = 1 < M = 2: converged, and both tools moved (the minimum-norm command uses both);
#      F = M = 2: the worst point's rule and its columns only (its outcome is open:
#        docs/multipoint.md#wiring);
#    the per-point columns and summary entries present and consistent with each other.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q)
mp="$src/scenarios/multipoint"
fail=0
expect() {  # expect WHAT CODE TEXT FILE: the command's exit code and message
  local what="$1" code="$2" want="$3" text="$4" file="$5"
  [[ $code -eq $want ]] && grep -qF -- "$text" "$file" \
    || { echo "FAIL: $what: exit $code (expected $want and '$text')"; cat "$file"; fail=1; }
}

# ---- refusals ----
"$bin" rig "$mp/one-feature-two-tools.json" --out "$tmp/rig" "${small[@]}" 2>"$tmp/rig.err"
expect "rig, two tools" $? 2 "/task/manipulated: the rig drives one arm; expected one tool, got 2" "$tmp/rig.err"
"$bin" rig "$mp/two-features-inconsistent.json" --out "$tmp/rig2" "${small[@]}" 2>"$tmp/rig2.err"
expect "rig, two features" $? 2 "/task/features: the rig's camera tracks one marker; expected one feature point, got 2" "$tmp/rig2.err"
"$bin" plan "$mp/two-features-two-tools.json" --out "$tmp/plan.json" "${small[@]}" 2>"$tmp/plan.err"
expect "plan" $? 2 "/task/features, /task/manipulated: the plan moves one tool toward one feature point" "$tmp/plan.err"
"$bin" run "$mp/two-features-two-tools.json" --out "$tmp/runplan" --plan "${small[@]}" 2>"$tmp/runplan.err"
expect "run --plan" $? 2 "--plan: /task/features, /task/manipulated: the plan moves one tool" "$tmp/runplan.err"
[[ ! -e "$tmp/runplan" ]] || { echo "FAIL: run --plan refused must write nothing"; fail=1; }
"$bin" run "$mp/one-feature-two-tools.json" --out "$tmp/pid" --set /controller/type=pid "${small[@]}" 2>"$tmp/pid.err"
expect "run, pid" $? 2 "/controller/type: \"pid\" drives one tool from one feature point" "$tmp/pid.err"

# ---- F = M = 1 as one entry each: today's run ----
one=(--set /loop/duration_s=3 "${small[@]}")
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/plain" "${one[@]}" || fail=1
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/entries" "${one[@]}" \
  --set '/task/features=[{}]' --set '/task/manipulated=[{}]' || fail=1
[[ "$(sha256sum < "$tmp/plain/timeseries.csv")" == "$(sha256sum < "$tmp/entries/timeseries.csv")" ]] \
  || { echo "FAIL: one entry each must give today's timeseries.csv"; fail=1; }
/usr/bin/python3 - "$tmp/plain" "$tmp/entries" <<'PY' || fail=1
import json, sys
a, b = (json.load(open(d + "/summary.json")) for d in sys.argv[1:])
for s in (a, b):
    assert "multipoint" not in s and "multipoint" not in s["model"], "one point, one tool: no multipoint entry"
for k in ("status", "final_error_mm", "final_true_error_mm", "time_to_1mm_s", "max_force_n", "frames"):
    assert a[k] == b[k], (k, a[k], b[k])
assert "err_norm_mm_2" not in open(sys.argv[1] + "/timeseries.csv").readline()
PY

# ---- each tool's own limits: tool 2 at 5 mm/s, the stacked command scaled for both (M12) ----
"$bin" run "$mp/one-feature-two-tools.json" --out "$tmp/slow" --set /loop/duration_s=3 "${small[@]}" \
  --set '/task/manipulated=[{"xy_mm": [55, 0]}, {"xy_mm": [40, 30], "v_max_mm_per_s": 5}]' || fail=1
/usr/bin/python3 - "$tmp/slow/timeseries.csv" "$src/tools" <<'PY' || fail=1
import sys
sys.path.insert(0, sys.argv[2])
import softservo_csv
d, _ = softservo_csv.read_timeseries(sys.argv[1], ("t_s", "vel_x_mps_2", "tool_dx_mm_2", "command_scale"))
# (the v_max of tool 1 is the law's 50 mm/s, tool 2's the lower of the law's and its own 5)
dt = d["t_s"][1] - d["t_s"][0]
step2 = [sum(d[f"tool_d{a}_mm_2"][i] ** 2 for a in "xyz") ** 0.5 for i in range(len(d["t_s"]))]
v2 = [sum(d[f"vel_{a}_mps_2"][i] ** 2 for a in "xyz") ** 0.5 for i in range(len(d["t_s"]))]
v1 = [sum(d[f"vel_{a}_mps"][i] ** 2 for a in "xyz") ** 0.5 for i in range(len(d["t_s"]))]
assert max(v2) <= 0.005 * (1 + 1e-6), ("tool 2's command above its 5 mm/s", max(v2))  # (the CSV's 9 digits)
assert max(step2) <= 5 * dt * (1 + 1e-6), ("tool 2 moved faster than 5 mm/s", max(step2) / dt)
assert min(d["command_scale"]) < 1, "the command must have been scaled (M12)"
assert max(v1) > 0, "tool 1 moves"
print("multipoint_test: tool 2 at most %.2f mm/s, tool 1 up to %.2f mm/s, smallest scale %.3f"
      % (1e3 * max(v2), 1e3 * max(v1), min(d["command_scale"])))
PY

# ---- the ensemble ----
"$bin" sweep "$mp/sweep.json" --out "$tmp/ens" --jobs 2 --set /coarse/nodes=2059 --set /truth/nodes=4000 \
  --set /loop/duration_s=15 --cache "$tmp/cache" > "$tmp/ens.log" 2>&1 || { cat "$tmp/ens.log"; echo "FAIL: the sweep"; exit 1; }
/usr/bin/python3 - "$tmp/ens" "$src/tools" <<'PY' || fail=1
import csv, json, sys
d = sys.argv[1]
sys.path.insert(0, sys.argv[2])
import softservo_csv
cells = {}
for r in csv.DictReader(open(d + "/runs.csv")):
    run = "%s/runs/%s" % (d, r["run_id"])
    s = json.load(open(run + "/summary.json"))
    data, _ = softservo_csv.read_timeseries(run + "/timeseries.csv", ("t_s", "err_norm_mm", "distance_mm"))
    s["series"] = data
    cells.setdefault(r["case"], {})[r["replicate"]] = s
band = 1.0
def points(s):
    return [p["final_error_mm"] for p in s["multipoint"]["points"]]
def show(case):
    return "%s: %s" % (case, [(k, s["status"], [round(e, 2) for e in points(s)]) for k, s in sorted(cells[case].items())])
assert set(cells) == {"2F1M-consistent", "2F1M-inconsistent", "2F1M-inconsistent-w2x10", "1F2M", "2F2M"}, sorted(cells)
for case, runs in cells.items():
    assert len(runs) == 3, (case, len(runs))
    print("multipoint_test: " + show(case))
    for s in runs.values():
        m = s["multipoint"]
        n_points, n_tools = int(case[0]), int(case[2])
        assert len(m["points"]) == n_points and len(m["tools"]) == n_tools, (case, m)
        assert m["stop_rule"] == ("weighted residual" if n_points > n_tools else "worst point"), (case, m["stop_rule"])
        # the per-point columns: point p's err_norm_mm_p, the numbered reader finds them all
        assert len(softservo_csv.numbered(s["series"], "err_norm_mm")) == n_points, case
for s in cells["2F1M-consistent"].values():
    assert s["status"] == "converged" and max(points(s)) < band, show("2F1M-consistent")
# F = M = 2: not claimed yet. Measured (reduced, seeds 1-3, 15 s): stalled with both points
# 57-97 mm away (docs/multipoint.md#wiring: open); only the structure above is held.
for s in cells["1F2M"].values():
    assert s["status"] == "converged" and points(s)[0] < band, show("1F2M")
for s in cells["2F1M-inconsistent"].values():
    assert s["status"] == "converged" and min(points(s)) > band, show("2F1M-inconsistent")
for k in ("s1", "s2", "s3"):
    equal, heavy = points(cells["2F1M-inconsistent"][k]), points(cells["2F1M-inconsistent-w2x10"][k])
    assert heavy[1] < equal[1] and heavy[0] > equal[0], ("the heavier point 2 must end nearer", k, equal, heavy)
PY
# F = 1 < M = 2: tool 2 moved (its displacement columns), in every seed
for k in s1 s2 s3; do
  id=$(awk -F, -v k="$k" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i } NR > 1 && $c["case"] == "1F2M" && $c["replicate"] == k { print $c["run_id"] }' "$tmp/ens/runs.csv")
  /usr/bin/python3 - "$tmp/ens/runs/$id/timeseries.csv" "$src/tools" <<'PY' || fail=1
import sys
sys.path.insert(0, sys.argv[2])
import softservo_csv
data, _ = softservo_csv.read_timeseries(sys.argv[1], ("tool_dx_mm_2", "tool_dy_mm_2", "tool_dz_mm_2", "force_n_2"))
path = sum((dx * dx + dy * dy + dz * dz) ** 0.5 for dx, dy, dz in zip(data["tool_dx_mm_2"], data["tool_dy_mm_2"], data["tool_dz_mm_2"]))
assert path > 1.0, ("tool 2 must move under the minimum-norm command", path)
PY
done
[[ $fail -eq 0 ]] && echo "multipoint_test: PASS"
exit $fail

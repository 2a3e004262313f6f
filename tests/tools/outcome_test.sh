#!/usr/bin/env bash
# Closed-loop outcomes (oracle sensing) on reduced models (coarse 2059 nodes, truth 4000),
# asserted as outcomes, not floats: PA (gamma^inf) converges within 1 mm on S-N, L-N and
# L-F, under 15 N. S-F does not converge (docs/findings.md#f8: the tool rests on the table
# and the saturated command is all the unreachable downward part); asserted: it stays
# under 10 N (30-40 N when the tool could go through the table) and makes progress.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q)
for case in S-N L-N L-F S-F; do
  "$bin" run "$src/scenarios/paper/$case-pa.json" --out "$tmp/$case" "${small[@]}" || { echo "FAIL: $case run failed"; exit 1; }
  /usr/bin/python3 - "$tmp/$case/summary.json" "$case" <<'PY' || exit 1
import json, sys
s = json.load(open(sys.argv[1]))
case = sys.argv[2]
if case == "S-F":
    print("outcome_test: S-F PA %s, final |e| = %.2f mm (from 14.1), max |F| = %.2f N" % (s["status"], s["final_error_mm"], s["max_force_n"]))
    assert s["status"] in ("timeout", "converged"), s["status"] + ": " + s["reason"]
    assert s["final_error_mm"] < 5.0, s["final_error_mm"]
    assert s["max_force_n"] < 10, s["max_force_n"]
    sys.exit(0)
assert s["status"] == "converged", case + ": " + s["status"] + ": " + s["reason"]
assert s["final_error_mm"] <= 1.0, (case, s["final_error_mm"])
assert s["time_to_1mm_s"] is not None and s["time_to_1mm_s"] < 29, (case, s["time_to_1mm_s"])
assert s["max_force_n"] < 15, (case, s["max_force_n"])
print("outcome_test: %s PA converged, final |e| = %.2f mm, max |F| = %.2f N, time to 1 mm %.1f s"
      % (case, s["final_error_mm"], s["max_force_n"], s["time_to_1mm_s"]))
PY
done

# the PID baseline with the gains chosen on S-N (results/pid-gains: gp 3, gi 0.3)
# converges on S-N (the same gains on S-F and L-F: docs/findings.md#table1)
"$bin" run "$src/scenarios/paper/S-N-pid.json" --out "$tmp/S-N-pid" "${small[@]}" || { echo "FAIL: S-N-pid run failed"; exit 1; }
/usr/bin/python3 - "$tmp/S-N-pid/summary.json" <<'PY' || exit 1
import json, sys
s = json.load(open(sys.argv[1]))
assert s["status"] == "converged", "S-N PID: " + s["status"] + ": " + s["reason"]
assert s["final_error_mm"] <= 1.0, s["final_error_mm"]
print("outcome_test: S-N PID converged, final |e| = %.2f mm, max |F| = %.2f N, time to 1 mm %.1f s"
      % (s["final_error_mm"], s["max_force_n"], s["time_to_1mm_s"]))
PY

# the static law (6), applied once per equilibrium: in the table frame two moves in 30 s
# bring S-N from 18.7 mm to ~4 mm (the first overshoots: the coarse gamma^inf is not the
# truth's). In the camera-down frame its first move overshoots to ~80 mm: law (6) is a
# one-shot inversion of the model and as good as the model's gamma^inf.
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/static" --set /controller/type=static \
  --set /task/error_frame=table "${small[@]}" \
  || { echo "FAIL: static run failed"; exit 1; }
/usr/bin/python3 - "$tmp/static/summary.json" "$tmp/static/timeseries.csv" <<'PY' || exit 1
import csv, json, sys
s = json.load(open(sys.argv[1]))
rows = list(csv.DictReader(open(sys.argv[2])))
moving = [float(r["vel_x_mps"])**2 + float(r["vel_y_mps"])**2 + float(r["vel_z_mps"])**2 > 0 for r in rows]
moves = sum(1 for i in range(1, len(moving)) if moving[i] and not moving[i - 1]) + (1 if moving[0] else 0)
e0 = float(rows[0]["err_norm_mm"])
assert moves >= 2, ("static law applied only", moves, "times")
assert s["final_error_mm"] < 0.5 * e0, (s["final_error_mm"], e0)
print("outcome_test: static law applied %d times, |e| %.1f -> %.2f mm" % (moves, e0, s["final_error_mm"]))
PY

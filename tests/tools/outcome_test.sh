#!/usr/bin/env bash
# Closed-loop outcomes (oracle sensing) on reduced models (coarse 2059 nodes, truth 4000),
# held to the values measured on this code with a stated margin, so that a case that
# regresses fails even while it still "converges":
#   final |e|: at most 1.5 x the measured value (and the band, for a converged case);
#   time to 1 mm: at most 1.3 x measured + 2 s;
#   max |F|: within 0.75-1.25 x measured.
# Where the margins come from: the full Table I (results/paper/table1, 3 seeds x 3
# manipulated points per cell) spreads by about these amounts from run to run (S-N PA
# final 0.95 +- 0.35 mm, time to 1 mm 8.4 +- 2.1 s; L-F PA max |F| 6.3 +- 0.6 N), so a
# change of the solver or of the truth's integrator that moves a case by less than its
# seed-to-seed spread passes, and one that moves it by more fails. The measured values
# (these sizes, seed 1, gamma^inf on the projected operator P(S) spread over frames at 20
# CG iterations a frame): see kMeasured below; re-measure after a change that moves
# result bits on purpose.
# S-F does not converge (docs/findings.md#f8): the tool rests on the floor and the
# saturated command is all the unreachable downward part; asserted: it rests on the
# floor in most frames, its final error and force stay near the measured plateau.
# L-F at these sizes does not converge either (docs/findings.md#f4): PA chatters about the
# band with its command saturated (|e| 0.4-3.5 mm over the last 15 s, mean 2.0 mm); at the
# default sizes it converges. Asserted: it reaches the band at least once after 5 s and
# its mean |e| over the last 15 s stays near the measured 2.0 mm.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q)
cat > "$tmp/check.py" <<'PY'
import csv, json, sys
# measured: final |e| [mm], time to 1 mm [s] (None: never), max |F| [N]
kMeasured = {
    "S-N": (0.48, 10.0, 4.10),
    "L-N": (0.59, 10.5, 4.78),
    "L-F": (2.01, None, 6.74),
    "S-F": (2.03, None, 3.32),
    "S-N-pid": (0.45, 7.8, 4.00),
}
kChatter = {"L-F": 2.00}  # mean |e| [mm] over the last 15 s of a case that cycles about the band
d, case = sys.argv[1], sys.argv[2]
s = json.load(open(d + "/summary.json"))
final, t1, force = kMeasured[case]
e, t, f = s["final_error_mm"], s["time_to_1mm_s"], s["max_force_n"]
def bound(ok, what):
    assert ok, "%s: %s (measured final %.2f mm, t1 %s s, max F %.2f N; got %s %.2f mm, %s s, %.2f N: %s)" % (
        case, what, final, t1, force, s["status"], e, t, f, s["reason"])
if t1 is not None:
    bound(s["status"] == "converged", "status converged")
    bound(t is not None and t <= 1.3 * t1 + 2.0, "time to 1 mm <= 1.3 x measured + 2 s")
elif case in kChatter:
    rows = list(csv.DictReader(open(d + "/timeseries.csv")))
    late = [float(r["err_norm_mm"]) for r in rows if float(r["t_s"]) >= 15]
    bound(s["status"] in ("timeout", "stalled"), "status timeout or stalled (the documented chatter)")
    bound(min(float(r["err_norm_mm"]) for r in rows if float(r["t_s"]) >= 5) <= 1.0, "reaches the band after 5 s")
    bound(sum(late) / len(late) <= 1.5 * kChatter[case], "mean |e| over the last 15 s <= 1.5 x measured")
else:
    rows = list(csv.DictReader(open(d + "/timeseries.csv")))
    floor = sum(int(r["tool_at_floor"]) for r in rows) / len(rows)
    bound(s["status"] in ("timeout", "stalled"), "status timeout or stalled (the documented floor plateau)")
    bound(floor >= 0.5, "tool on the floor in >= 50 %% of the frames (%.0f %%)" % (100 * floor))
bound(e <= 1.5 * final, "final |e| <= 1.5 x measured")
bound(0.75 * force <= f <= 1.25 * force, "max |F| within 0.75-1.25 x measured")
print("outcome_test: %s %s, final |e| = %.2f mm (<= %.2f), max |F| = %.2f N (%.2f-%.2f), time to 1 mm %s"
      % (case, s["status"], e, 1.5 * final, f, 0.75 * force, 1.25 * force,
         "never" if t is None else "%.1f s (<= %.1f)" % (t, 1.3 * t1 + 2.0)))
PY
for case in S-N L-N L-F S-F; do
  "$bin" run "$src/scenarios/paper/$case-pa.json" --out "$tmp/$case" "${small[@]}" || { echo "FAIL: $case run failed"; exit 1; }
  /usr/bin/python3 "$tmp/check.py" "$tmp/$case" "$case" || exit 1
done

# the PID baseline with the gains chosen on S-N (results/pid-gains: gp 3, gi 0.3)
# converges on S-N (the same gains on S-F and L-F: docs/findings.md#table1)
"$bin" run "$src/scenarios/paper/S-N-pid.json" --out "$tmp/S-N-pid" "${small[@]}" || { echo "FAIL: S-N-pid run failed"; exit 1; }
/usr/bin/python3 "$tmp/check.py" "$tmp/S-N-pid" S-N-pid || exit 1

# the static law (6), applied once per equilibrium: in the table frame three moves in 30 s
# bring S-N from 18.7 mm to 0.38 mm (measured; the first overshoots: the coarse gamma^inf
# is not the truth's). Bound: at most 2 mm (5 x measured: a one-shot inversion of the
# model's gamma^inf, as sensitive to a change of its solver as the law is to the model). In the camera-down frame its first move overshoots to ~80 mm: law (6) is a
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
assert s["final_error_mm"] <= 2.0, ("final |e| <= 2 mm (measured 0.38)", s["final_error_mm"], e0)
print("outcome_test: static law applied %d times, |e| %.1f -> %.2f mm" % (moves, e0, s["final_error_mm"]))
PY

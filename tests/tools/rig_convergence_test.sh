#!/usr/bin/env bash
# `softservo rig --arm kinematic --camera virtual` the whole 30 s on L-F (coarse 2059,
# truth 4000 nodes), beside `softservo run --set /sensing=camera` on the same scenario
# and seed, the rig given the run's desired point (--desired-mm): the rig converges
# (inside the 1 mm band, no safety stop), so does the run,
# and the two runs are the same computation until the loop's sensitivity parts them: the
# first 8 frames' records agree to 1e-6 mm (the error, the command, the tool's motion,
# the model's drift, gamma_f). After that the two are two samples of the same loop: its
# gamma^inf re-solve and gamma_f^+ (smallest singular value near the rank tolerance)
# turn a 1e-12 relative difference of the tool's motion into a different history within
# a second (docs/commands.md#rig).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
scn="$src/scenarios/paper/L-F-pa.json"
conv=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q --set /loop/duration_s=30)
fail=0
"$bin" run "$scn" --out "$tmp/run" "${conv[@]}" --set /sensing=camera || fail=1
desired=$(/usr/bin/python3 -c 'import json, sys; print(*json.load(open(sys.argv[1]))["desired_mm"])' "$tmp/run/summary.json")
"$bin" rig "$scn" --out "$tmp/rig" "${conv[@]}" --desired-mm $desired || fail=1
/usr/bin/python3 - "$tmp/rig" "$tmp/run" <<'PY' || { echo "FAIL: rig vs run over 30 s"; fail=1; }
import csv, json, sys
rig, run = (json.load(open(d + "/summary.json")) for d in sys.argv[1:3])
ts = [list(csv.DictReader(open(d + "/timeseries.csv"))) for d in sys.argv[1:3]]
for name, s, t in (("rig", rig, ts[0]), ("run", run, ts[1])):
    e = [float(r["err_norm_mm"]) for r in t]
    print("rig_convergence_test: %s %-9s final |e| %.3f mm, time to 1 mm %s s, max |F| %.2f N, %d frames, "
          "max |e| after 10 s %.2f mm" % (name, s["status"], s["final_error_mm"], s["time_to_1mm_s"],
                                          s["max_force_n"], s["frames"], max(e[300:] or [0])))
cols = [c for c in ts[0][0] if c not in ("t_s", "sensing_note", "feature_source")]
part = next((i for i, (a, b) in enumerate(zip(*ts))
             if any(abs(float(a[c]) - float(b[c])) > 1e-6 for c in cols)), None)
print("rig_convergence_test: the records part at frame %s" % part)
assert part is None or part >= 8, "rig and run differ at frame %d: %s" % (
    part, [(c, ts[0][part][c], ts[1][part][c]) for c in cols if abs(float(ts[0][part][c]) - float(ts[1][part][c])) > 1e-6])
assert rig["rig"]["safety_stop"] == "", rig["rig"]["safety_reason"]
assert rig["status"] == "converged" and rig["final_error_mm"] < 1.0, (rig["status"], rig["final_error_mm"], rig["reason"])
assert run["status"] == "converged" and run["final_error_mm"] < 1.0, (run["status"], run["final_error_mm"], run["reason"])
PY
exit $fail

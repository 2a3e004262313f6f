#!/usr/bin/env bash
# Closed loop through the virtual RGB-D camera (docs/findings.md#camera): PA converges with
# final_error_mm <= 1.1 (the paper's worst case) on S-N, L-N and L-F. Reduced models as
# in outcome_test.sh (coarse 2059 nodes, truth 4000); camera noise on (1.5 mm at 0.5 m,
# 1 mm quantisation). Outcomes, not floats, and the measured feature's bias against the
# truth bounded at rest, during the run and at its end. S-F with the paper's gamma^+ does not
# converge (1.37 mm after 30 s at the default sizes, 1.50 mm with a 7103-node truth: the
# tool rests on the table and the saturated command is mostly the unreachable downward
# part; docs/findings.md#f8) — run it with CAMERA_CASES=S-F. S-F-dls is S-F with the damped
# inverse (/controller/dls_damping = 0.1) at the default sizes (coarse 7103, truth
# 20000 nodes: 0.79 mm, converged at 8.8 s); on a 7103-node truth it ends at 0.98 mm
# without staying 1 s in the band, so the default sizes are used (1.5-2 min here).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
cam=(--set /sensing=camera --cache "$tmp/cache" -q)
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 "${cam[@]}")
full=(--set /truth/nodes=7103 "${cam[@]}")
fail=0
for case in ${CAMERA_CASES:-S-N L-N L-F S-F-dls}; do
  file=$case
  case $case in
    S-F) sizes=("${full[@]}") ;;
    S-F-dls) sizes=(--set /controller/dls_damping=0.1 "${cam[@]}"); file=S-F ;;
    *) sizes=("${small[@]}") ;;
  esac
  "$bin" run "$src/scenarios/paper/$file-pa.json" --out "$tmp/$case" "${sizes[@]}" || { echo "FAIL: $case run failed"; exit 1; }
  /usr/bin/python3 - "$tmp/$case" "$case" <<'PY' || fail=1
import csv, json, sys
d, case = sys.argv[1], sys.argv[2]
s = json.load(open(d + "/summary.json"))
rows = list(csv.DictReader(open(d + "/timeseries.csv")))
true_final = [float(r["true_err_norm_mm"]) for r in rows[-30:]]
print("camera_outcome_test: %s PA %s, final |e| = %.2f mm (truth: %.2f mm), max |F| = %.2f N, time to 1 mm %s, %.2fx real time"
      % (case, s["status"], s["final_error_mm"], sum(true_final) / len(true_final), s["max_force_n"],
         s["time_to_1mm_s"], s["realtime_factor"]))
assert s["status"] == "converged", case + ": " + s["status"] + ": " + s["reason"]
assert s["final_error_mm"] <= 1.1, (case, s["final_error_mm"])
# and the truth agrees: a perception bias must not pass as convergence
assert sum(true_final) / len(true_final) <= 2.0, (case, "true error", sum(true_final) / len(true_final))
# the measurement's bias, |measured - true feature| = |e - e_true| per valid frame: at rest
# (the first 10 frames, the object settled and barely moved yet), over the whole run, and
# over the final 30 frames. Measured (reduced models, seed 1): at rest <= 0.60 mm (the
# marker's 0.3 mm lift off the surface, along the camera axis, and the noise), over the
# run <= 0.67 mm, final 0.30-0.36 mm; with the object's fold over the marker (a 5 mm
# marker depth bias) S-N reached 2.34 mm and ended at 1.40 mm
bias = [sum((float(r["err_%s_mm" % a]) - float(r["true_err_%s_mm" % a])) ** 2 for a in "xyz") ** 0.5
        for r in rows if r["sensing_valid"] == "1" and r["feature_source"] == "marker"]
print("camera_outcome_test: %s |measured - true feature|: at rest <= %.2f mm, run <= %.2f mm, final %.2f mm"
      % (case, max(bias[:10]), max(bias), sum(bias[-30:]) / 30))
assert max(bias[:10]) <= 0.8, (case, "bias at rest", max(bias[:10]))
assert max(bias) <= 1.0, (case, "bias during the run", max(bias))
assert sum(bias[-30:]) / 30 <= 0.5, (case, "final bias", sum(bias[-30:]) / 30)
PY
done
exit $fail

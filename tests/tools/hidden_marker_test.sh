#!/usr/bin/env bash
# The feature while the marker is hidden (LoopConfig::FeatureModel,
# docs/findings.md#hidden-marker), through the virtual camera on reduced models (coarse
# 2059, truth 4000 nodes, seed 1):
#   1. a scripted occlusion: L-F m1, the marker blanked in the virtual camera from 1.0 to
#      2.0 s (`occlude_marker`, the approach, the tool moving at up to 50 mm/s), 3 s;
#   2. L-N m3, where the stick itself covers ~80 % of the marker from frame 30
#      (docs/findings.md#f11), 4 s.
# Bounds (not outcomes: the loop near its limit can be chaotic): while hidden, the
# carried feature against the truth's, |(e - e_true)| <= HIDDEN_BOUND_MM; at each
# hand-back to the marker the change of the feature's error against the truth from the
# last carried frame, |d(e - e_true)| <= JUMP_BOUND_MM, the marker's noise floor; the
# carried frames trusted (valid, commanding).
# Not in CTest: these bounds are the targets and are not met today (docs/findings.md#hidden-marker:
# the carried feature is 4-8 mm from the truth's, most carried frames untrusted).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --set /sensing=camera --cache "$tmp/cache" -q)
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/occluded" "${small[@]}" --set /loop/duration_s=3 \
  --set '/camera/faults=[{"kind":"occlude_marker","from_s":1.0,"to_s":2.0}]' || { echo "FAIL: occluded run"; exit 1; }
"$bin" run "$src/scenarios/paper/L-N-pa.json" --out "$tmp/ln3" "${small[@]}" --set /loop/duration_s=4 \
  --set '/task/manipulated_xy_mm=[35.98,-15]' || { echo "FAIL: L-N m3 run"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY'
import csv, json, sys
HIDDEN_BOUND_MM = 1.5
JUMP_BOUND_MM = 0.25
fail = False
def vec(r, prefix):
    return [float(r[prefix + a + "_mm"]) for a in "xyz"]
def measurement_error(r):  # measured (or carried) feature - true feature [mm]
    return [a - b for a, b in zip(vec(r, "err_"), vec(r, "true_err_"))]
def norm(v):
    return sum(x * x for x in v) ** 0.5
for name, window in (("occluded", (1.0, 2.0)), ("ln3", None)):
    d = sys.argv[1] + "/" + name
    s = json.load(open(d + "/summary.json"))
    rows = list(csv.DictReader(open(d + "/timeseries.csv")))
    model = [r for r in rows if r["feature_source"] == "model"]
    trusted = [r for r in model if r["sensing_valid"] == "1"]
    hidden = [norm(measurement_error(r)) for r in trusted]
    # hand-backs: a marker frame right after a model frame
    jumps = [norm([a - b for a, b in zip(measurement_error(rows[i]), measurement_error(rows[i - 1]))])
             for i in range(1, len(rows)) if rows[i]["feature_source"] == "marker"
             and rows[i - 1]["feature_source"] == "model" and rows[i - 1]["sensing_valid"] == "1"]
    # the same change between consecutive marker frames: the marker's own noise floor
    steady = sorted(norm([a - b for a, b in zip(measurement_error(rows[i]), measurement_error(rows[i - 1]))])
                    for i in range(1, len(rows)) if rows[i]["feature_source"] == rows[i - 1]["feature_source"] == "marker"
                    and rows[i]["sensing_valid"] == rows[i - 1]["sensing_valid"] == "1")
    print("hidden_marker_test: %-8s %s at %.2f mm (true %.2f), %d frames, %d on the model (%d trusted): "
          "|carried - true| <= %.2f mm (mean %.2f); hand-back steps %s mm (marker-to-marker: median %.3f, "
          "95 %% %.3f mm)" % (name, s["status"], s["final_error_mm"], s["final_true_error_mm"], len(rows), len(model),
                              len(trusted), max(hidden or [0]), sum(hidden) / max(1, len(hidden)),
                              ["%.3f" % j for j in jumps], steady[len(steady) // 2], steady[int(0.95 * len(steady))]))
    checks = [(len(trusted) >= 10, "at least 10 frames carried on the model"),
              (len(trusted) >= 0.9 * len(model), "the carried frames trusted"),
              (max(hidden or [0]) <= HIDDEN_BOUND_MM, "carried feature within %.2f mm of the truth's" % HIDDEN_BOUND_MM),
              (all(j <= JUMP_BOUND_MM for j in jumps), "hand-back steps within %.2f mm" % JUMP_BOUND_MM),
              (sum(float(r["vel_x_mps"]) != 0 for r in trusted) >= 0.8 * len(trusted), "carried frames command")]
    if window:
        a, b = window
        inside = [r for r in rows if a - 1e-9 <= float(r["t_s"]) < b - 1e-9]
        checks.append((all(r["feature_source"] == "model" for r in inside), "every occluded frame on the model"))
        checks.append((len(jumps) == 1, "one hand-back"))
        checks.append((s["feature_model"]["frames"] == len(inside), "summary.json counts the model frames"))
    for ok, what in checks:
        if not ok:
            print("FAIL: %s: %s" % (name, what))
            fail = True
sys.exit(1 if fail else 0)
PY

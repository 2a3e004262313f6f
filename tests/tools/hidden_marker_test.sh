#!/usr/bin/env bash
# The feature while the marker is hidden (LoopConfig::FeatureModel,
# docs/findings.md#hidden-marker), through the virtual camera on reduced models (coarse
# 2059, truth 4000 nodes), an ensemble over seeds 1-3 (the loop near its limit can be
# chaotic: bounds over every run, not one sample's outcome), default carry (static):
#   1. a scripted occlusion: L-F m1, the marker blanked in the virtual camera from 1.0 to
#      2.0 s (`occlude_marker`, the approach, the tool moving ~1 mm a frame), 3 s: carried
#      until the tool's path passes /loop/feature_model/max_path_mm, then held;
#   2. a short one, 1.0-1.1 s (3 frames, within the path limit), 2 s: carried to the
#      hand-back;
#   3. L-N m3, where the stick itself covers most of the marker (docs/findings.md#f11), 4 s.
# Bounds, each run: on every trusted carried frame |e - e_true| <= HIDDEN_BOUND_MM (the
# marker's error at the last whole-marker frame, <= 0.6 mm, plus the static prediction's
# 95th percentile within the 4 mm path, 1.55 mm: ~2.2 mm); at a hand-back right after a
# trusted carried frame, |d(e - e_true)| within the marker's own 95th-percentile
# frame-to-frame change in the same run (its noise floor); untrusted frames command
# nothing, trusted ones command; on the marker frames the model's gap near its feature
# (feature_residual_mm, the carry's trust measure) stays within
# /loop/feature_model/max_residual_mm, so that the trust rule refuses only a model worse
# than the one the law commands from while the marker is seen. The control: the same occlusion with the dynamic model's
# carry and no path limit (`carry = model`, `max_path_mm = 0`, seed 1, the mechanism
# before) must break HIDDEN_BOUND_MM (it drifted 4-8 mm): the bound catches that drift.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --set /sensing=camera --cache "$tmp/cache" -q)
occlusion=(--set /loop/duration_s=3 --set '/camera/faults=[{"kind":"occlude_marker","from_s":1.0,"to_s":2.0}]')
for seed in 1 2 3; do
  "$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/occluded-s$seed" "${small[@]}" --set /seed=$seed \
    "${occlusion[@]}" || { echo "FAIL: occluded run, seed $seed"; exit 1; }
  "$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/short-s$seed" "${small[@]}" --set /seed=$seed \
    --set /loop/duration_s=2 --set '/camera/faults=[{"kind":"occlude_marker","from_s":1.0,"to_s":1.1}]' \
    || { echo "FAIL: short occlusion run, seed $seed"; exit 1; }
  "$bin" run "$src/scenarios/paper/L-N-pa.json" --out "$tmp/ln3-s$seed" "${small[@]}" --set /seed=$seed \
    --set /loop/duration_s=4 --set '/task/manipulated_xy_mm=[35.98,-15]' || { echo "FAIL: L-N m3 run, seed $seed"; exit 1; }
done
"$bin" run "$src/scenarios/paper/L-F-pa.json" --out "$tmp/control" "${small[@]}" --set /seed=1 "${occlusion[@]}" \
  --set /loop/feature_model/carry=model --set /loop/feature_model/max_path_mm=0 || { echo "FAIL: control run"; exit 1; }
/usr/bin/python3 - "$tmp" <<'PY'
import csv, json, sys
HIDDEN_BOUND_MM = 2.5
fail = False
def vec(r, prefix):
    return [float(r[prefix + a + "_mm"]) for a in "xyz"]
def measurement_error(r):  # measured (or carried) feature - true feature [mm]
    return [a - b for a, b in zip(vec(r, "err_"), vec(r, "true_err_"))]
def norm(v):
    return sum(x * x for x in v) ** 0.5
def check(name, window):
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
    handbacks = sum(rows[i]["feature_source"] == "marker" and rows[i - 1]["feature_source"] == "model"
                    for i in range(1, len(rows)))
    # the same change between consecutive marker frames: the marker's own noise floor
    steady = sorted(norm([a - b for a, b in zip(measurement_error(rows[i]), measurement_error(rows[i - 1]))])
                    for i in range(1, len(rows)) if rows[i]["feature_source"] == rows[i - 1]["feature_source"] == "marker"
                    and rows[i]["sensing_valid"] == rows[i - 1]["sensing_valid"] == "1")
    print("hidden_marker_test: %-12s %s at %.2f mm (true %.2f), %d frames, %d on the model (%d trusted): "
          "|carried - true| <= %.2f mm (mean %.2f); hand-back steps %s mm (marker-to-marker: median %.3f, "
          "95 %% %.3f mm)" % (name, s["status"], s["final_error_mm"], s["final_true_error_mm"], len(rows), len(model),
                              len(trusted), max(hidden or [0]), sum(hidden) / max(1, len(hidden)),
                              ["%.3f" % j for j in jumps], steady[len(steady) // 2], steady[int(0.95 * len(steady))]))
    floor = steady[int(0.95 * len(steady))]  # the marker's own 95th-percentile frame-to-frame change
    cfg = json.load(open(d + "/config.json"))["loop"]["feature_model"]
    gaps = [float(r["feature_residual_mm"]) for r in rows if r["feature_source"] == "marker" and r["sensing_valid"] == "1"]
    gaps = [g for g in gaps if g == g]
    print("hidden_marker_test: %-12s marker frames: the model's gap near its feature <= %.2f mm over %d frames "
          "(max_residual_mm %.1f)" % (name, max(gaps or [0]), len(gaps), cfg["max_residual_mm"]))
    untrusted_still = all(float(r["vel_%s_mps" % a]) == 0 for r in model if r["sensing_valid"] == "0" for a in "xyz")
    checks = [(max(hidden or [0]) <= HIDDEN_BOUND_MM, "carried feature within %.2f mm of the truth's" % HIDDEN_BOUND_MM),
              (all(j <= floor for j in jumps), "hand-back steps within the marker's noise floor, %.3f mm" % floor),
              (all(float(r["vel_x_mps"]) != 0 or float(r["vel_y_mps"]) != 0 for r in trusted), "carried frames command"),
              (untrusted_still, "untrusted frames command nothing"),
              (len(gaps) > 0 and max(gaps) <= cfg["max_residual_mm"],
               "the model's gap on marker frames within max_residual_mm (the law's model trusted)")]
    if window:
        a, b = window
        inside = [r for r in rows if a - 1e-9 <= float(r["t_s"]) < b - 1e-9]
        checks.append((len(trusted) >= min(3, len(inside)), "the first frames carried"))
        checks.append((all(r["feature_source"] == "model" for r in inside), "every occluded frame on the model"))
        checks.append((handbacks == 1, "one hand-back"))
        if len(inside) <= 3:  # within the path limit: carried to the end, handed back from a trusted carry
            checks.append((len(jumps) == 1 and len(trusted) == len(inside), "a trusted carry to the hand-back"))
        checks.append((s["feature_model"]["frames"] == len(inside), "summary.json counts the model frames"))
    return checks, max(hidden or [0])
for seed in (1, 2, 3):
    for name, window in (("occluded-s%d" % seed, (1.0, 2.0)), ("short-s%d" % seed, (1.0, 1.1)),
                         ("ln3-s%d" % seed, None)):
        checks, _ = check(name, window)
        for ok, what in checks:
            if not ok:
                print("FAIL: %s: %s" % (name, what))
                fail = True
_, control = check("control", (1.0, 2.0))
if control <= HIDDEN_BOUND_MM:
    print("FAIL: control: the dynamic model's carry stays within %.2f mm (%.2f): the bound would not catch its drift"
          % (HIDDEN_BOUND_MM, control))
    fail = True
sys.exit(1 if fail else 0)
PY

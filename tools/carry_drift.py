#!/usr/bin/env python3
"""How far a carried feature would drift from the truth's (docs/findings.md#hidden-marker).

usage: tools/carry_drift.py RUN_DIR [RUN_DIR ...]   (runs through the camera, marker visible)

For every valid start frame k0 and the frames k after it, the feature's motion as the
truth made it (true_err_*) against (a) the dynamic coarse model's feature node
(model_feature_*) and (b) the static prediction sum_j gamma^inf_f(j) dx_m(j) (gamma_f_*,
tool_d*): the max over 1 s windows (30 frames) with the tool moving, and the error by the
tool's path since k0 (2 mm bins up to 12 mm), median / 95th percentile / max [mm].
Standard library only; the time series through tools/softservo_csv.py."""
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from softservo_csv import read_timeseries  # noqa: E402

AXES = "xyz"


def load(run):
    need = ["sensing_valid"] + [p + a + "_mm" for p in ("true_err_", "model_feature_", "tool_d") for a in AXES]
    need += ["gamma_f_%d%d" % (i, j) for i in range(3) for j in range(3)]
    d, n = read_timeseries(os.path.join(run, "timeseries.csv"), need, need)
    col = lambda p, k: [d[p + a + "_mm"][k] for a in AXES]
    return [dict(valid=d["sensing_valid"][k] == 1, true=col("true_err_", k), model=col("model_feature_", k),
                 dtool=col("tool_d", k), gamma=[[d["gamma_f_%d%d" % (i, j)][k] for j in range(3)] for i in range(3)])
            for k in range(n)]


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def norm(a):
    return math.sqrt(sum(x * x for x in a))


def quantiles(xs):
    xs = sorted(xs)
    at = lambda p: xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")
    return "median %6.2f  95%% %6.2f  max %6.2f" % (at(0.5), at(0.95), at(1.0))


def main(runs):
    window = {"model": [], "static": []}
    by_path = {}
    for run in runs:
        f = load(run)
        for k0, r0 in enumerate(f):
            if not r0["valid"]:
                continue
            pred, path, worst = [0.0, 0.0, 0.0], 0.0, {"model": 0.0, "static": 0.0}
            for k in range(k0 + 1, len(f)):
                p = f[k - 1]
                pred = [pred[i] + sum(p["gamma"][i][j] * p["dtool"][j] for j in range(3)) for i in range(3)]
                path += norm(p["dtool"])
                moved = sub(f[k]["true"], r0["true"])
                err = {"model": norm(sub(sub(f[k]["model"], r0["model"]), moved)), "static": norm(sub(pred, moved))}
                if path <= 12:
                    by_path.setdefault(int(path / 2), {"model": [], "static": []})
                    for key in err:
                        by_path[int(path / 2)][key].append(err[key])
                if k - k0 <= 30:
                    for key in err:
                        worst[key] = max(worst[key], err[key])
                if k - k0 == 30 and path >= 0.2:
                    for key in err:
                        window[key].append(worst[key])
                if k - k0 >= 30 and path > 12:
                    break
    print("max over 1 s windows (%d with the tool moving):" % len(window["static"]))
    for key in window:
        print("  %-7s %s mm" % (key, quantiles(window[key])))
    print("by the tool's path since the start frame:")
    for b in sorted(by_path):
        print("  %2d-%2d mm  static %s | model %s" % (2 * b, 2 * b + 2, quantiles(by_path[b]["static"]),
                                                    quantiles(by_path[b]["model"])))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])

#!/usr/bin/python3
"""Draw a rig run beside the simulator's prediction of the same task.

    /usr/bin/python3 tools/compare_plot.py RIG_RUN SIM_RUN --out PNG

`softservo compare` runs it (the numbers of compare.md / compare.json are computed there).
Each run folder's timeseries.csv is read with tools/softservo_csv.py. Three panels, the
rig in red and the simulator in blue over the same time axis, the frames' recorded stamps
(stamp_s, each run's from its first frame; frames without a stamp left out), as
`softservo compare` aligns them:
  (a) feature error norm |e| (mm), log scale, the 1 mm band shaded;
  (b) force magnitude |F| (N);
  (c) the coarse model's drift model_drift_mm (mm).
The PNG is written atomically (temporary file in the same folder + rename).
Needs Debian's matplotlib (python3-matplotlib): run it with /usr/bin/python3.
"""

import argparse
import math
import os
import sys

import softservo_csv  # tools/softservo_csv.py: the timeseries.csv reader

COLUMNS = ("stamp_s", "err_norm_mm", "force_n", "model_drift_mm")
BAND_MM = 1.0


def load(folder):
    path = os.path.join(folder, "timeseries.csv")
    data, rows = softservo_csv.read_timeseries(path, COLUMNS, columns=COLUMNS)
    # the stamped frames, their time from the first stamp
    keep = [k for k, s in enumerate(data["stamp_s"]) if math.isfinite(s)]
    t0 = data["stamp_s"][keep[0]] if keep else 0.0
    data = {c: [v[k] for k in keep] for c, v in data.items()}
    data["t_s"] = [s - t0 for s in data["stamp_s"]]
    return data, rows


def finite(values, positive=False):
    return [v if math.isfinite(v) and (v > 0 or not positive) else float("nan") for v in values]


def plot(runs, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_f, ax_d) = plt.subplots(3, 1, figsize=(9, 9.5), sharex=True,
                                           gridspec_kw={"height_ratios": [1.3, 1, 1]})
    t_max = 0.0
    for label, color, data in runs:
        t = data["t_s"]
        if not t:
            continue
        t_max = max(t_max, t[-1])
        ax_e.plot(t, finite(data["err_norm_mm"], positive=True), color=color, lw=1.5, label=label)
        ax_f.plot(t, finite([abs(v) for v in data["force_n"]]), color=color, lw=1.3, label=label)
        ax_d.plot(t, finite(data["model_drift_mm"]), color=color, lw=1.3, label=label)
    ax_e.set_yscale("log")
    ylim = ax_e.get_ylim()
    ax_e.axhspan(ylim[0], BAND_MM, color="magenta", alpha=0.12, lw=0, label=f"{BAND_MM:g} mm band")
    ax_e.set_ylim(ylim)
    ax_e.axhline(BAND_MM, color="magenta", ls="--", lw=1.0)
    ax_e.set_ylabel("|e| (mm)")
    ax_e.set_title("(a) feature error norm (as measured)", loc="left", fontsize=10)
    ax_f.set_ylabel("|F| (N)")
    ax_f.set_title("(b) contact force", loc="left", fontsize=10)
    ax_d.set_ylabel("drift (mm)")
    ax_d.set_xlabel("time (s)")
    ax_d.set_title("(c) coarse model drift (RMS |p̂ − x_s| over the observed nodes)", loc="left", fontsize=10)
    for ax in (ax_e, ax_f, ax_d):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    if t_max > 0:
        ax_d.set_xlim(0.0, t_max)
    fig.suptitle("rig run beside the simulator's prediction", fontsize=12)
    fig.tight_layout()

    try:
        softservo_csv.save_png(fig, out, dpi=110)
    finally:
        plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rig", metavar="RIG_RUN")
    p.add_argument("sim", metavar="SIM_RUN")
    p.add_argument("--out", metavar="PNG", required=True)
    a = p.parse_args(argv)
    try:
        rig, _ = load(a.rig)
        sim, _ = load(a.sim)
    except softservo_csv.TimeseriesError as e:
        print(f"compare_plot: error: {e}", file=sys.stderr)
        return 2
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(f"compare_plot: error: matplotlib not importable by {sys.executable}; run it with /usr/bin/python3",
              file=sys.stderr)
        return 2
    name = lambda d: os.path.basename(os.path.normpath(d)) or d
    plot([(f"rig: {name(a.rig)}", "tab:red", rig), (f"simulator: {name(a.sim)}", "tab:blue", sim)], a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

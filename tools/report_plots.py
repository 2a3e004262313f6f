#!/usr/bin/python3
"""Draw the PNG plots of `softservo report` from a manifest.

    /usr/bin/python3 tools/report_plots.py MANIFEST.json [--quiet]

`softservo report` computes every number itself and writes REPORT_DIR/plots/plots.json,
which says which runs go in which plot; this script only reads the runs' timeseries.csv
and draws. Paths in the manifest are relative to the manifest's folder. Plot kinds:

  by_case  one panel per case (S-N, S-F, L-N, L-F, ...), one line per run coloured by
           its controller group; quantity "error" (err_norm_mm, the 1 mm band shaded and
           its edge dashed, as the paper's Fig. 5c) or "force" (force_n).
  fig7     one curve per Fig. 7 configuration on one axis: the mean over its runs (the
           min-max range shaded when there are several), in the paper's colours.

Every PNG is written at the manifest's dpi (150) to a temporary file and renamed into
place. A run whose timeseries.csv cannot be read is left out with a warning naming the
file and line; the script fails (exit 2) only on a bad manifest or a missing matplotlib.

Standard library + matplotlib only (Debian's python3-matplotlib): run it with
/usr/bin/python3, not another interpreter on PATH.
"""

import argparse
import csv
import json
import math
import os
import sys

import softservo_csv  # tools/softservo_csv.py: the timeseries.csv reader


class PlotError(Exception):
    """A problem with one input file; the message names the file (and line)."""


def warn(msg):
    print(f"report_plots: warning: {msg}", file=sys.stderr)


def read_columns(path, columns):
    """Returns {column: [float]} for the requested columns of a run's timeseries.csv."""
    try:
        return softservo_csv.read_timeseries(path, columns, columns)[0]
    except softservo_csv.TimeseriesError as e:
        raise PlotError(str(e)) from None


def load_series(base, rel_folder, column):
    """(t, y) of one run folder, or None with a warning."""
    path = os.path.join(base, rel_folder, "timeseries.csv")
    try:
        d = read_columns(path, ("t_s", column))
    except PlotError as e:
        warn(f"{e} (run left out of the plot)")
        return None
    if not d["t_s"]:
        warn(f"{path}: no rows (run left out of the plot)")
        return None
    return d["t_s"], d[column]


def log_limits(values, band):
    """y limits for a log axis that show the data and the band edge."""
    pos = [v for v in values if v > 0 and math.isfinite(v)]
    lo = min(pos) if pos else band * 0.1
    hi = max(pos) if pos else band * 10
    lo = min(lo, band * 0.5)
    hi = max(hi, band * 2)
    return lo / 1.6, hi * 1.6


def plain_log_ticks(ax):
    """Log axis with tick labels 0.1, 1, 10 rather than 10^-1, 10^0, 10^1."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def draw_band(ax, band, logy):
    """The paper's Fig. 5c convergence band: |e| in [0, band] shaded, its edges dashed magenta."""
    lo, hi = ax.get_ylim()
    ax.axhspan(lo if logy else 0.0, band, color="magenta", alpha=0.10, lw=0, zorder=0)
    ax.axhline(band, color="magenta", ls="--", lw=1.2, zorder=1)
    if not logy:
        ax.axhline(0.0, color="magenta", ls="--", lw=1.2, zorder=1)
    ax.set_ylim(lo, hi)


def plot_by_case(plt, m, p, base):
    """One panel per case; one shared legend below the panels (the controllers with their
    run counts, the end markers, the band or the paper's force lines)."""
    from matplotlib.lines import Line2D
    from matplotlib.transforms import blended_transform_factory

    column = "err_norm_mm" if p["quantity"] == "error" else "force_n"
    logy = bool(p.get("logy")) and p["quantity"] == "error"
    band = float(m.get("band_mm", 1.0))
    groups = m["groups"]
    order = m.get("group_order", list(groups))
    panels = p["panels"]
    n = len(panels)
    ncols = 1 if n == 1 else 2
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.4 * ncols, 3.7 * nrows + 1.0), squeeze=False)
    t_max = 0.0
    total = {}      # group -> runs drawn, over all panels
    ends = set()    # end markers used: True converged, False otherwise
    refs_used = {}  # group -> True when a paper force line of that group is drawn
    for k, panel in enumerate(panels):
        ax = axes[k // ncols][k % ncols]
        series = panel["series"]
        alpha = 0.9 if len(series) <= 6 else max(0.25, 0.9 * math.sqrt(6.0 / len(series)))
        counts = {}
        values = []
        for s in series:
            data = load_series(base, s["path"], column)
            if data is None:
                continue
            t, y = data
            if p["quantity"] == "force":
                y = [abs(v) for v in y]
            if logy:
                y = [v if v > 0 else float("nan") for v in y]
            g = groups.get(s["group"], groups["other"])
            ax.plot(t, y, color=g["color"], ls=g["style"], lw=1.3, alpha=alpha)
            # where the run ended: a dot if it converged, a cross otherwise
            converged = s.get("status") == "converged"
            ax.plot([t[-1]], [y[-1]], ls="none", marker="o" if converged else "x", ms=5 if converged else 6,
                    mew=1.5, color=g["color"], alpha=min(1.0, alpha + 0.1))
            ends.add(converged)
            counts[s["group"]] = counts.get(s["group"], 0) + 1
            values.extend(v for v in y if math.isfinite(v))
            t_max = max(t_max, t[-1])
        for name, c in counts.items():
            total[name] = total.get(name, 0) + c
        if p["quantity"] == "error":
            if logy:
                ax.set_yscale("log")
                ax.set_ylim(*log_limits(values, band))
                plain_log_ticks(ax)
            else:
                ax.set_ylim(bottom=min(0.0, min(values, default=0.0)))
            draw_band(ax, band, logy)
        else:
            refs = panel.get("refs", [])
            top = max(values + [r["value"] for r in refs], default=1.0)
            ax.set_ylim(0.0, 1.12 * top if top > 0 else 1.0)
            # the paper's max |F| for this case, labelled at the right end of the line
            tr = blended_transform_factory(ax.transAxes, ax.transData)
            for ref in refs:
                g = groups.get(ref["group"], groups["other"])
                ax.axhline(ref["value"], color=g["color"], ls=":", lw=1.3, alpha=0.9)
                ax.text(0.99, ref["value"], ref["label"], transform=tr, ha="right", va="bottom", fontsize=7.5,
                        color=g["color"])
                refs_used[ref["group"]] = True
        run_text = ", ".join(f"{groups.get(g, groups['other'])['short']} {counts[g]}" for g in order if g in counts)
        ax.set_title(panel["title"] + (f"  [{run_text}]" if run_text else ""), loc="left", fontsize=10)
        ax.set_ylabel(p["ylabel"])
        ax.set_xlabel("time (s)")
        ax.grid(True, which="major", alpha=0.3)
        if logy:
            ax.grid(True, which="minor", alpha=0.1)
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    if t_max > 0:
        for row in axes:
            for ax in row:
                ax.set_xlim(0.0, 1.02 * t_max)  # room for the end markers

    handles = []
    for name in order:
        if name in total:
            g = groups[name]
            c = total[name]
            handles.append(Line2D([], [], color=g["color"], ls=g["style"], lw=1.6,
                                  label=f"{g['label']} ({c} run{'s' if c != 1 else ''})"))
    if True in ends:
        handles.append(Line2D([], [], color="black", ls="none", marker="o", ms=5, label="end: converged"))
    if False in ends:
        handles.append(Line2D([], [], color="black", ls="none", marker="x", ms=6, mew=1.5,
                              label="end: stopped otherwise"))
    if p["quantity"] == "error":
        handles.append(Line2D([], [], color="magenta", ls="--", lw=1.2, label=f"{band:g} mm band"))
    for name in order:
        if name in refs_used:
            g = groups[name]
            handles.append(Line2D([], [], color=g["color"], ls=":", lw=1.3, label=f"paper: {g['short']} max ‖F‖"))
    fig.suptitle(p["title"], fontsize=12)
    legend_rows = (len(handles) + 3) // 4
    legend_h = (0.15 + 0.25 * legend_rows) / fig.get_figheight()  # inches -> figure fraction
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, legend_h, 1, 1))
    return fig


def mean_curve(runs):
    """Mean, min, max and count over runs on the time grid of the longest run (linear
    interpolation; each run counts only within its own time range)."""
    ref = max(runs, key=lambda r: len(r[0]))[0]
    same_grid = all(r[0] == ref[: len(r[0])] for r in runs)
    mean, lo, hi, count = [], [], [], []
    for i, t in enumerate(ref):
        vals = []
        for rt, ry in runs:
            if same_grid:
                if i < len(ry):
                    vals.append(ry[i])
            elif rt[0] <= t <= rt[-1]:
                j = max(1, min(len(rt) - 1, next((k for k in range(len(rt)) if rt[k] >= t), len(rt) - 1)))
                t0, t1 = rt[j - 1], rt[j]
                w = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
                vals.append(ry[j - 1] + w * (ry[j] - ry[j - 1]))
        vals = [v for v in vals if math.isfinite(v)]
        count.append(len(vals))
        if not vals:
            mean.append(float("nan"))
            lo.append(float("nan"))
            hi.append(float("nan"))
            continue
        mean.append(sum(vals) / len(vals))
        lo.append(min(vals))
        hi.append(max(vals))
    return ref, mean, lo, hi, count


def plot_fig7(plt, m, p, base):
    from matplotlib.lines import Line2D

    band = float(m.get("band_mm", 1.0))
    logy = bool(p.get("logy"))
    fig, ax = plt.subplots(figsize=(9.0, 5.4))
    values = []
    handles = []
    t_max = 0.0
    for c in p["curves"]:
        runs = [d for d in (load_series(base, path, "err_norm_mm") for path in c["paths"]) if d is not None]
        if not runs:
            note = c.get("note") or "no time series"
            handles.append(Line2D([], [], color=c["color"], lw=2.0, ls=":", label=f"{c['label']}: {note}"))
            continue
        t, mean, lo, hi, count = mean_curve(runs)
        if logy:
            mean = [v if v > 0 else float("nan") for v in mean]
            lo = [v if v > 0 else float("nan") for v in lo]
        # solid while every run contributes; thin once some have stopped (the mean of the rest)
        nan = float("nan")
        full = [v if k == len(runs) else nan for v, k in zip(mean, count)]
        part = [v if k < len(runs) or (i + 1 < len(count) and count[i + 1] < len(runs)) else nan
                for i, (v, k) in enumerate(zip(mean, count))]
        (line,) = ax.plot(t, full, color=c["color"], lw=1.8)
        if any(math.isfinite(v) for v in part) and len(runs) > 1:
            ax.plot(t, part, color=c["color"], lw=0.9, alpha=0.7)
        if len(runs) > 1:
            ax.fill_between(t, lo, hi, color=c["color"], alpha=0.15, lw=0)
        line.set_label(c["label"] + (f", mean of {len(runs)} runs" if len(runs) > 1 else ""))
        handles.append(line)
        values.extend(v for v in mean + hi if math.isfinite(v))
        t_max = max(t_max, t[-1])
    if logy:
        ax.set_yscale("log")
        ax.set_ylim(*log_limits(values, band))
        plain_log_ticks(ax)
    else:
        ax.set_ylim(bottom=0.0)
    draw_band(ax, band, logy)
    handles.append(Line2D([], [], color="magenta", ls="--", lw=1.2, label=f"{band:g} mm band"))
    if t_max > 0:
        ax.set_xlim(0.0, t_max)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(p["ylabel"])
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(p["title"], fontsize=11)
    ax.legend(handles=handles, fontsize=8, loc="best", framealpha=0.85)
    fig.tight_layout()
    return fig


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("manifest", help="plots.json written by `softservo report`")
    ap.add_argument("--quiet", action="store_true", help="print nothing on success")
    a = ap.parse_args(argv)
    try:
        with open(a.manifest, encoding="utf-8") as f:
            m = json.load(f)
        plots = m["plots"]
        m["groups"]["other"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        print(f"report_plots: error: {a.manifest}: not a usable manifest: {e}", file=sys.stderr)
        return 2
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"report_plots: error: matplotlib not importable by {sys.executable}; "
              "run with /usr/bin/python3 after tools/install-deps.sh (python3-matplotlib)", file=sys.stderr)
        return 2
    base = os.path.dirname(os.path.abspath(a.manifest))
    dpi = int(m.get("dpi", 150))
    for p in plots:
        kind = p.get("kind")
        if kind == "by_case":
            fig = plot_by_case(plt, m, p, base)
        elif kind == "fig7":
            fig = plot_fig7(plt, m, p, base)
        else:
            print(f"report_plots: error: {a.manifest}: unknown plot kind {kind!r}", file=sys.stderr)
            return 2
        out = os.path.join(base, p["file"])
        try:
            softservo_csv.save_png(fig, out, dpi)
        finally:
            plt.close(fig)
        if not a.quiet:
            print(f"report_plots: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/python3
"""Plot one or more softservo run folders (and/or print their summaries).

    /usr/bin/python3 tools/plot_run.py RUN_DIR [RUN_DIR ...] --out PNG [--title T] [--logy] [--table]

Each RUN_DIR is what `softservo run ... --out RUN_DIR` wrote: timeseries.csv
(one row per camera frame) and summary.json. The figure has three panels:
  (a) feature error norm |e| (mm) vs time for every run (several feature points: one
      line per point, point 1 solid, the others dashed, dotted), with the 1 mm band
      shaded and dashed magenta lines at 0 and 1 mm (as the paper's Fig. 5c);
  (b) the error components of the first run (x red, y green, z blue);
  (c) force magnitude (N) vs time for every run (several tools: one line per tool).
Runs are labelled by summary.json's "scenario" (else the folder name).
--table prints a markdown table of the runs' summaries to stdout.
The PNG is written atomically (temporary file in the same folder + rename).

Needs Debian's matplotlib (python3-matplotlib): run it with /usr/bin/python3.
"""

import argparse
import json
import math
import os
import sys

import softservo_csv  # tools/softservo_csv.py: the timeseries.csv reader

REQUIRED_COLUMNS = ("t_s", "err_x_mm", "err_y_mm", "err_z_mm", "err_norm_mm", "force_n")
BAND_MM = 1.0


class RunError(Exception):
    """A problem with an input run folder; the message names the file (and line)."""


class Run:
    def __init__(self, folder):
        self.folder = folder
        self.name = os.path.basename(os.path.normpath(folder)) or folder
        self.summary = {}
        self.columns = {}
        self.rows = 0


def read_summary(path):
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise RunError(f"{path}:{e.lineno}: malformed JSON: {e.msg}") from None
    except OSError as e:
        raise RunError(f"{path}: cannot read: {e.strerror}") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}:1: expected a JSON object, got {type(data).__name__}")
    return data


def read_timeseries(path):
    """Returns ({column: [float, ...]}, number of data rows). Every value must parse."""
    try:
        data, rows = softservo_csv.read_timeseries(path, REQUIRED_COLUMNS, show_header=True)
    except softservo_csv.TimeseriesError as e:
        raise RunError(str(e)) from None
    t = data["t_s"]
    for i in range(1, len(t)):
        if not t[i] >= t[i - 1]:
            raise RunError(f"{path}:{i + 2}: t_s goes backwards ({t[i - 1]:g} -> {t[i]:g})")
    return data, rows


def load_run(folder, need_series):
    if not os.path.isdir(folder):
        raise RunError(f"{folder}: no such run folder" if not os.path.exists(folder)
                       else f"{folder}: not a folder")
    run = Run(folder)
    summary_path = os.path.join(folder, "summary.json")
    csv_path = os.path.join(folder, "timeseries.csv")
    if os.path.exists(summary_path):
        run.summary = read_summary(summary_path)
    elif not need_series:
        raise RunError(f"{summary_path}: missing (is {folder} a softservo run folder?)")
    if need_series:
        if not os.path.exists(csv_path):
            raise RunError(f"{csv_path}: missing (is {folder} a softservo run folder?)")
        run.columns, run.rows = read_timeseries(csv_path)
    scenario = run.summary.get("scenario")
    if isinstance(scenario, str) and scenario:
        run.name = scenario
    return run


def disambiguate(runs):
    """Equal labels get the controller, else the folder name, else the folder path."""
    names = [r.name for r in runs]
    if len(set(names)) == len(names):
        return
    for extra in (lambda r: str(r.summary.get("controller", "")),
                  lambda r: os.path.basename(os.path.normpath(r.folder)),
                  lambda r: os.path.normpath(r.folder)):
        labels = [f"{n} [{extra(r)}]" if names.count(n) > 1 else n for n, r in zip(names, runs)]
        if len(set(labels)) == len(labels):
            break
    for r, label in zip(runs, labels):
        r.name = label


def plot(runs, out, title, logy):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_c, ax_f) = plt.subplots(3, 1, figsize=(9, 10.5), sharex=True,
                                           gridspec_kw={"height_ratios": [1.3, 1, 1]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    t_max = 0.0
    for i, r in enumerate(runs):
        if r.rows == 0:
            print(f"plot_run: warning: {r.folder}: timeseries.csv has no rows, not plotted",
                  file=sys.stderr)
            continue
        t = r.columns["t_s"]
        t_max = max(t_max, t[-1])
        c = colors[i % len(colors)]
        # several points or tools: point/tool 1 solid, the others dashed, dotted, ... in the run's colour
        styles = ["-", "--", ":", "-."]
        for n, e in softservo_csv.numbered(r.columns, "err_norm_mm"):
            if logy:  # a zero error cannot be drawn on a log axis
                e = [v if v > 0 else float("nan") for v in e]
            ax_e.plot(t, e, color=c, lw=1.5, ls=styles[(n - 1) % 4], label=r.name if n == 1 else f"{r.name} point {n}")
        for n, f in softservo_csv.numbered(r.columns, "force_n"):
            ax_f.plot(t, [abs(v) for v in f], color=c, lw=1.3, ls=styles[(n - 1) % 4],
                      label=r.name if n == 1 else f"{r.name} tool {n}")

    # (a) error norm, the 1 mm band as in Fig. 5c
    band_lo = 0.0
    if logy:
        ax_e.set_yscale("log")
        ylim = ax_e.get_ylim()
        band_lo = ylim[0]
    ax_e.axhspan(band_lo, BAND_MM, color="magenta", alpha=0.15, lw=0, label=f"{BAND_MM:g} mm band")
    if logy:
        ax_e.set_ylim(ylim)  # the band reaches the bottom of the axis
    if not logy:
        ax_e.axhline(0.0, color="magenta", ls="--", lw=1.2)
    ax_e.axhline(BAND_MM, color="magenta", ls="--", lw=1.2)
    ax_e.set_ylabel("|e| (mm)")
    ax_e.set_title("(a) feature error norm", loc="left", fontsize=10)
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(fontsize=8, loc="best")

    # (b) error components of the first plotted run
    first = next((r for r in runs if r.rows > 0), None)
    if first is not None:
        t = first.columns["t_s"]
        for col, color, lab in (("err_x_mm", "red", "$e_x$"), ("err_y_mm", "green", "$e_y$"),
                                ("err_z_mm", "blue", "$e_z$")):
            ax_c.plot(t, first.columns[col], color=color, lw=1.3, label=lab)
        ax_c.set_title(f"(b) error components: {first.name}", loc="left", fontsize=10)
        ax_c.legend(fontsize=8, loc="best", ncol=3)
    ax_c.axhline(0.0, color="black", lw=0.6)
    ax_c.set_ylabel("e (mm)")
    ax_c.grid(True, alpha=0.3)

    # (c) force
    ax_f.set_ylabel("|F| (N)")
    ax_f.set_xlabel("time (s)")
    ax_f.set_title("(c) contact force", loc="left", fontsize=10)
    ax_f.grid(True, alpha=0.3)
    if any(r.rows > 0 for r in runs):
        ax_f.legend(fontsize=8, loc="best")
    if t_max > 0:
        ax_f.set_xlim(0.0, t_max)

    if title:
        fig.suptitle(title, fontsize=12)
    fig.tight_layout()

    try:
        softservo_csv.save_png(fig, out, dpi=120)
    finally:
        plt.close(fig)


def fmt(v, digits):
    if v is None:
        return "–"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    if math.isnan(v):
        return "nan"
    return f"{v:.{digits}f}"


def table(runs):
    head = ["scenario", "controller", "status", "final ‖e‖ (mm)", "true final ‖e‖ (mm)", "time to 1 mm (s)",
            "max ‖F‖ (N)", "realtime factor"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 5) + "|"]
    for r in runs:
        s = r.summary
        status = str(s.get("status", "?"))
        cells = [r.name, str(s.get("controller", "?")), status,
                 fmt(s.get("final_error_mm"), 3),
                 "–" if s.get("final_true_error_mm") is None else fmt(s["final_true_error_mm"], 3),
                 "never" if "time_to_1mm_s" in s and s["time_to_1mm_s"] is None
                 else fmt(s.get("time_to_1mm_s", "?"), 2),
                 fmt(s.get("max_force_n", "?"), 3), fmt(s.get("realtime_factor", "?"), 2)]
        lines.append("| " + " | ".join(c.replace("|", "\\|") if i < 3 else c
                                       for i, c in enumerate(cells)) + " |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folder(s) written by `softservo run`")
    p.add_argument("--out", metavar="PNG", help="figure to write (PNG)")
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--logy", action="store_true", help="log scale for the error norm panel")
    p.add_argument("--table", action="store_true", help="print a markdown table of the summaries")
    a = p.parse_args(argv)
    if not a.out and not a.table:
        p.error("nothing to do: give --out PNG and/or --table")

    try:
        runs = [load_run(d, need_series=bool(a.out)) for d in a.runs]
    except RunError as e:
        print(f"plot_run: error: {e}", file=sys.stderr)
        return 2
    disambiguate(runs)
    if a.out:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            print(f"plot_run: error: matplotlib not importable by {sys.executable}; "
                  "run with /usr/bin/python3 after tools/install-deps.sh (python3-matplotlib)",
                  file=sys.stderr)
            return 2
        plot(runs, a.out, a.title, a.logy)
    if a.table:
        print(table(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())

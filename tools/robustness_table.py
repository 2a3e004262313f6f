#!/usr/bin/env python3
"""The robustness sweep as one table per law: a row per condition, a column per case.

    tools/robustness_table.py results/paper/robustness [--law default]

Each cell: converged / runs finished (over the manipulated points and seeds), then the mean
final true error (mm) of those runs, as the findings' #robustness table shows it. Reads
each run's run.json (its labels: law, condition, case) and summary.json; a run without a
summary, or killed (an interrupted run, which `sweep --resume` runs again), is counted in the
last column, never as a failure of its cell.
"""
import argparse
import json
import pathlib
import sys

CASES = ["S-N", "S-F", "L-N", "L-F"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", help="a robustness sweep folder (runs/<id>/run.json, summary.json)")
    ap.add_argument("--law", action="append", help="only this law's table (repeatable)")
    args = ap.parse_args()
    root = pathlib.Path(args.sweep)
    runs_dir = root / "runs"
    if not runs_dir.is_dir():
        sys.exit(f"robustness_table: {runs_dir}: no such folder (expected a sweep's runs/)")
    order = {}  # (law, condition) in the sweep's order
    cells = {}  # (law, condition, case) -> [converged, finished, [true errors]]
    pending = {}
    row_of = {}  # run id -> (law, condition)
    for run in sorted(runs_dir.iterdir()):
        try:
            labels = json.loads((run / "run.json").read_text())["labels"]
        except (OSError, KeyError, json.JSONDecodeError) as e:
            sys.exit(f"robustness_table: {run / 'run.json'}: cannot read its labels ({e})")
        law, cond, case = labels.get("law", "?"), labels.get("condition", "?"), labels.get("case", "?")
        order.setdefault((law, cond), len(order))
        row_of[run.name] = (law, cond)
        summary = run / "summary.json"
        if not summary.is_file():
            pending[(law, cond)] = pending.get((law, cond), 0) + 1
            continue
        s = json.loads(summary.read_text())
        if s.get("status") == "killed":  # interrupted: `sweep --resume` runs it again
            pending[(law, cond)] = pending.get((law, cond), 0) + 1
            continue
        c = cells.setdefault((law, cond, case), [0, 0, []])
        c[0] += s.get("status") == "converged"
        c[1] += 1
        if isinstance(s.get("final_true_error_mm"), (int, float)):
            c[2].append(s["final_true_error_mm"])
    # the rows in sweep.json's run order (its ids, mapped by the labels read above)
    sweep_json = root / "sweep.json"
    if sweep_json.is_file():
        ids = [r["run_id"] for r in json.loads(sweep_json.read_text()).get("runs", [])]
        rank = {}
        for i, rid in enumerate(ids):
            if rid in row_of:
                rank.setdefault(row_of[rid], i)
        order = {k: rank.get(k, len(ids) + v) for k, v in order.items()}
    laws = []
    for law, _ in sorted(order, key=order.get):
        if law not in laws and (not args.law or law in args.law):
            laws.append(law)
    for law in laws:
        print(f"\n**Law `{law}`** — converged / finished, mean final true ‖e‖ (mm)\n")
        print("| condition | " + " | ".join(CASES) + " | all | not finished |")
        print("|---|" + "---:|" * (len(CASES) + 2))
        for (l, cond) in sorted((k for k in order if k[0] == law), key=order.get):
            row, k_all, n_all = [], 0, 0
            for case in CASES:
                c = cells.get((law, cond, case))
                if not c:
                    row.append("–")
                    continue
                k_all, n_all = k_all + c[0], n_all + c[1]
                err = f", {sum(c[2]) / len(c[2]):.2f}" if c[2] else ""
                row.append(f"{c[0]}/{c[1]}{err}")
            total = f"{k_all}/{n_all}" if n_all else "–"
            print(f"| {cond} | " + " | ".join(row) + f" | {total} | {pending.get((law, cond), 0)} |")


if __name__ == "__main__":
    main()

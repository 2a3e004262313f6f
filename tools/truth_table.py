#!/usr/bin/env python3
"""The truth-resolution study's table (docs/findings.md#truth-resolution).

Reads the study's sweep folder (scenarios/paper/truth-resolution.json: a `truth` label)
and Table I's (scenarios/paper/table1.json, whose runs are the default truth size,
--default-label), pools each (case, controller, truth) cell over its manipulated points
and seeds, and checks each cell against the reference size's (--reference, PA cells). A cell lies
within the reference's seed spread when its converged count is not distinguishable from
the reference's (Fisher's exact test, two-sided p >= 0.05) and its means of final |e|,
time to 1 mm (runs that reached it) and max |F| each lie inside the range of the
reference's runs (the seed spread, the rule); a stricter reading is printed beside it:
each mean within two standard errors of the difference (Welch: sqrt(s1^2/n1 + s2^2/n2)).
A size agrees when every PA cell does.

    /usr/bin/python3 tools/truth_table.py results/truth-resolution results/paper/table1
"""
import argparse
import csv
import math
import os
import statistics


def load(folder, truth=None):
    rows = [r for r in csv.DictReader(open(os.path.join(folder, "runs.csv")))
            if r["status"] not in ("", "pending")]  # runs not complete (yet)
    for r in rows:
        if truth is not None:
            r["truth"] = truth
    return rows


def num(x):
    try:
        v = float(x)
        return v if math.isfinite(v) else None
    except (TypeError, ValueError):
        return None


def fisher_p(a, n1, b, n2):
    """Two-sided Fisher exact p for a/n1 against b/n2 (sum of the tables no likelier)."""
    k = a + b
    def pr(x):
        return math.comb(n1, x) * math.comb(n2, k - x) / math.comb(n1 + n2, k)
    p0 = pr(a)
    return min(1.0, sum(pr(x) for x in range(max(0, k - n2), min(k, n1) + 1) if pr(x) <= p0 * (1 + 1e-9)))


def welch_ok(x, y):
    """|mean x - mean y| <= 2 standard errors of the difference (True when too few runs)."""
    if len(x) < 2 or len(y) < 2:
        return True
    se = math.sqrt(statistics.variance(x) / len(x) + statistics.variance(y) / len(y))
    return abs(statistics.mean(x) - statistics.mean(y)) <= 2 * se + 1e-12


def in_range(x, ref):
    return not x or not ref or min(ref) - 1e-12 <= statistics.mean(x) <= max(ref) + 1e-12


def size(label):
    return float(label.rstrip("k")) * (1000 if label.endswith("k") else 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study")
    ap.add_argument("table1")
    ap.add_argument("--default-label", default="20k")
    ap.add_argument("--reference", default="40k")
    a = ap.parse_args()
    rows = load(a.study) + [r for r in load(a.table1, a.default_label) if r["controller"] in ("pa", "pid")]
    cells = {}
    for r in rows:
        cells.setdefault((r["case"], r["controller"], r["truth"]), []).append(r)
    cases = ["S-N", "S-F", "L-N", "L-F"]
    truths = sorted({k[2] for k in cells}, key=size)

    def stats(runs):
        e = [num(r["final_error_mm"]) for r in runs if num(r["final_error_mm"]) is not None]
        t = [num(r["time_to_1mm_s"]) for r in runs if num(r["time_to_1mm_s"]) is not None]
        f = [num(r["max_force_n"]) for r in runs if num(r["max_force_n"]) is not None]
        conv = sum(r["status"] == "converged" for r in runs)
        return conv, e, t, f

    print("| case | controller | truth | converged | final \\|e\\| mean ± sd [min, max] (mm) | time to 1 mm (s) | max \\|F\\| (N) |")
    print("|---|---|---|---:|---:|---:|---:|")
    for case in cases:
        for ctrl in ("pa", "pid"):
            for tr in truths:
                runs = cells.get((case, ctrl, tr))
                if not runs:
                    continue
                conv, e, t, f = stats(runs)
                sd = f" ± {statistics.stdev(e):.2f}" if len(e) > 1 else ""
                tt = f"{statistics.mean(t):.1f}" if t else "–"
                print(f"| {case} | {ctrl} | {tr} | {conv}/{len(runs)} | {statistics.mean(e):.2f}{sd} "
                      f"[{min(e):.2f}, {max(e):.2f}] | {tt} | {statistics.mean(f):.1f} |")
    print()
    print(f"Against the reference ({a.reference}, PA cells): converged count (Fisher p); final |e|, time to 1 mm "
          "and max |F| whose mean is outside the reference's range (the rule), then [those beyond two standard "
          "errors of the difference]")
    print()
    print("| truth | " + " | ".join(cases) + " | agrees (range) | agrees (2 SE) |")
    print("|---|" + "---|" * len(cases) + "---|---|")
    for tr in truths:
        if tr == a.reference:
            continue
        shown, agree, agree_se = [], True, True
        for case in cases:
            ref, runs = cells.get((case, "pa", a.reference)), cells.get((case, "pa", tr))
            if not ref or not runs:
                shown.append("–")
                continue
            rc, re_, rt, rf = stats(ref)
            c, e, t, f = stats(runs)
            p = fisher_p(c, len(runs), rc, len(ref))
            measures = (("final |e|", e, re_), ("time", t, rt), ("max |F|", f, rf))
            bad = [name for name, x, y in measures if not in_range(x, y)]
            bad_se = [name for name, x, y in measures if not welch_ok(x, y)]
            if p < 0.05:
                bad.insert(0, "converged")
                bad_se.insert(0, "converged")
            agree = agree and not bad
            agree_se = agree_se and not bad_se
            shown.append(f"{c}/{len(runs)} vs {rc}/{len(ref)} (p {p:.2f}): " +
                         ("**" + ", ".join(bad) + "**" if bad else "ok") + " [" + (", ".join(bad_se) or "ok") + "]")
        print(f"| {tr} | " + " | ".join(shown) +
              f" | {'yes' if agree else '**no**'} | {'yes' if agree_se else 'no'} |")


if __name__ == "__main__":
    main()

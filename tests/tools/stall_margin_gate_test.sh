#!/usr/bin/env bash
# The stall rule's margin on the committed sweeps (docs/report.md#stall-margin): every
# converged run of the default law (controller label "pa") goes at most half of
# /loop/stall_time_s without progress, i.e. its cell's min_stall_margin >= 2, in each
# results/paper/*/report.json. The comparisons (PID, model-free Jacobian, the paper's law)
# are reported, not gated: the rule's time is set for the law users run
# (docs/findings.md#table1-camera). Fails on a missing report or key.
#   stall_margin_gate_test.sh REPO
set -euo pipefail
repo="$1"
python3 - "$repo" <<'PY'
import glob, json, math, sys
repo = sys.argv[1]
reports = sorted(glob.glob(f"{repo}/results/paper/*/report.json"))
need = {"table1", "table1-camera", "fig7", "fig7-camera"}
have = {p.split("/")[-2] for p in reports}
missing = need - have
if missing:
    sys.exit(f"stall_margin_gate_test: no report.json for {sorted(missing)} under {repo}/results/paper")
bad, checked = [], 0
for p in reports:
    r = json.load(open(p))
    for c in r.get("table1", []) + r.get("fig7", []):
        if c.get("controller") != "pa" or c.get("converged", 0) == 0:
            continue
        if "min_stall_margin" not in c:
            sys.exit(f"stall_margin_gate_test: {p}: cell {c['case']}/{c['controller']} has no min_stall_margin "
                     "(regenerate the report: tools/paper_results.sh)")
        m = c["min_stall_margin"]
        if m is None:
            continue  # converged runs without a time series or the key
        m = math.inf if m == "inf" else float(m)
        checked += 1
        if not m >= 2.0:
            bad.append(f"{p.split('/')[-2]} {c['case']}/{c.get('config', c['controller'])}: {m:.2f}x ({c['min_stall_margin_run']})")
if checked == 0:
    sys.exit("stall_margin_gate_test: no converged default-law cell found")
if bad:
    sys.exit("stall_margin_gate_test: margin below 2x:\n  " + "\n  ".join(bad))
print(f"stall_margin_gate_test: {checked} default-law cells, every margin >= 2x")
PY

#!/usr/bin/env bash
# The stall rule's margin on the committed sweeps (docs/report.md#stall-margin): every
# converged run of the default law (controller label "pa") goes at most half of
# /loop/stall_time_s without progress (margin stall_time / longest >= 2), in each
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
    for run in r.get("runs", []):
        # the default law: controller label "pa" (the paper's law is "pa-paper", or a `law`
        # label other than "default" in a sweep with a law axis)
        if run.get("controller") != "pa" or run.get("labels", {}).get("law", "default") != "default":
            continue
        if run.get("status") != "converged" or run.get("longest_no_progress_s") is None:
            continue  # (a converged run without a time series or the key has no margin)
        longest, t = float(run["longest_no_progress_s"]), float(run["stall_time_s"])
        checked += 1
        if longest > 0 and not t / longest >= 2.0:
            bad.append(f"{p.split('/')[-2]} {run['run_id']}: {t / longest:.2f}x ({longest:.2f} s of {t:.1f} s)")
if checked == 0:
    sys.exit("stall_margin_gate_test: no converged default-law run found")
if bad:
    sys.exit("stall_margin_gate_test: margin below 2x:\n  " + "\n  ".join(bad))
print(f"stall_margin_gate_test: {checked} converged default-law runs, every margin >= 2x")
PY

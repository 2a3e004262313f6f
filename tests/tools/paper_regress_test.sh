#!/usr/bin/env bash
# Reduced rerun of the paper sweeps (results/paper): results/paper/regress.json through
# `softservo sweep` and `softservo report`; S-N (PA, PID) must still converge (rate 1,
# final error <= 1 mm); S-F (which does not converge: docs/findings.md#f8) stays under
# 10 N; L-F PA, which at these sizes chatters about the band on the projected gamma^inf
# (docs/findings.md#f4; it converges at the default sizes), ends within 3 mm, under 10 N.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
"$bin" sweep "$src/results/paper/regress.json" --out "$tmp/sweep" --jobs 2 --cache "$tmp/cache" > "$tmp/sweep.log" 2>&1 \
  || { cat "$tmp/sweep.log"; echo "FAIL: sweep"; exit 1; }
"$bin" report "$tmp/sweep" --no-plots -q || { echo "FAIL: report"; exit 1; }
/usr/bin/python3 - "$tmp/sweep/report.json" <<'PY' || exit 1
import json, sys
r = json.load(open(sys.argv[1]))
cells = {(c["case"], c["controller"]): c for c in r["table1"] if c["n"] > 0}
assert set(cells) == {("S-N", "pa"), ("S-N", "pid"), ("S-F", "pa"), ("L-F", "pa")}, sorted(cells)
for key, c in sorted(cells.items()):
    if key in (("S-F", "pa"), ("L-F", "pa")):
        continue  # do not converge at these sizes (docs/findings.md#f8, #f4); checked below
    print("paper_regress_test: %s %s: rate %.2f, final %.2f mm, max |F| %.1f N" % (key[0], key[1], c["convergence_rate"],
          c["final_error_mm"]["mean"], c["max_force_n"]["mean"]))
    assert c["convergence_rate"] == 1.0, (key, c["status_counts"])
    assert c["final_error_mm"]["mean"] <= 1.0, (key, c["final_error_mm"])
# S-F: the tool stops at the table (virtual robot's workspace floor) instead of
# stretching the object through it (30.6 N without the floor; the paper: 5 N)
sf = cells[("S-F", "pa")]
assert set(sf["status_counts"]) <= {"timeout", "stalled", "converged"}, sf["status_counts"]
assert sf["final_error_mm"]["mean"] < 5.0, sf["final_error_mm"]
assert sf["max_force_n"]["mean"] <= 10.0, sf["max_force_n"]
lf = cells[("L-F", "pa")]
print("paper_regress_test: L-F pa: %s, final %.2f mm, max |F| %.1f N" % (lf["status_counts"], lf["final_error_mm"]["mean"],
      lf["max_force_n"]["mean"]))
assert set(lf["status_counts"]) <= {"timeout", "stalled", "converged"}, lf["status_counts"]
assert lf["final_error_mm"]["mean"] <= 3.0, lf["final_error_mm"]
assert lf["max_force_n"]["mean"] <= 10.0, lf["max_force_n"]
PY
echo "paper_regress_test: OK"

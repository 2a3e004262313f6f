#!/usr/bin/env bash
# Closed-loop outcomes (oracle sensing) on reduced models (coarse 2059 nodes, truth 4000),
# asserted as outcomes, not floats: PA converges on S-N within 1 mm.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q)
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/sn-pa" "${small[@]}" || { echo "FAIL: run failed"; exit 1; }
cat "$tmp/sn-pa/summary.json" | head -8
/usr/bin/python3 - "$tmp/sn-pa/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
assert s["status"] == "converged", s["status"] + ": " + s["reason"]
assert s["final_error_mm"] <= 1.0, s["final_error_mm"]
assert s["time_to_1mm_s"] is not None and s["time_to_1mm_s"] < 25, s["time_to_1mm_s"]
assert s["max_force_n"] < 15, s["max_force_n"]
print("outcome_test: S-N PA converged, final |e| = %.2f mm, max |F| = %.2f N, time to 1 mm %.1f s"
      % (s["final_error_mm"], s["max_force_n"], s["time_to_1mm_s"]))
PY

#!/usr/bin/env bash
# Closed-loop outcomes (oracle sensing) on reduced models (coarse 2059 nodes, truth 4000),
# asserted as outcomes, not floats: PA (gamma^inf) converges within 1 mm on S-N and L-N.
# (S-F and L-F do not meet the bar on these models: README, Table I.)
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
small=(--set /coarse/nodes=2059 --set /truth/nodes=4000 --cache "$tmp/cache" -q)
for case in S-N L-N; do
  "$bin" run "$src/scenarios/paper/$case-pa.json" --out "$tmp/$case" "${small[@]}" || { echo "FAIL: $case run failed"; exit 1; }
  /usr/bin/python3 - "$tmp/$case/summary.json" "$case" <<'PY' || exit 1
import json, sys
s = json.load(open(sys.argv[1]))
case = sys.argv[2]
assert s["status"] == "converged", case + ": " + s["status"] + ": " + s["reason"]
assert s["final_error_mm"] <= 1.0, (case, s["final_error_mm"])
assert s["time_to_1mm_s"] is not None and s["time_to_1mm_s"] < 29, (case, s["time_to_1mm_s"])
assert s["max_force_n"] < 15, (case, s["max_force_n"])
print("outcome_test: %s PA converged, final |e| = %.2f mm, max |F| = %.2f N, time to 1 mm %.1f s"
      % (case, s["final_error_mm"], s["max_force_n"], s["time_to_1mm_s"]))
PY
done

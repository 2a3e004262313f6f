# Shared by sweep_test.sh and slurm_cluster.sh (sourced): a tiny, fast scenario (coarse
# model 600 nodes, truth 1500, 1.5 s simulated: ~1 s a run) and an 8-run sweep of it
# (2 cases given as blocks of keys x 2 controllers x 2 seeds), and the comparison of two
# sweep folders.

# write_small_sweep DIR: DIR/tiny.json, DIR/small.json
write_small_sweep() {
  cat > "$1/tiny.json" <<'JSON'
{"name": "tiny", "coarse": {"nodes": 600}, "truth": {"nodes": 1500, "stiffness_variation": 0.1},
 "task": {"initial_error_mm": [2, 1, 0], "feature_xy_mm": [10, 0], "manipulated_xy_mm": [40, 0]},
 "loop": {"duration_s": 1.5}}
JSON
  cat > "$1/small.json" <<'JSON'
{"name": "small", "base": "tiny.json",
 "axes": [
   {"name": "case", "values": [
     {"label": "near", "set": {"/task/feature_xy_mm": [10, 0], "/task/manipulated_xy_mm": [40, 0]}},
     {"label": "far", "set": {"/task/feature_xy_mm": [-20, 0], "/task/manipulated_xy_mm": [55, 0]}}]},
   {"name": "controller", "path": "/controller/type", "values": ["pa", "pid"]}],
 "seeds": [1, 2]}
JSON
}

# same_sweep A B: the two sweep folders hold the same results: sweep.json, runs.csv
# (without wall_s), and for every run run.json, exit.json, config.json, timeseries.csv
# byte for byte and summary.json without its wall-clock fields and its thread count (a
# local sweep gives each run its share of the CPUs, a Slurm task all of its allocation;
# the results must not depend on it).
same_sweep() {
  /usr/bin/python3 - "$1" "$2" <<'PY'
import csv, io, json, os, sys
a, b = sys.argv[1], sys.argv[2]
WALL = {"wall_s", "realtime_factor", "setup_wall_s", "profile_ms", "controller_frame_ms", "threads"}
def read(p):
    with open(p, "rb") as f:
        return f.read()
def table(d):
    rows = list(csv.reader(io.StringIO(read(os.path.join(d, "runs.csv")).decode())))
    w = rows[0].index("wall_s")
    return [r[:w] + r[w + 1:] for r in rows]
def fail(msg):
    print("FAIL: %s and %s differ: %s" % (a, b, msg))
    sys.exit(1)
if read(os.path.join(a, "sweep.json")) != read(os.path.join(b, "sweep.json")):
    fail("sweep.json")
ta, tb = table(a), table(b)
if ta != tb:
    fail("runs.csv:\n%s\n---\n%s" % ("\n".join(map(",".join, ta)), "\n".join(map(",".join, tb))))
runs = json.loads(read(os.path.join(a, "sweep.json")))["runs"]
for r in runs:
    ra, rb = os.path.join(a, "runs", r["run_id"]), os.path.join(b, "runs", r["run_id"])
    for f in ("run.json", "exit.json", "config.json", "timeseries.csv"):
        pa, pb = os.path.join(ra, f), os.path.join(rb, f)
        if os.path.exists(pa) != os.path.exists(pb) or (os.path.exists(pa) and read(pa) != read(pb)):
            fail("%s/%s" % (r["run_id"], f))
    sa, sb = [{k: v for k, v in json.loads(read(os.path.join(d, "summary.json"))).items() if k not in WALL}
              for d in (ra, rb)]
    if sa != sb:
        fail("%s/summary.json: %s" % (r["run_id"], {k: (sa.get(k), sb.get(k)) for k in set(sa) | set(sb) if sa.get(k) != sb.get(k)}))
print("same results: %s and %s (%d runs)" % (a, b, len(runs)))
PY
}

# count_recorded DIR: runs with an exit.json
count_recorded() { find "$1/runs" -name exit.json 2>/dev/null | wc -l; }

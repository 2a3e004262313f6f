#!/usr/bin/env bash
# `softservo sweep` on this machine: bad sweep files are refused (exit 2, file + JSON
# pointer named, nothing written); an 8-run sweep with --jobs 2 completes, records a run
# that crashes (SOFTSERVO_TEST_CRASH_RUN) as crashed and goes on; a sweep killed
# (SIGKILL) after 3 runs and resumed, and one interrupted (SIGINT) and resumed, end with
# the same runs.csv and summaries as the uninterrupted one; --resume re-runs only what
# is not complete.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"
pids=()
cleanup() { for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null; done; rm -rf "$tmp"; }
trap cleanup EXIT
fail() { echo "FAIL: $*"; exit 1; }
source "$src/tests/tools/sweep_fixture.sh"
write_small_sweep "$tmp"
cache=(--cache "$tmp/cache")
# warm the mesh cache (both meshes) so that the runs of the sweeps start alike
"$bin" run "$tmp/tiny.json" --out "$tmp/warm" "${cache[@]}" -q >/dev/null 2>&1 || fail "warm-up run failed"

# --- bad sweep files: exit 2, the file and the JSON pointer named, nothing written
bad() {  # bad NAME JSON EXPECTED...
  local name="$1" json="$2"; shift 2
  echo "$json" > "$tmp/$name.json"
  "$bin" sweep "$tmp/$name.json" --out "$tmp/out-$name" >"$tmp/err" 2>&1; local code=$?
  [[ $code -eq 2 ]] || fail "$name: exit $code: $(cat "$tmp/err")"
  for expected in "$@"; do
    grep -qF -- "$expected" "$tmp/err" || fail "$name: message lacks '$expected': $(cat "$tmp/err")"
  done
  [[ ! -e "$tmp/out-$name" ]] || fail "$name: the output folder was created"
}
bad unknown_key '{"base": "tiny.json", "axes": [{"name": "c", "path": "/controller/type", "valeus": ["pa"]}], "seed": [1]}' \
  "$tmp/unknown_key.json: /seed: unknown key" "$tmp/unknown_key.json: /axes/0/valeus: unknown key" \
  "$tmp/unknown_key.json: /axes/0/values: required key missing"
bad bad_pointer '{"base": "tiny.json", "axes": [{"name": "c", "path": "controller/type", "values": ["pa"]}], "set": {"x": 1}}' \
  "$tmp/bad_pointer.json: /axes/0/path: expected a scenario JSON pointer such as \"/controller/type\", got \"controller/type\"" \
  "$tmp/bad_pointer.json: /set: expected a scenario JSON pointer such as \"/controller/type\", got \"x\""
# a pointer to a key the scenario does not have: found when the runs are validated
bad unknown_pointer '{"base": "tiny.json", "set": {"/controler/gp": 1}}' \
  "$tmp/unknown_pointer.json: /set: /controler/gp: (scenario key /controler) unknown key"
bad bad_type '{"base": "tiny.json", "axes": [{"name": "gp", "path": "/controller/gp", "values": [0.5, "fast"]}], "seeds": [1, 2]}' \
  "$tmp/bad_type.json: /axes/0/values/1: /controller/gp: expected a number [1/s], got string \"fast\" [runs fast_s1, fast_s2]"
bad missing_base '{"axes": [{"name": "c", "path": "/controller/type", "values": ["pa"]}]}' \
  "$tmp/missing_base.json: /base: required key missing"
bad base_not_found '{"base": "nope.json"}' "$tmp/base_not_found.json: /base: " "nope.json: cannot open: No such file"
# --dry-run lists the runs and writes nothing
"$bin" sweep "$tmp/small.json" --out "$tmp/dry" --dry-run >"$tmp/dry.txt" 2>&1 || fail "dry run: $(cat "$tmp/dry.txt")"
[[ $(grep -c "softservo run " "$tmp/dry.txt") -eq 8 ]] || fail "dry run: expected 8 commands: $(cat "$tmp/dry.txt")"
[[ ! -e "$tmp/dry" ]] || fail "dry run wrote its folder"

# --- A: the whole sweep, one run crashing
export SOFTSERVO_TEST_CRASH_RUN=far_pa_s2
"$bin" sweep "$tmp/small.json" --out "$tmp/A" --jobs 2 "${cache[@]}" >"$tmp/A.out" 2>&1; code=$?
[[ $code -eq 1 ]] || fail "A: expected exit 1 (a run crashed), got $code: $(cat "$tmp/A.out")"
grep -q "7 of 8 runs complete" "$tmp/A.out" || fail "A: summary line: $(cat "$tmp/A.out")"
/usr/bin/python3 - "$tmp/A" <<'PY' || exit 1
import csv, json, os, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(os.path.join(d, "runs.csv"))))
assert [r["run_id"] for r in rows] == ["near_pa_s1", "near_pa_s2", "near_pid_s1", "near_pid_s2",
                                       "far_pa_s1", "far_pa_s2", "far_pid_s1", "far_pid_s2"], rows
assert list(rows[0].keys()) == ["run_id", "case", "controller", "seed", "status", "final_error_mm", "time_to_1mm_s",
                                "max_force_n", "frames", "wall_s", "config_sha256", "exit"], rows[0].keys()
for r in rows:
    s = json.load(open(os.path.join(d, "runs", r["run_id"], "summary.json")))
    run = json.load(open(os.path.join(d, "runs", r["run_id"], "run.json")))
    assert run["run_id"] == r["run_id"] and run["labels"] == {"case": r["case"], "controller": r["controller"]}, run
    assert run["seed"] == int(r["seed"]) and run["overrides"]["/seed"] == run["seed"], run
    assert r["config_sha256"] == s["config_sha256"], r
    if r["run_id"] == "far_pa_s2":
        assert r["status"] == "crashed" and r["exit"] == "SIGABRT (6)" and r["final_error_mm"] == "", r
        assert s["written_by"] == "softservo sweep" and s["status"] == "crashed" and s["signal"] == 6, s
    else:
        assert r["exit"] == "0" and r["status"] == s["status"] and "written_by" not in s, (r, s)
        assert s["status"] in ("converged", "timeout", "diverged"), s
        assert int(r["frames"]) == s["frames"] > 0 and float(r["final_error_mm"]) == s["final_error_mm"], (r, s)
print("sweep_test: A: 7 runs complete, far_pa_s2 recorded as crashed (SIGABRT)")
PY

# --- B: killed (SIGKILL) once 3 runs are recorded, then resumed
"$bin" sweep "$tmp/small.json" --out "$tmp/B" --jobs 2 "${cache[@]}" >"$tmp/B1.out" 2>&1 &
sweep=$!; pids+=("$sweep")
for _ in $(seq 600); do [[ $(count_recorded "$tmp/B") -ge 3 ]] && break; sleep 0.05; done
kill -9 "$sweep"; wait "$sweep" 2>/dev/null
recorded=$(count_recorded "$tmp/B")
[[ $recorded -ge 3 && $recorded -lt 8 ]] || fail "B: $recorded runs recorded when killed (expected 3..7)"
sleep 0.5
# its runs died with it (PR_SET_PDEATHSIG): nothing is left writing into B
survivors=""
for f in /proc/[0-9]*/cmdline; do
  cmd="$(tr '\0' ' ' <"$f" 2>/dev/null)"
  [[ "$cmd" == *" run "*"--out $tmp/B/runs/"* ]] && survivors+="$cmd"$'\n'
done
[[ -z "$survivors" ]] || fail "B: runs survived the sweep: $survivors"
"$bin" sweep "$tmp/small.json" --out "$tmp/B" --jobs 2 "${cache[@]}" >"$tmp/B2.out" 2>&1; code=$?
[[ $code -eq 2 ]] || fail "B: a second sweep into the same folder without --resume: exit $code"
grep -q "already holds a sweep" "$tmp/B2.out" || fail "B: refusal message: $(cat "$tmp/B2.out")"
"$bin" sweep "$tmp/small.json" --out "$tmp/B" --jobs 2 --resume "${cache[@]}" >"$tmp/B3.out" 2>&1; code=$?
[[ $code -eq 1 ]] || fail "B resumed: exit $code: $(cat "$tmp/B3.out")"
grep -q "complete already" "$tmp/B3.out" || fail "B resumed did not skip complete runs: $(cat "$tmp/B3.out")"
same_sweep "$tmp/A" "$tmp/B" || exit 1

# --- C: interrupted (SIGINT, as Ctrl-C) once a run is recorded, then resumed
"$bin" sweep "$tmp/small.json" --out "$tmp/C" --jobs 2 "${cache[@]}" >"$tmp/C1.out" 2>&1 &
sweep=$!; pids+=("$sweep")
for _ in $(seq 600); do [[ $(count_recorded "$tmp/C") -ge 1 ]] && break; sleep 0.05; done
kill -INT "$sweep"; wait "$sweep"; code=$?
[[ $code -eq 130 ]] || fail "C: interrupted sweep: exit $code: $(cat "$tmp/C1.out")"
grep -q "interrupted by SIGINT" "$tmp/C1.out" || fail "C: message: $(cat "$tmp/C1.out")"
grep -qF -- "--resume" "$tmp/C1.out" || fail "C: no resume hint: $(cat "$tmp/C1.out")"
[[ -s "$tmp/C/runs.csv" ]] || fail "C: no runs.csv after the interruption"
/usr/bin/python3 - "$tmp/C/runs.csv" <<'PY' || exit 1
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
st = [r["status"] for r in rows]
assert len(rows) == 8 and any(x in ("pending", "killed") for x in st), st
killed = [r for r in rows if r["status"] == "killed"]
# (a run ended by the signal, or one that caught it and exited 143 with its summary)
assert all(r["exit"] in ("SIGTERM (15)", "143 (SIGTERM)") for r in killed), killed
print("sweep_test: C: interrupted with", st.count("killed"), "runs killed,", st.count("pending"), "pending")
PY
"$bin" sweep "$tmp/small.json" --out "$tmp/C" --resume --jobs 2 "${cache[@]}" >"$tmp/C2.out" 2>&1
same_sweep "$tmp/A" "$tmp/C" || exit 1

# --- --resume without the crash re-runs only the crashed run
unset SOFTSERVO_TEST_CRASH_RUN
before=$(stat -c %Y.%i "$tmp/A/runs/near_pa_s1/summary.json")
"$bin" sweep "$tmp/small.json" --out "$tmp/A" --resume "${cache[@]}" >"$tmp/A2.out" 2>&1 || fail "A resumed: $(cat "$tmp/A2.out")"
grep -q "8 of 8 runs complete" "$tmp/A2.out" && grep -q "1 ran now" "$tmp/A2.out" || fail "A resumed: $(cat "$tmp/A2.out")"
[[ $(stat -c %Y.%i "$tmp/A/runs/near_pa_s1/summary.json") == "$before" ]] || fail "A resumed: a complete run was rewritten"
grep -q "^far_pa_s2,far,pa,2,[a-z]*,[0-9]" "$tmp/A/runs.csv" || fail "A resumed: far_pa_s2 not complete: $(cat "$tmp/A/runs.csv")"
echo "sweep_test: all checks passed"

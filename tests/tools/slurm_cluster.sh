#!/usr/bin/env bash
# A single-node Slurm cluster on localhost, private to this test (config, state, spool,
# logs and a munge socket of its own in a temporary folder; free ports), started here and stopped by
# PID at the end: munged (as the munge user), slurmctld -D, slurmd -D. Then the 8-run
# sweep of sweep_fixture.sh runs on it (--backend slurm: submitted --no-wait with one
# run crashing, then --resume waits for that job and resubmits only the crashed run) and
# must give the same results as the local backend: summaries byte-identical but for
# wall-clock fields. If the cluster does not start, the test fails with the daemons' logs.
#
#   tests/tools/slurm_cluster.sh SOFTSERVO_BIN SOURCE_DIR
# Needs root (CI and this machine run as root) and the packages slurm-wlm and munge
# (tools/install-deps.sh).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d /tmp/softservo-slurm.XXXXXX)"
chmod 755 "$tmp"  # the munge user must reach its folder inside
daemons=()
logs() {
  for f in "$tmp"/log/*.log; do [[ -f "$f" ]] && { echo "---- $f (last 40 lines)"; tail -n 40 "$f"; }; done
}
stop_all() {
  # slurmd and slurmctld first (SIGTERM), then munged; each by its PID
  [[ ${#daemons[@]} -gt 0 ]] && slurm_local_stop "${daemons[@]}"
  for p in "${daemons[@]}"; do wait "$p" 2>/dev/null; done
  rm -rf "$tmp"
}
source "$src/tools/sweep/slurm-local.sh"
trap stop_all EXIT
fail() { echo "FAIL: $*"; logs; exit 1; }

slurm_local_start

# --- the sweep, locally and on the cluster
source "$src/tests/tools/sweep_fixture.sh"
write_small_sweep "$tmp"
cache=(--cache "$tmp/cache")
"$bin" run "$tmp/tiny.json" --out "$tmp/warm" "${cache[@]}" -q >/dev/null 2>&1 || fail "warm-up run failed"
"$bin" sweep "$tmp/small.json" --out "$tmp/local" --jobs 2 "${cache[@]}" >"$tmp/local.out" 2>&1 \
  || fail "local sweep: $(cat "$tmp/local.out")"

# submitted without waiting, far_pa_s2 crashing (the job inherits the environment)
t0=$(date +%s%N)
SOFTSERVO_TEST_CRASH_RUN=far_pa_s2 "$bin" sweep "$tmp/small.json" --out "$tmp/slurm" --backend slurm --partition test \
  --jobs 2 --no-wait "${cache[@]}" >"$tmp/slurm1.out" 2>&1 || fail "slurm sweep (--no-wait): $(cat "$tmp/slurm1.out")"
grep -q "submitted Slurm job [0-9]*: 8 runs in 8 array tasks" "$tmp/slurm1.out" || fail "submission: $(cat "$tmp/slurm1.out")"
grep -q "^#SBATCH --array=0-7%2$" "$tmp/slurm/slurm/submit-1.sh" || fail "job script: $(cat "$tmp/slurm/slurm/submit-1.sh")"
grep -q "^#SBATCH --partition=test$" "$tmp/slurm/slurm/submit-1.sh" || fail "job script partition"
job="$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["job_id"])' "$tmp/slurm/slurm/last_job.json")"
# --resume waits for that job, then resubmits only what did not complete: the crashed run
"$bin" sweep "$tmp/small.json" --out "$tmp/slurm" --backend slurm --partition test --resume "${cache[@]}" \
  >"$tmp/slurm2.out" 2>&1 || fail "slurm sweep (--resume): $(cat "$tmp/slurm2.out")"
echo "slurm_cluster: slurm sweep (2 submissions) in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
grep -q "waiting for Slurm job $job" "$tmp/slurm2.out" || fail "--resume did not wait for job $job: $(cat "$tmp/slurm2.out")"
[[ "$(cat "$tmp/slurm/slurm/submit-2.tasks")" == far_pa_s2 ]] || fail "resubmitted: $(cat "$tmp/slurm/slurm/submit-2.tasks")"
grep -q "8 of 8 runs complete" "$tmp/slurm2.out" || fail "after --resume: $(cat "$tmp/slurm2.out")"
[[ -s "$tmp/slurm/slurm/${job}_5.out" ]] || fail "no task log ${job}_5.out"
grep -q "far_pa_s2: crashed (exit SIGABRT (6)" "$tmp/slurm/slurm/${job}_5.out" \
  || fail "the first job did not record the crash: $(cat "$tmp/slurm/slurm/${job}_5.out")"
same_sweep "$tmp/local" "$tmp/slurm" || { cat "$tmp/slurm1.out" "$tmp/slurm2.out"; logs; exit 1; }
echo "---- the two slurm sweeps' output"; cat "$tmp/slurm1.out" "$tmp/slurm2.out"
echo "slurm_cluster: all checks passed"

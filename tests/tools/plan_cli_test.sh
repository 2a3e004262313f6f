#!/usr/bin/env bash
# `softservo plan` as a user meets it (docs/commands.md#plan): exit codes, plan.json's
# fields (the work counts, the time, converged), the progress line on stderr and -q, the
# budget --max-seconds (exit 3, the best plan so far marked not converged), bad flags.
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
field() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); v=d
for k in sys.argv[2].split('/'): v=v[k]
print(json.dumps(v))" "$1" "$2"; }

cat > "$tmp/tiny.json" <<JSON
{"name": "tiny", "base": "$src/scenarios/paper/base.json", "coarse": {"nodes": 600}, "truth": {"nodes": 1500},
 "task": {"initial_error_mm": [2, 1, 0], "feature_xy_mm": [10, 0], "manipulated_xy_mm": [40, 0]}}
JSON

# a plan: exit 0, plan.json and the .vtu, the progress line per trial on stderr
"$bin" plan "$tmp/tiny.json" --out "$tmp/p/plan.json" --cache "$tmp/cache" >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 0 ]] || fail "plan: exit $code: $(cat "$tmp/err")"
[[ -s "$tmp/p/plan.json" && -s "$tmp/p/plan.vtu" ]] || fail "plan: plan.json or plan.vtu missing"
grep -qE '^\[tiny\] trial 1 (accepted|rejected): feature [0-9.]+ mm from the target, force residual [0-9.e+-]+ N, radius [0-9.]+ mm, [0-9]+ Newton steps, [0-9]+ CG iterations, 0 factorisations, [0-9.]+ s$' "$tmp/err" \
  || fail "progress line: $(cat "$tmp/err")"
grep -q "feasible" "$tmp/out" || fail "summary on stdout: $(cat "$tmp/out")"
[[ "$(field "$tmp/p/plan.json" converged)" == "true" ]] || fail "converged: $(cat "$tmp/p/plan.json")"
[[ "$(field "$tmp/p/plan.json" solver)" == '"newton-cg"' ]] || fail "solver: $(field "$tmp/p/plan.json" solver)"
for k in work/trials work/accepted work/newton_steps work/cg_iterations work/tangent_cg_iterations work/factorisations \
         work/subdivided_trials work/failed_trials time_s stopped_by force_residual_n largest_increment_mm; do
  field "$tmp/p/plan.json" "$k" >/dev/null 2>&1 || fail "plan.json lacks $k"
done
trials=$(field "$tmp/p/plan.json" work/trials)
[[ $trials -ge 1 ]] || fail "trials $trials"
[[ $(grep -c '^\[tiny\] trial ' "$tmp/err") -eq $trials ]] || fail "one progress line per trial ($trials): $(cat "$tmp/err")"
[[ $(field "$tmp/p/plan.json" work/cg_iterations) -gt 0 ]] || fail "no CG iterations counted"
/usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); assert d['force_residual_n'] < 1e-10, d['force_residual_n']" "$tmp/p/plan.json" \
  || fail "force residual"

# -q: no progress on stderr
"$bin" plan "$tmp/tiny.json" --out "$tmp/q/plan.json" --cache "$tmp/cache" -q >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 0 ]] || fail "plan -q: exit $code"
[[ ! -s "$tmp/err" ]] || fail "plan -q wrote to stderr: $(cat "$tmp/err")"

# the direct path (the reference) gives the same verdict and counts factorisations
"$bin" plan "$tmp/tiny.json" --out "$tmp/d/plan.json" --cache "$tmp/cache" -q --solver direct >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 0 ]] || fail "plan --solver direct: exit $code: $(cat "$tmp/err")"
[[ "$(field "$tmp/d/plan.json" feasible)" == "$(field "$tmp/p/plan.json" feasible)" ]] || fail "direct: another verdict"
[[ $(field "$tmp/d/plan.json" work/factorisations) -gt 0 ]] || fail "direct: no factorisation counted"
[[ $(field "$tmp/d/plan.json" work/cg_iterations) -eq 0 ]] || fail "direct: CG iterations counted"

# the budget: exit 3, plan.json written with converged false and the reason
"$bin" plan "$tmp/tiny.json" --out "$tmp/b/plan.json" --cache "$tmp/cache" --max-seconds 1e-9 >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 3 ]] || fail "budget: exit $code: $(cat "$tmp/err")"
[[ -s "$tmp/b/plan.json" ]] || fail "budget: no plan.json"
[[ "$(field "$tmp/b/plan.json" converged)" == "false" ]] || fail "budget: converged: $(cat "$tmp/b/plan.json")"
[[ "$(field "$tmp/b/plan.json" stopped_by)" == '"budget"' ]] || fail "budget: stopped_by $(field "$tmp/b/plan.json" stopped_by)"
grep -q "budget" "$tmp/err" || fail "budget: stderr does not say so: $(cat "$tmp/err")"

# bad input: exit 2, nothing written
"$bin" plan "$tmp/tiny.json" --out "$tmp/x/plan.json" --cache "$tmp/cache" --solver fast >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 2 ]] || fail "bad --solver: exit $code"
grep -q -- '--solver: expected auto, newton-cg or direct, got "fast"' "$tmp/err" || fail "bad --solver message: $(cat "$tmp/err")"
[[ ! -e "$tmp/x" ]] || fail "bad --solver: something written"
"$bin" plan "$tmp/tiny.json" --out "$tmp/x/plan.txt" --cache "$tmp/cache" >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 2 ]] || fail "bad --out: exit $code"
"$bin" plan "$tmp/tiny.json" --out "$tmp/x/plan.json" --cache "$tmp/cache" --set /coarse/nodes=-3 >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 2 ]] || fail "bad --set: exit $code"
grep -q "/coarse/nodes" "$tmp/err" || fail "bad --set message: $(cat "$tmp/err")"
[[ ! -e "$tmp/x" ]] || fail "bad input: something written"
echo "plan_cli_test: ok"

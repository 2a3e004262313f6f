#!/usr/bin/env bash
# The plan beside the run (docs/commands.md#run-plan): `run --plan` stores the plan in
# summary.json; `run --require-feasible` refuses a task the plan predicts infeasible (a
# desired point 2 mm above the table top, under the feature at ~60 mm: the object would
# have to be flattened) with exit 5 and a summary saying so (status "refused", the plan's
# reason, zero frames, no timeseries.csv) before the truth is built or a frame run, and
# runs a feasible one; `rig` refuses it likewise with --require-feasible on a simulated arm
# and by default on a real one (before any device is opened), and a rig run that goes
# ahead stores the plan `softservo plan` gives (its wall times and the plan.vtu it names aside); a sweep file's /plan passes
# --plan to every run. Small models (coarse 600, truth 1500 nodes).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
field() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); v=d
for k in sys.argv[2].split('/'): v=v[k]
print(json.dumps(v))" "$1" "$2"; }

cat > "$tmp/tiny.json" <<JSON
{"name": "tiny", "base": "$src/scenarios/paper/base.json", "coarse": {"nodes": 600}, "truth": {"nodes": 1500},
 "loop": {"duration_s": 0.5},
 "task": {"initial_error_mm": [2, 1, 0], "feature_xy_mm": [10, 0], "manipulated_xy_mm": [40, 0]}}
JSON
below=(--set '/task/desired_mm=[10, 0, 2]')
cache=(--cache "$tmp/cache")

# --- an infeasible task refused before any motion: exit 5, the summary says why
"$bin" run "$tmp/tiny.json" --out "$tmp/r" "${cache[@]}" "${below[@]}" --require-feasible >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 5 ]] || fail "--require-feasible, infeasible: exit $code (expected 5): $(cat "$tmp/err")"
grep -q "softservo run: refused: the plan predicts the task infeasible: predicted residual" "$tmp/err" \
  || fail "refusal message: $(cat "$tmp/err")"
grep -q "no frame was run" "$tmp/err" || fail "refusal message says no frame ran: $(cat "$tmp/err")"
grep -q "plan: trial 1 " "$tmp/err" || fail "the plan's progress lines: $(cat "$tmp/err")"
# the truth was never built, no frame run, no time series
grep -q "truth" "$tmp/err" && fail "the truth was built before the refusal: $(cat "$tmp/err")"
[[ ! -e "$tmp/r/timeseries.csv" ]] || fail "refused run wrote timeseries.csv"
[[ -s "$tmp/r/config.json" ]] || fail "refused run: no config.json"
/usr/bin/python3 - "$tmp/r/summary.json" <<'PY' || fail "refused summary: $(cat "$tmp/r/summary.json")"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["status"] == "refused", s["status"]
assert s["frames"] == 0 and s["simulated_s"] == 0, (s["frames"], s["simulated_s"])
assert s["reason"].startswith("refused: the plan predicts the task infeasible: predicted residual"), s["reason"]
assert "--require-feasible" in s["reason"], s["reason"]
p = s["plan"]
assert p["feasible"] is False and p["solved"] is True, p
assert p["reason"] in s["reason"], (p["reason"], s["reason"])
assert p["predicted_residual_mm"] > p["band_mm"], p
assert p["desired_mm"] == [10, 0, 2], p["desired_mm"]  # /task/desired_mm, as the run would take it
print("predict_cli_test: refused:", s["reason"][:160])
PY

# --- --plan: the run goes on, summary.json holds the plan's fields
"$bin" run "$tmp/tiny.json" --out "$tmp/p" "${cache[@]}" --plan -q >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 0 ]] || fail "--plan: exit $code: $(cat "$tmp/err")"
[[ -s "$tmp/p/timeseries.csv" ]] || fail "--plan: no time series"
for k in feasible reason binding solved converged stopped_by predicted_residual_mm tool_end_mm tool_start_mm \
         tool_displacement_mm tool_force_norm_n force_limit_n gamma_sigma_min gamma_sigma_max desired_mm band_mm \
         work/trials work/newton_steps work/cg_iterations work/tangents time_s build_time_s nodes; do
  field "$tmp/p/summary.json" "plan/$k" >/dev/null 2>&1 || fail "--plan: summary.json's plan lacks $k"
done
/usr/bin/python3 - "$tmp/p/summary.json" <<'PY' || fail "--plan summary: $(cat "$tmp/p/summary.json")"
import json, sys
s = json.load(open(sys.argv[1]))
p = s["plan"]
assert s["frames"] > 0 and s["status"] != "refused", (s["frames"], s["status"])
assert p["feasible"] is True and p["converged"] is True, p["reason"]
assert p["work"]["trials"] >= 1 and p["time_s"] >= 0, p["work"]
assert p["gamma_sigma_max"] >= p["gamma_sigma_min"] > 0, (p["gamma_sigma_min"], p["gamma_sigma_max"])
assert len(p["tool_end_mm"]) == 3 and p["nodes"] > 0, p
print("predict_cli_test: --plan: %s, then %s after %d frames" % (p["reason"], s["status"], s["frames"]))
PY
# --require-feasible on a feasible task runs it
"$bin" run "$tmp/tiny.json" --out "$tmp/f" "${cache[@]}" --require-feasible -q >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 0 ]] || fail "--require-feasible, feasible: exit $code: $(cat "$tmp/err")"
[[ "$(field "$tmp/f/summary.json" plan/feasible)" == "true" && "$(field "$tmp/f/summary.json" frames)" -gt 0 ]] \
  || fail "--require-feasible, feasible: not run"
# without either: no plan in the summary
"$bin" run "$tmp/tiny.json" --out "$tmp/n" "${cache[@]}" "${below[@]}" -q >"$tmp/out" 2>"$tmp/err" || fail "plain run: $(cat "$tmp/err")"
field "$tmp/n/summary.json" plan >/dev/null 2>&1 && fail "a run without --plan has a plan"
[[ "$(field "$tmp/n/summary.json" frames)" -gt 0 ]] || fail "the infeasible task without --require-feasible did not run"

# --- rig: --require-feasible on a simulated arm, a real arm by default
"$bin" rig "$tmp/tiny.json" --out "$tmp/rig" "${cache[@]}" "${below[@]}" --arm kinematic --camera virtual \
  --require-feasible -q >"$tmp/out" 2>"$tmp/err" </dev/null; code=$?
[[ $code -eq 5 ]] || fail "rig --require-feasible: exit $code (expected 5): $(cat "$tmp/err")"
grep -q "softservo rig: refused: the plan predicts the task infeasible" "$tmp/err" || fail "rig refusal: $(cat "$tmp/err")"
[[ ! -e "$tmp/rig/timeseries.csv" ]] || fail "rig refused: timeseries.csv written"
[[ "$(field "$tmp/rig/summary.json" status)" == '"refused"' && "$(field "$tmp/rig/summary.json" frames)" -eq 0 ]] \
  || fail "rig refused: summary $(cat "$tmp/rig/summary.json")"
[[ "$(field "$tmp/rig/summary.json" plan/feasible)" == "false" ]] || fail "rig refused: the plan not in the summary"
# a rig run that goes ahead stores its plan in summary.json, as `run --plan` does: the
# plan `softservo plan` gives for the same scenario (wall times aside, and the
# deformation_vtu plan.json names beside it: only `plan` writes that file)
"$bin" rig "$tmp/tiny.json" --out "$tmp/rig-ok" "${cache[@]}" --arm kinematic --camera virtual --require-feasible -q \
  >"$tmp/out" 2>"$tmp/err" </dev/null || fail "rig --require-feasible, feasible: $(cat "$tmp/err")"
"$bin" plan "$tmp/tiny.json" --out "$tmp/tiny-plan.json" "${cache[@]}" -q >"$tmp/out" 2>"$tmp/err" \
  || fail "plan tiny.json: $(cat "$tmp/err")"
/usr/bin/python3 - "$tmp/rig-ok/summary.json" "$tmp/tiny-plan.json" <<'PY' || fail "rig's stored plan: $(cat "$tmp/rig-ok/summary.json")"
import json, sys
s, plan = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert s["frames"] > 0 and s["status"] != "refused", (s["frames"], s["status"])
stored = dict(s["plan"])
assert plan.pop("deformation_vtu") == "tiny-plan.vtu" and "deformation_vtu" not in stored
for p in (stored, plan):
    for k in ("time_s", "build_time_s"):  # wall times
        del p[k]
assert stored == plan, {k: (stored.get(k), plan.get(k)) for k in set(stored) | set(plan) if stored.get(k) != plan.get(k)}
print("predict_cli_test: rig went ahead after %d frames with the plan of softservo plan (%s)" % (s["frames"], plan["reason"]))
PY
I='[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]'
echo "{\"format\": \"softservo-calibration\", \"version\": 1, \"X_bc\": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]],
  \"X_b_table\": $I, \"X_e_tip\": $I}" > "$tmp/c.json"
real=(--arm viper850 --calibration "$tmp/c.json" --force netft:127.0.0.1:1 --camera realsense --confirm-limits
      --set '/robot/workspace_min_mm=[-150, -150, 0]' --set '/robot/workspace_max_mm=[150, 150, 150]')
"$bin" rig "$tmp/tiny.json" --out "$tmp/real" "${cache[@]}" "${below[@]}" "${real[@]}" -q >"$tmp/out" 2>"$tmp/err" </dev/null; code=$?
[[ $code -eq 5 ]] || fail "rig on a real arm, infeasible: exit $code (expected 5): $(cat "$tmp/err")"
grep -q "(a real arm; --allow-infeasible to run it anyway); the arm was not moved" "$tmp/err" || fail "real arm refusal: $(cat "$tmp/err")"
[[ "$(field "$tmp/real/summary.json" status)" == '"refused"' ]] || fail "real arm refused: summary"
# --allow-infeasible: past the plan (this build then refuses the arm or its devices: not exit 5)
"$bin" rig "$tmp/tiny.json" --out "$tmp/real2" "${cache[@]}" "${below[@]}" "${real[@]}" --allow-infeasible -q \
  >"$tmp/out" 2>"$tmp/err" </dev/null; code=$?
[[ $code -ne 5 && $code -ne 0 ]] || fail "rig --allow-infeasible: exit $code: $(cat "$tmp/err")"
grep -q "the plan predicts" "$tmp/err" && fail "rig --allow-infeasible: refused by the plan: $(cat "$tmp/err")"
"$bin" rig "$tmp/tiny.json" --out "$tmp/real3" "${cache[@]}" --require-feasible --allow-infeasible -q \
  >"$tmp/out" 2>"$tmp/err" </dev/null; code=$?
[[ $code -eq 2 ]] || fail "rig --require-feasible --allow-infeasible: exit $code (expected 2)"

# --- a sweep file's /plan: every run's command line has --plan; the validation sweep is valid
cat > "$tmp/sweep.json" <<JSON
{"base": "$tmp/tiny.json", "plan": true, "axes": [{"name": "case", "path": "/task/feature_xy_mm", "values": [[10, 0], [0, 0]]}]}
JSON
"$bin" sweep "$tmp/sweep.json" --out "$tmp/sw" --dry-run >"$tmp/out" 2>"$tmp/err" || fail "sweep --dry-run: $(cat "$tmp/err")"
[[ $(grep -c " run .* --plan " "$tmp/out") -eq 2 ]] || fail "sweep /plan: --plan not on both runs: $(cat "$tmp/out")"
sed -i 's/"plan": true/"plan": "yes"/' "$tmp/sweep.json"
"$bin" sweep "$tmp/sweep.json" --out "$tmp/sw" --dry-run >"$tmp/out" 2>"$tmp/err"; code=$?
[[ $code -eq 2 ]] && grep -q '/plan: expected true or false' "$tmp/err" || fail "sweep bad /plan: exit $code: $(cat "$tmp/err")"
"$bin" sweep "$src/scenarios/paper/plan-validation.json" --out "$tmp/pv" --dry-run >"$tmp/out" 2>"$tmp/err" \
  || fail "plan-validation.json: $(cat "$tmp/err")"
runs=$(grep -c " run .* --plan " "$tmp/out")
[[ $runs -ge 100 ]] || fail "plan-validation.json: $runs runs with --plan"
echo "predict_cli_test: plan-validation.json: $runs runs, each with --plan"
echo "predict_cli_test: ok"

#!/usr/bin/env bash
# What a lab keeps and expects of `softservo rig` (tools/rig_command.cc, rig/lab_log.h):
#   * the lab log (lab_log.jsonl) is written line by line as the run goes: a rehearsal
#     on ViSP's simulated Viper 850 (wall time), the fake Net F/T and a recorded
#     session's frames, killed with SIGKILL mid-run, leaves a log whose every line is
#     whole JSON — the start (its bias and units), then frames 1..n in order, each with
#     its wall time, 6 joints, the tip's pose, the 6-axis force/torque — at least the
#     lines there were just before the kill, and no end (the run never ended); nothing
#     else of the run is there (timeseries.csv is written at the end); killed when the
#     40th frame is logged, however long that takes under load (a run a guard of wall
#     time stopped under load, as its log records, is tried again);
#   * a run stopped by a force past the cutoff logs the stop (kind, cause: as
#     summary.json says) when it happens, frames marked stopped after it, and its end
#     (status, frames as summary.json);
#   * frames early or late by their stamps are counted in summary.json (none on the
#     recorded frames' exact stamps);
#   * the first valid frame is checked against the task before any command: a camera
#     pose 15 mm off puts the marker beyond 10 mm of the model's feature and the table
#     beyond 5 mm of z = 0: refused (exit 4, safety stop sight_check, nothing sent);
#   * --camera realsense refuses, before any device, a /frame_rate_hz the D435 does not
#     offer at the scenario's size (listing those it does), an unknown preset; the
#     RealSense options with a camera the registry's entry says does not read them.
# Reduced models (coarse 2059, truth 2059 nodes).
set -u
bin="$1"; src="$2"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
scn="$src/scenarios/paper/L-F-pa.json"
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)
fail=0

# --- a session to play into the simulated arm (kinematic arm, virtual camera, 4 s)
"$bin" rig "$scn" --out "$tmp/rec" "${small[@]}" --set /loop/duration_s=4 --record "$tmp/session" \
  || { echo "FAIL: the recorded session"; exit 1; }
fake() {  # NAME ARGS...: starts the fake sensor; sets rdt, http, srv
  local name="$1"; shift
  rm -f "$tmp/$name.ports"
  /usr/bin/python3 "$src/tests/tools/fake_netft.py" --port-file "$tmp/$name.ports" --log "$tmp/$name.netft" "$@" &
  srv=$!
  for i in $(seq 200); do [[ -s "$tmp/$name.ports" ]] && break; sleep 0.05; done
  read -r rdt http < "$tmp/$name.ports"
}
# The guards that bound wall time stop a run on a loaded machine for what these runs do
# not test (each has its own test, rig_test.sh): overruns off, a stale force after 60 s,
# the watchdog at 45 frames (1.5 s: as long as the default box, the start +- 150 mm, holds
# a command at the 50 mm/s limit). A run one of them still stopped is tried again (up to 3
# attempts, each printed), told by what the run recorded: the kind of its first stop.
sim=("${small[@]}" --arm viper850-sim --camera "$tmp/session" --overrun-frames 100000 --watchdog-frames 45
     --force-timeout 60 --set /loop/duration_s=4)
alive() { local st; st=$(awk '{print $3}' "/proc/$1/stat" 2>/dev/null) && [[ $st != Z ]]; }  # (a zombie has ended)
stalled() {  # LOG ATTEMPT: the run's first stop (lab log) is a guard of wall time, and another attempt is left
  local kind
  kind=$(/usr/bin/python3 -c 'import json, sys
stops = [json.loads(l) for l in open(sys.argv[1]) if "\"event\": \"stop\"" in l]
print(stops[0]["kind"] + ": " + stops[0]["reason"][:150] if stops else "none")' "$1" 2>/dev/null)
  [[ $2 -lt 3 && $kind =~ ^(watchdog|overrun|force_sensor|driver_error): ]] || return 1
  echo "rig_lab_test: attempt $2 stopped by a guard of wall time (the machine stalled), again: $kind"
}

# --- SIGKILL mid-run: the log's lines are whole up to the kill
out="$tmp/killed"
for attempt in 1 2 3; do
  fake killed --force 0.1,-0.2,0.5
  rm -rf "$out"
  "$bin" rig "$scn" --out "$out" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" 2>"$tmp/killed.err" &
  pid=$!
  # killed once 40 frames are logged, however long they take (the run has 120; CTest's
  # timeout bounds a hang), not after a time
  frames_seen=0
  while alive $pid; do
    frames_seen=$(grep -c '"event": "frame"' "$out/lab_log.jsonl" 2>/dev/null); frames_seen=${frames_seen:-0}
    [[ $frames_seen -ge 40 ]] && break
    sleep 0.05
  done
  if alive $pid; then
    kill -KILL $pid; wait $pid; code=$?
    kill -TERM $srv; wait $srv
    break
  fi
  wait $pid; code=$?
  kill -TERM $srv; wait $srv
  stalled "$out/lab_log.jsonl" $attempt && continue
  echo "FAIL: SIGKILL: the run ended (exit $code) after $frames_seen frames, before the kill: $(tail -2 "$out/lab_log.jsonl")"
  fail=1
  break
done
[[ $code -eq 137 ]] || { echo "FAIL: SIGKILL: exit $code: $(tail -3 "$tmp/killed.err")"; fail=1; }
[[ $frames_seen -ge 40 ]] || { echo "FAIL: SIGKILL: only $frames_seen frames logged before the kill"; cat "$tmp/killed.err"; fail=1; }
/usr/bin/python3 - "$out" "$frames_seen" <<'PY' || { echo "FAIL: the log after SIGKILL"; fail=1; }
import json, math, os, sys
out, seen = sys.argv[1], int(sys.argv[2])
text = open(out + "/lab_log.jsonl").read()
assert text.endswith("\n"), "the last line is torn: " + text[-200:]
lines = [json.loads(l) for l in text.splitlines()]  # (each a whole JSON object)
start, frames = lines[0], lines[1:]
assert start["event"] == "start" and start["arm"] == "viper850-sim", start
assert start["force_unit"] == "N" and len(start["force_bias_n"]) == 3, start
assert max(abs(a - b) for a, b in zip(start["force_bias_n"], [0.1, -0.2, 0.5])) < 1e-3, start["force_bias_n"]
assert all(l["event"] == "frame" for l in frames), [l["event"] for l in frames if l["event"] != "frame"]
assert len(frames) >= seen, (len(frames), seen)
assert [f["frame"] for f in frames] == list(range(1, len(frames) + 1))
wall = [start["wall_s"]] + [f["wall_s"] for f in frames]
assert all(b >= a for a, b in zip(wall, wall[1:])), "wall time goes back"
for f in frames:
    assert len(f["q_rad"]) == 6 and all(math.isfinite(q) for q in f["q_rad"]), f
    assert len(f["tip_mm"]) == 3 and len(f["tip_rotation"]) == 9, f
    R = f["tip_rotation"]
    for i in range(3):
        for j in range(3):
            dot = sum(R[3 * i + k] * R[3 * j + k] for k in range(3))
            assert abs(dot - (i == j)) < 1e-9, ("the tip's rotation is not one", R)
    assert len(f["force_n"]) == 3 and len(f["torque_nm"]) == 3 and f["force_valid"], f
    assert all(abs(v) < 0.05 for v in f["force_n"]), ("tared on the sensor's constant reading", f["force_n"])
assert not os.path.exists(out + "/timeseries.csv"), "timeseries.csv is written at the end only"
print("rig_lab_test: SIGKILL after %d frames: %d whole lines kept (start, %d frames, no end); tip at frame %d: %s mm"
      % (seen, len(lines), len(frames), frames[-1]["frame"], ["%.2f" % v for v in frames[-1]["tip_mm"]]))
PY

# --- a force past the cutoff: the stop, the frames after it, the end
out="$tmp/stopped"
for attempt in 1 2 3; do
  fake lateral --force 0,0,0 --force-after 700:0,3,0
  rm -rf "$out"
  "$bin" rig "$scn" --out "$out" "${sim[@]}" --force "netft:127.0.0.1:$rdt" --force-http-port "$http" \
    --force-cutoff 2 --set /loop/force_limit_n=100 2>"$tmp/stopped.err"; code=$?
  kill -TERM $srv; wait $srv
  stalled "$out/lab_log.jsonl" $attempt && continue
  [[ $code -eq 0 ]] || { echo "FAIL: the stopped run: exit $code"; cat "$tmp/stopped.err"; fail=1; }
  break
done
/usr/bin/python3 - "$out" <<'PY' || { echo "FAIL: the log of a stopped run"; fail=1; }
import json, sys
out = sys.argv[1]
lines = [json.loads(l) for l in open(out + "/lab_log.jsonl")]
s = json.load(open(out + "/summary.json"))
r = s["rig"]
assert s["status"] == "safety_stop" and r["safety_stop"] == "force_cutoff", (s["status"], r["safety_stop"])
stops = [l for l in lines if l["event"] == "stop"]
frames = [l for l in lines if l["event"] == "frame"]
assert lines[0]["event"] == "start" and lines[-1]["event"] == "end", (lines[0]["event"], lines[-1]["event"])
assert stops and stops[0]["kind"] == "force_cutoff" and stops[0]["reason"] == r["safety_reason"], (stops, r["safety_reason"])
assert [l["first"] for l in stops] == [True] + [False] * (len(stops) - 1), stops  # (the run's stop marked first)
assert lines[-1]["status"] == "safety_stop" and lines[-1]["frames"] == s["frames"] == len(frames), (lines[-1], s["frames"], len(frames))
assert r["lab_log"]["lines"] == len(lines) and r["lab_log"]["failed_writes"] == 0, r["lab_log"]
# the stop is logged when it happens (from the sensor's thread): no frame before it is
# marked stopped, every one after it is (the loop may end before another frame)
at = lines.index(stops[0])
assert all(not l["stopped"] for l in lines[1:at] if l["event"] == "frame")
after = [l for l in lines[at:] if l["event"] == "frame"]
assert all(l["stopped"] for l in after), "frames after the stop"
assert any(abs(l["force_n"][1] - 3.0) < 1e-3 for l in lines if l["event"] == "frame") or not after, "the 3 N logged"
t = r["frame_timing"]
assert t["fps"] == 30 and abs(t["frames"] - r["frames_grabbed"]) <= 1 and t["early"] == 0 and t["late"] == 0, t
print("rig_lab_test: force cutoff: logged at line %d of %d (%s), %d frames after it; frame timing %s" %
      (at + 1, len(lines), stops[0]["reason"][:60], len(after), t))
PY

# --- the first sight: the camera's pose 15 mm off along its axis (a calibration error)
# puts the marker 15 mm from the model's feature and the table 13 mm from z = 0: refused
# before any command (exit 4); the run above saw both within their tolerances
out="$tmp/sight"
"$bin" rig "$scn" --out "$out" "${small[@]}" --set /loop/duration_s=1 \
  --set '/camera/calibration_error/translation_mm=[0, 0, 15]' 2>"$tmp/sight.err"; code=$?
[[ $code -eq 4 ]] && grep -q "refused: first sight: the marker seen at" "$tmp/sight.err" \
  || { echo "FAIL: the first sight: exit $code (expected 4)"; cat "$tmp/sight.err"; fail=1; }
/usr/bin/python3 - "$out" "$tmp/stopped" <<'PY' || { echo "FAIL: the first sight's records"; fail=1; }
import json, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
r = s["rig"]
assert s["status"] == "safety_stop" and r["safety_stop"] == "sight_check", (s["status"], r["safety_stop"])
assert s["reason"].startswith("refused: first sight: the marker seen at"), s["reason"]
assert "the table the camera sees is tilted" in s["reason"], s["reason"]
assert r["commands_sent"] == 0 and r["last_command_mm_per_s"] == [0, 0, 0], r
f = r["first_sight"]
assert f["feature_offset_mm"] > 10 and abs(f["table_offset_mm"]) > 5, f
stops = [json.loads(l) for l in open(sys.argv[1] + "/lab_log.jsonl") if '"stop"' in l]
assert stops and stops[0]["kind"] == "sight_check", stops
good = json.load(open(sys.argv[2] + "/summary.json"))["rig"]["first_sight"]
assert good["feature_offset_mm"] < 10 and abs(good["table_offset_mm"]) < 5 and good["table_tilt_deg"] < 3, good
print("rig_lab_test: first sight: refused at %.1f mm from the feature, the table at %.1f mm (the good run: %.2f mm, %.2f mm, %.2f deg)"
      % (f["feature_offset_mm"], f["table_offset_mm"], good["feature_offset_mm"], good["table_offset_mm"], good["table_tilt_deg"]))
PY

# --- the RealSense options, refused before any device (exit 2)
I='[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]'
echo "{\"format\": \"softservo-calibration\", \"version\": 1, \"X_bc\": [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]],
  \"X_b_table\": $I, \"X_e_tip\": $I}" > "$tmp/c.json"
rs=(--camera realsense --force netft:127.0.0.1:1 --calibration "$tmp/c.json")
expect() {  # WHAT TEXT ARGS...: `rig ARGS` exits 2 before writing anything, its stderr holds TEXT
  local what="$1" text="$2"; shift 2
  rm -rf "$tmp/o"
  "$bin" rig "$scn" --out "$tmp/o" "${small[@]}" "$@" 2>"$tmp/err" </dev/null; local code=$?
  if [[ $code -eq 2 && ! -e "$tmp/o/summary.json" ]] && grep -qF -- "$text" "$tmp/err"; then
    echo "rig_lab_test: $what: exit 2, $(grep -F -- "$text" "$tmp/err" | head -1 | cut -c1-160)"
  else
    echo "FAIL: $what: exit $code (expected 2 and '$text')"; cat "$tmp/err"; fail=1
  fi
}
expect "25 Hz on a D435" "a D435 streams depth and colour at 640x480 px at 6, 15, 30, 60 Hz, got 25 Hz" \
  "${rs[@]}" --set /frame_rate_hz=25
expect "90 Hz at 848x480" "/frame_rate_hz = 90: a D435 streams depth and colour at 848x480 px at 6, 15, 30, 60 Hz, got 90 Hz" \
  "${rs[@]}" --set /frame_rate_hz=90 --set /coarse/rate_hz=630 --set /camera/width_px=848
expect "an unknown preset" "--realsense-preset: expected one of custom, default, hand, high-accuracy" \
  "${rs[@]}" --realsense-preset shiny
expect "remove-ir-pattern on a D435" "librealsense applies remove-ir-pattern on a D415 or D460 only), got 'remove-ir-pattern'" \
  "${rs[@]}" --realsense-preset remove-ir-pattern
expect "a serial without --camera realsense" "--realsense-warmup: expected --camera realsense (the camera they set), got --camera virtual" \
  --realsense-serial 819612070593
expect "a warm-up with a session's frames" "expected --camera realsense (the camera they set), got --camera $tmp/session" \
  --camera "$tmp/session" --realsense-warmup 5

[[ $fail -eq 0 ]] && echo "rig_lab_test: OK"
exit $fail

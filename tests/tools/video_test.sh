#!/usr/bin/env bash
# `softservo run ... --video` (docs/outputs.md): a short camera run writes video.mp4 that
# reads back (cv::VideoCapture through tests/tools/video_probe) with one frame per loop
# frame, 1280 x 480 (colour | depth), the marker drawn green where the camera sees it;
# the same run writes the same bytes and --video does not change the results;
# a run stopped by SIGINT still leaves a complete, readable video; --video with oracle
# sensing is refused (exit 2, nothing written).
set -u
bin="$1"; src="$2"; probe="$3"
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
small=(--set /coarse/nodes=2059 --set /truth/nodes=2059 --cache "$tmp/cache" -q)

# oracle sensing: refused before anything is written
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/oracle" "${small[@]}" --video >"$tmp/err" 2>&1; code=$?
[[ $code -eq 2 ]] || fail "--video with oracle sensing: exit $code: $(cat "$tmp/err")"
grep -q -- "--video needs /sensing = camera" "$tmp/err" || fail "--video with oracle: message: $(cat "$tmp/err")"
[[ ! -e "$tmp/oracle" ]] || fail "--video with oracle: output folder was created"

# a 1.5 s camera run
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/cam" "${small[@]}" --set /sensing=camera \
  --set /loop/duration_s=1.5 --video || fail "camera run with --video failed"
[[ -s "$tmp/cam/video.mp4" ]] || fail "no video.mp4 (or empty)"
[[ -z "$(ls -A "$tmp/cam" | grep partial)" ]] || fail "temporary video left: $(ls -A "$tmp/cam")"
# where the camera sees the marker at rest (the feature point of S-N, (10, 0) mm on the
# top of the 100 x 70 x 60 mm half ellipsoid; the truth's sag moves it by ~1 px)
read -r u v < <(/usr/bin/python3 - <<'PY'
import math
def sub(a, b): return [a[i] - b[i] for i in range(3)]
def dot(a, b): return sum(a[i] * b[i] for i in range(3))
def cross(a, b): return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
def unit(a): n = math.sqrt(dot(a, a)); return [c / n for c in a]
eye, target, up = [0, -0.25, 0.45], [0, 0, 0.02], [0, 0, 1.0]
z = unit(sub(target, eye)); x = unit(cross(z, up)); y = cross(z, x)
p = sub([0.01, 0.0, 0.06 * math.sqrt(1 - 0.1 ** 2)], eye)
print(round(615 * dot(x, p) / dot(z, p) + 319.5), round(615 * dot(y, p) / dot(z, p) + 239.5))
PY
)
out="$("$probe" "$tmp/cam/video.mp4" "$u" "$v")" || fail "video does not read back: $out"
echo "video_test: $out (marker expected at ($u, $v))"
/usr/bin/python3 - "$tmp/cam" "$out" <<'PY' || exit 1
import json, re, sys
s = json.load(open(sys.argv[1] + "/summary.json"))
m = re.search(r"frames=(\d+) width=(\d+) height=(\d+)\npixel=(\d+) (\d+) (\d+)", sys.argv[2])
assert m, sys.argv[2]
frames, w, h, b, g, r = map(int, m.groups())
assert frames == s["frames"] == 45, (frames, s["frames"])
assert (w, h) == (1280, 480), (w, h)
assert g > 140 and g > r + 50 and g > b + 50, ("the marker's pixel should be green (BGR)", b, g, r)
v = s["video"]
assert v["frames"] == frames and v["file"] == "video.mp4" and v["bytes"] > 1000, v
assert s["profile_ms"]["video"] > 0, s["profile_ms"]
print("video_test: %s, %d bytes for %d frames, %.1f ms per frame to write" % (v["codec"], v["bytes"], frames,
      s["profile_ms"]["video"]))
PY

# the same run again: the same bytes (content from the simulation only, x264 deterministic),
# and the same time series as without --video
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/cam2" "${small[@]}" --set /sensing=camera \
  --set /loop/duration_s=1.5 --video || fail "second camera run failed"
cmp -s "$tmp/cam/video.mp4" "$tmp/cam2/video.mp4" || fail "the same run wrote a different video.mp4"
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/novideo" "${small[@]}" --set /sensing=camera \
  --set /loop/duration_s=1.5 || fail "camera run without --video failed"
cmp -s "$tmp/cam/timeseries.csv" "$tmp/novideo/timeseries.csv" || fail "--video changed the time series"
[[ ! -e "$tmp/novideo/video.mp4" ]] || fail "video.mp4 written without --video"
echo "video_test: same run, same video bytes; time series unchanged by --video"

# stopped by SIGINT mid-run: exit 130, and the video holds every frame the summary counts
"$bin" run "$src/scenarios/paper/S-N-pa.json" --out "$tmp/int" "${small[@]}" --set /sensing=camera \
  --set /loop/duration_s=30 --video & pid=$!
for _ in $(seq 600); do [[ -e "$tmp/int/.video.partial.mp4" ]] && break; sleep 0.1; done
[[ -e "$tmp/int/.video.partial.mp4" ]] || { kill "$pid"; fail "the interrupted run never opened its video"; }
sleep 1.5
kill -INT "$pid"; wait "$pid"; code=$?
[[ $code -eq 130 ]] || fail "SIGINT: exit $code"
out="$("$probe" "$tmp/int/video.mp4")" || fail "interrupted run's video does not read back: $out"
frames="$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["frames"])' "$tmp/int/summary.json")"
[[ "$out" == "frames=$frames width=1280 height=480" ]] || fail "interrupted run: video '$out', summary frames $frames"
[[ ! -e "$tmp/int/.video.partial.mp4" ]] || fail "interrupted run left its temporary video"
echo "video_test: interrupted after $frames frames, video complete"
echo "video_test: OK"

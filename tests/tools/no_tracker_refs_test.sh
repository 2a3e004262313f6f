#!/usr/bin/env bash
# Comments cite code or docs anchors (docs/...#anchor), never tracker numbers: fails on a
# tracker reference ("issue" and a number) in any source, script or CMake file.
# Usage: no_tracker_refs_test.sh REPO
set -euo pipefail
repo="$1"
cd "$repo"
pattern='\bissues? ?#?[0-9]'
hits="$(grep -rniE "$pattern" --include='*.cc' --include='*.h' --include='*.sh' --include='*.py' \
  --include='CMakeLists.txt' --include='*.cmake' core io scenario sim render rig tools tests bench CMakeLists.txt .ci 2>/dev/null || true)"
if [[ -n "$hits" ]]; then
  echo "FAIL: comments cite tracker numbers; cite the code or a docs anchor instead:" >&2
  echo "$hits" >&2
  exit 1
fi
# the check itself can fail: a file holding such a reference is found
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
printf '// see %s 12\n' issue > "$tmp/probe.cc"
grep -qiE "$pattern" "$tmp/probe.cc" || { echo "FAIL: the pattern misses a reference" >&2; exit 1; }
echo "ok: no tracker references in code, scripts or CMake files"

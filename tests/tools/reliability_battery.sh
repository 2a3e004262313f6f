#!/usr/bin/env bash
# The battery (docs/commands.md#exit): bad inputs and faults, each of which must end with its exit code
# (2 bad input, 3 I/O failure, 128 + signal when stopped), a message naming the file and
# key, and nothing half-written under a final name. Prints, per category and in all:
# tried / rejected cleanly / crashed / hung / junk written; fails unless every case was
# rejected cleanly.
#   reliability_battery.sh BIN SRC [CATEGORY...]   (syntax numbers ranges bases sizes paths
#                                                   disk cache signals; default: all)
set -u
bin="$1"; src="$2"; shift 2
cats=("$@"); [[ ${#cats[@]} -gt 0 ]] || cats=(syntax numbers ranges bases sizes paths disk cache signals)
tmp="$(mktemp -d)"; mounts=()
cleanup() { for m in "${mounts[@]}"; do umount "$m" 2>/dev/null; done; rm -rf "$tmp"; }
trap cleanup EXIT
export SOFTSERVO_CACHE="$tmp/cache"
tried=0; clean=0; crashed=0; hung=0; junk=0; failures=""
T="$tmp/in"; mkdir -p "$T"
cat > "$T/tiny.json" <<JSON
{"name": "tiny", "coarse": {"nodes": 600}, "truth": {"nodes": 1500},
 "task": {"initial_error_mm": [2, 1, 0], "feature_xy_mm": [10, 0], "manipulated_xy_mm": [40, 0]},
 "loop": {"duration_s": 0.3}}
JSON

# junk under final names: temporary files left, empty files, an unreadable summary
junk_in() {
  local d="$1"; [[ -e "$d" ]] || return 1
  find "$d" -name '.*.tmp*' | grep -q . && return 0
  find "$d" -type f -empty ! -name log.txt | grep -q . && return 0  # (a sweep's run log is a stream: empty on a full disk)
  if [[ -f "$d/summary.json" ]]; then /usr/bin/python3 -c "import json,sys; json.load(open(sys.argv[1]))" "$d/summary.json" 2>/dev/null || return 0; fi
  return 1
}

# case NAME EXPECTED_CODE PATTERN OUT -- COMMAND...: OUT is where the command writes
# (must not exist after an exit 2, must hold no junk after any exit).
case_() {
  local name="$1" want="$2" pattern="$3" out="$4"; shift 5
  tried=$((tried + 1))
  if [[ $1 == run ]]; then shift; set -- "$bin" run -q "$@"; fi
  timeout -s KILL 120 "$@" >"$tmp/out.txt" 2>"$tmp/err.txt"; local code=$?
  local why=""
  if [[ $code -eq 137 && $want -ne 137 ]]; then hung=$((hung + 1)); why="hung (killed after 120 s)"
  elif [[ $code -ge 128 && $code -ne $want ]]; then crashed=$((crashed + 1)); why="crashed (exit $code)"
  elif [[ $code -ne $want ]]; then why="exit $code, expected $want"
  elif [[ -n "$pattern" ]] && ! grep -qF -- "$pattern" "$tmp/err.txt"; then why="message lacks '$pattern'"
  fi
  if [[ -n "$out" ]] && { junk_in "$out" || { [[ $want -eq 2 && -e "$out" && ! -e "$out.keep" ]]; }; }; then
    junk=$((junk + 1)); why="${why:+$why; }junk in $out: $(ls -A "$out" 2>/dev/null | tr '\n' ' ')"
  fi
  if [[ -z "$why" ]]; then clean=$((clean + 1)); else failures+="  $cat/$name: $why: $(head -c 400 "$tmp/err.txt")"$'\n'; fi
}
# a final file that must not exist after a failed write (a truncated one would be junk)
absent() { if [[ -e "$1" ]]; then junk=$((junk + 1)); failures+="  $cat: $1 written though its write failed"$'\n'; fi; }
file() { printf '%s\n' "$2" > "$T/$1"; }
o() { echo "$tmp/o-$cat-$1"; }

syntax() {
  file broken.json '{"name": "x",'; case_ broken 2 "broken.json: invalid JSON" "$(o 1)" -- run "$T/broken.json" --out "$(o 1)"
  file comma.json '{"base": "tiny.json", "seed": 2,}'; case_ trailing_comma 2 "comma.json: invalid JSON" "$(o 2)" -- run "$T/comma.json" --out "$(o 2)"
  : > "$T/empty.json"; case_ empty 2 "empty.json: invalid JSON" "$(o 3)" -- run "$T/empty.json" --out "$(o 3)"
  file array.json '[1, 2]'; case_ top_array 2 "array.json: expected a JSON object" "$(o 4)" -- run "$T/array.json" --out "$(o 4)"
  head -c 3000 /dev/urandom > "$T/garbage.json"; case_ garbage 2 "garbage.json: invalid JSON" "$(o 5)" -- run "$T/garbage.json" --out "$(o 5)"
  file dup.json '{"base": "tiny.json", "seed": 1, "seed": 2}'; case_ duplicate_top 2 'dup.json: /seed: the key "seed" appears twice' "$(o 6)" -- run "$T/dup.json" --out "$(o 6)"
  file dup2.json '{"base": "tiny.json", "truth": {"nodes": 1500, "nodes": 1600}}'; case_ duplicate_nested 2 "dup2.json: /truth/nodes: the key" "$(o 7)" -- run "$T/dup2.json" --out "$(o 7)"
  /usr/bin/python3 -c "print('{\"base\": \"tiny.json\", \"description\": ' + '['*100000 + ']'*100000 + '}')" > "$T/deep.json"
  case_ nested_100000 2 "deep.json: /description/0/0" "$(o 8)" -- run "$T/deep.json" --out "$(o 8)"
  /usr/bin/python3 -c "print('{\"base\": \"tiny.json\", \"notes\": ' + '{\"a\":'*70 + '1' + '}'*70 + '}')" > "$T/deepobj.json"
  case_ nested_objects_70 2 "nested deeper than 64" "$(o 9)" -- run "$T/deepobj.json" --out "$(o 9)"
  file null.json '{"base": "tiny.json", "controller": {"gp": null}}'; case_ null_value 2 "null.json: /controller/gp: expected a value, got null" "$(o 10)" -- run "$T/null.json" --out "$(o 10)"
  case_ null_set 2 "--set /controller/gp=null: /controller/gp: expected a number [1/s], got null" "$(o 11)" -- run "$T/tiny.json" --out "$(o 11)" --set /controller/gp=null
  file section.json '{"base": "tiny.json", "truth": 5}'; case_ section_not_object 2 "section.json: /truth" "$(o 12)" -- run "$T/section.json" --out "$(o 12)"
  file unknown.json '{"base": "tiny.json", "contoller": {}}'; case_ unknown_key 2 "unknown.json: /contoller: unknown key" "$(o 13)" -- run "$T/unknown.json" --out "$(o 13)"
  case_ bad_set_syntax 2 "--set controller/gp=1: expected /json/pointer=value" "$(o 14)" -- run "$T/tiny.json" --out "$(o 14)" --set controller/gp=1
  file sweepdup.json '{"base": "tiny.json", "name": "a", "name": "b"}'; case_ sweep_duplicate 2 "sweepdup.json: /name: the key" "$(o 15)" -- "$bin" sweep "$T/sweepdup.json" --out "$(o 15)"
}

numbers() {
  file over.json '{"base": "tiny.json", "truth": {"density_kg_per_m3": 1e400}}'; case_ overflow 2 "over.json: /truth/density_kg_per_m3: the number 1e400 overflows" "$(o 1)" -- run "$T/over.json" --out "$(o 1)"
  file nover.json '{"base": "tiny.json", "loop": {"duration_s": -1e400}}'; case_ overflow_negative 2 "nover.json: /loop/duration_s: the number -1e400 overflows" "$(o 2)" -- run "$T/nover.json" --out "$(o 2)"
  file under.json '{"base": "tiny.json", "truth": {"density_kg_per_m3": 1e-400}}'; case_ underflow 2 "under.json: /truth/density_kg_per_m3: the number 1e-400 underflows" "$(o 3)" -- run "$T/under.json" --out "$(o 3)"
  file sub.json '{"base": "tiny.json", "controller": {"gi": 1e-310}}'; case_ subnormal 2 "sub.json: /controller/gi: the number 1e-310 underflows" "$(o 4)" -- run "$T/sub.json" --out "$(o 4)"
  case_ set_overflow 2 "--set /seed=1e400: /seed: the number 1e400 overflows" "$(o 5)" -- run "$T/tiny.json" --out "$(o 5)" --set /seed=1e400
  case_ set_underflow 2 "--set /controller/gp=1e-400: /controller/gp: the number 1e-400 underflows" "$(o 6)" -- run "$T/tiny.json" --out "$(o 6)" --set /controller/gp=1e-400
  case_ set_nan 2 "--set /loop/duration_s=NaN: /loop/duration_s: expected a number" "$(o 7)" -- run "$T/tiny.json" --out "$(o 7)" --set /loop/duration_s=NaN
  file bigint.json '{"base": "tiny.json", "coarse": {"nodes": 99999999999999999999999}}'; case_ huge_integer 2 "bigint.json: /coarse/nodes: expected an integer" "$(o 8)" -- run "$T/bigint.json" --out "$(o 8)"
  file dens0.json '{"base": "tiny.json", "truth": {"density_kg_per_m3": 0}}'; case_ density_zero 2 "dens0.json: /truth/density_kg_per_m3: expected a value in [1, 100000]" "$(o 9)" -- run "$T/dens0.json" --out "$(o 9)"
  file denst.json '{"base": "tiny.json", "truth": {"density_kg_per_m3": 1e-300}}'; case_ density_tiny 2 "denst.json: /truth/density_kg_per_m3: expected a value in [1, 100000]" "$(o 10)" -- run "$T/denst.json" --out "$(o 10)"
  file damp0.json '{"base": "tiny.json", "coarse": {"damping_ns_per_m": 0}}'; case_ damping_zero 2 "damp0.json: /coarse/damping_ns_per_m: expected a value in [1e-06" "$(o 11)" -- run "$T/damp0.json" --out "$(o 11)"
  file sweepover.json '{"base": "tiny.json", "axes": [{"name": "gp", "path": "/controller/gp", "values": [1e400]}]}'
  case_ sweep_overflow 2 "sweepover.json: /axes/0/values/0: the number 1e400 overflows" "$(o 12)" -- "$bin" sweep "$T/sweepover.json" --out "$(o 12)"
  file sweepok.json '{"base": "tiny.json", "axes": [{"name": "gp", "path": "/controller/gp", "values": [0.3]}]}'
  case_ sweep_set_underflow 2 "--set /controller/gp=1e-400: /controller/gp: the number 1e-400 underflows" "$(o 13)" -- "$bin" sweep "$T/sweepok.json" --out "$(o 13)" --set /controller/gp=1e-400
  case_ jobs_zero 2 "--jobs: Value 0 not in range 1 to 4096" "$(o 14)" -- "$bin" sweep "$T/sweepok.json" --out "$(o 14)" --jobs 0
  case_ threads_big 2 "--threads" "$(o 15)" -- run "$T/tiny.json" --out "$(o 15)" --threads 100000
  case_ mesh_nodes_zero 2 "--nodes is required" "" -- "$bin" mesh --nodes 0 --out "$tmp/m0.msh"
}

ranges() {
  file foff.json '{"base": "tiny.json", "task": {"feature_xy_mm": [150, 0]}}'; case_ feature_off_object 2 "foff.json: /task/feature_xy_mm: expected a point on the object's top" "$(o 1)" -- run "$T/foff.json" --out "$(o 1)"
  file moff.json '{"base": "tiny.json", "task": {"manipulated_xy_mm": [0, 90]}}'; case_ manipulated_off_object 2 "moff.json: /task/manipulated_xy_mm: expected a point on the object's top" "$(o 2)" -- run "$T/moff.json" --out "$(o 2)"
  file mfix.json '{"base": "tiny.json", "task": {"manipulated_xy_mm": [-90, 0]}, "object": {"fixed_below_x_mm": -85}}'; case_ manipulated_fixed 2 "mfix.json: /task/manipulated_xy_mm: expected a point outside the fixed region" "$(o 3)" -- run "$T/mfix.json" --out "$(o 3)"
  file ffix.json '{"base": "tiny.json", "object": {"fixed_below_x_mm": 20}}'; case_ feature_fixed 2 "(base of $T/ffix.json): /task/feature_xy_mm: expected a point outside the fixed region" "$(o 4)" -- run "$T/ffix.json" --out "$(o 4)"
  file below.json '{"base": "tiny.json", "task": {"initial_error_mm": [0, 0, 80]}}'; case_ desired_below_table 2 "below.json: /task/initial_error_mm: expected a desired point x_f - e(0) above the table" "$(o 5)" -- run "$T/below.json" --out "$(o 5)"
  file slab.json '{"base": "tiny.json", "object": {"shape": "slab"}, "task": {"feature_xy_mm": [120, 0]}}'; case_ slab_point_off 2 "slab.json: /task/feature_xy_mm: expected a point on the object's top" "$(o 7)" -- run "$T/slab.json" --out "$(o 7)"
  case_ mass_negative 2 "--set /coarse/node_mass_g=-1: /coarse/node_mass_g: expected a value in" "$(o 8)" -- run "$T/tiny.json" --out "$(o 8)" --set /coarse/node_mass_g=-1
}

bases() {
  mkdir -p "$T/adir"
  file bdir.json '{"base": "adir"}'; case_ base_directory 2 "adir (base of $T/bdir.json): is a directory" "$(o 1)" -- run "$T/bdir.json" --out "$(o 1)"
  file bmem.json '{"base": "/proc/self/mem"}'; case_ base_unreadable 2 "/proc/self/mem (base of $T/bmem.json): cannot read" "$(o 2)" -- run "$T/bmem.json" --out "$(o 2)"
  file bmiss.json '{"base": "nope.json"}'; case_ base_missing 2 "bmiss.json: /base: expected an existing file, got \"nope.json\"" "$(o 3)" -- run "$T/bmiss.json" --out "$(o 3)"
  file cyc1.json '{"base": "cyc2.json"}'; file cyc2.json '{"base": "cyc1.json"}'; case_ base_cycle 2 "is already in the chain" "$(o 4)" -- run "$T/cyc1.json" --out "$(o 4)"
  for i in $(seq 0 11); do file "ch$i.json" "{\"base\": \"ch$((i + 1)).json\"}"; done; cp "$T/tiny.json" "$T/ch12.json"
  case_ base_chain_long 2 "more than 8 \"base\" files" "$(o 5)" -- run "$T/ch0.json" --out "$(o 5)"
  file bnum.json '{"base": 5}'; case_ base_not_string 2 "bnum.json: /base: expected a file name (string)" "$(o 6)" -- run "$T/bnum.json" --out "$(o 6)"
  file bb.json '{"base": "tiny.json", "controller": {"gp": "abc"}}'; file child.json '{"base": "bb.json", "name": "child"}'
  case_ error_in_base 2 "$T/bb.json (base of $T/child.json): /controller/gp: expected a number" "$(o 7)" -- run "$T/child.json" --out "$(o 7)"
  file grand.json '{"base": "child.json"}'; case_ error_in_base_of_base 2 "$T/bb.json (base of $T/child.json, base of $T/grand.json): /controller/gp" "$(o 8)" -- run "$T/grand.json" --out "$(o 8)"
  file bsyn.json '{"seed": '; file csyn.json '{"base": "bsyn.json"}'; case_ syntax_in_base 2 "bsyn.json (base of $T/csyn.json): invalid JSON" "$(o 9)" -- run "$T/csyn.json" --out "$(o 9)"
  file bover.json '{"base": "tiny.json", "seed": 1e400}'; file cover.json '{"base": "bover.json"}'; case_ overflow_in_base 2 "bover.json (base of $T/cover.json): /seed: the number 1e400 overflows" "$(o 10)" -- run "$T/cover.json" --out "$(o 10)"
  file sbase.json '{"base": "adir"}'; case_ sweep_base_directory 2 "is a directory" "$(o 11)" -- "$bin" sweep "$T/sbase.json" --out "$(o 11)"
}

sizes() {
  /usr/bin/python3 -c "print('{\"base\": \"tiny.json\", \"notes\": \"' + 'x'*5000000 + '\"}')" > "$T/big.json"
  case_ file_5MB 2 "big.json: larger than 4 MiB" "$(o 1)" -- run "$T/big.json" --out "$(o 1)"
  case_ mesh_size_huge 2 "--size: expected 3 values in [5, 2000] mm" "" -- "$bin" mesh --nodes 500 --size 1e9,1e9,1e9 --out "$tmp/mh.msh"
  case_ mesh_size_tiny 2 "--size: expected 3 values in [5, 2000] mm" "" -- "$bin" mesh --nodes 500 --size 0.001,1,1 --out "$tmp/mt.msh"
  case_ mesh_size_negative 2 "--size: expected 3 values" "" -- "$bin" mesh --nodes 500 --size -5,10,10 --out "$tmp/mn.msh"
  case_ mesh_size_nan 2 "--size" "" -- "$bin" mesh --nodes 500 --size nan,10,10 --out "$tmp/mnan.msh"
  case_ mesh_nodes_huge 2 "target_nodes is" "" -- "$bin" mesh --nodes 99999999 --out "$tmp/mbig.msh"
  case_ scenario_size_huge 2 "/object/size_mm/0: expected a value in [5, 2000] mm" "$(o 2)" -- run "$T/tiny.json" --out "$(o 2)" --set '/object/size_mm=[1e9,1e9,1e9]'
  case_ scenario_nodes_huge 2 "/truth/nodes: expected an integer in" "$(o 3)" -- run "$T/tiny.json" --out "$(o 3)" --set /truth/nodes=999999999
}

paths() {
  mkdir -p "$T/adir"; head -c 3000 /dev/urandom > "$T/garbage.json"  # (each category stands alone)
  mkdir -p "$tmp/ro"; chmod 755 "$tmp/ro"; touch "$tmp/ro.keep"
  if [[ $(id -u) -eq 0 ]] && id nobody >/dev/null 2>&1; then
    chmod 755 "$tmp" "$T"; chmod 644 "$T/tiny.json"; mkdir -p "$SOFTSERVO_CACHE"; chmod 777 "$SOFTSERVO_CACHE"
    case_ out_not_writable 3 "cannot write into $tmp/ro: Permission denied" "$tmp/ro" -- setpriv --reuid=nobody --regid=nogroup --clear-groups "$bin" run "$T/tiny.json" -q --out "$tmp/ro"
  fi
  touch "$tmp/afile"; touch "$tmp/afile.keep"
  case_ out_is_file 3 "cannot create $tmp/afile" "" -- run "$T/tiny.json" --out "$tmp/afile"
  case_ out_under_file 3 "cannot create" "" -- run "$T/tiny.json" --out "$tmp/afile/sub"
  case_ scenario_directory 2 "" "$(o 1)" -- run "$T/adir" --out "$(o 1)"
  case_ scenario_unreadable 2 "/proc/self/mem: cannot read" "$(o 2)" -- run /proc/self/mem --out "$(o 2)"
  case_ scenario_missing 2 "nope.json" "$(o 3)" -- run "$T/nope.json" --out "$(o 3)"
  case_ mesh_bad_extension 2 "unsupported extension" "" -- "$bin" mesh --nodes 500 --out "$tmp/m.stl"
  case_ mesh_in_directory 2 "is not a regular file" "" -- "$bin" mesh --in "$T/adir" --out "$tmp/mi.msh"
  case_ mesh_in_garbage 2 "is not a Gmsh .msh file" "" -- "$bin" mesh --in "$T/garbage.json" --out "$tmp/mg.msh"
  mkdir -p "$tmp/done"; echo '{}' > "$tmp/done/summary.json"; touch "$tmp/done.keep"
  case_ out_holds_a_run 2 "already holds a run" "$tmp/done" -- run "$T/tiny.json" --out "$tmp/done"
  case_ cache_is_file 3 "mesh cache directory" "$(o 4)" -- run "$T/tiny.json" --out "$(o 4)" --cache "$tmp/afile"
}

small_tmpfs() { # DIR SIZE: a tmpfs of SIZE at DIR (root), else a note and return 1
  mkdir -p "$1"
  mount -t tmpfs -o "size=$2" tmpfs "$1" 2>/dev/null || { echo "  (cannot mount a tmpfs: $cat cases with a full disk skipped)"; return 1; }
  mounts+=("$1")
}

disk() {
  "$bin" run "$T/tiny.json" -q --out "$tmp/warm" >/dev/null 2>&1  # the cache, outside the small disks
  case_ fsize_config 3 "config.json: cannot write: File too large" "$(o 1)" -- bash -c 'ulimit -f 1; exec "$@"' _ "$bin" run "$T/tiny.json" -q --out "$(o 1)"
  case_ fsize_timeseries 3 "timeseries.csv: cannot write: File too large" "$(o 2)" -- bash -c 'ulimit -f 4; exec "$@"' _ "$bin" run "$T/tiny.json" -q --out "$(o 2)" --set /loop/duration_s=1
  case_ fsize_mesh 3 "m.msh: cannot write: File too large" "$tmp/fm" -- bash -c 'mkdir -p "$1"; ulimit -f 8; exec "$2" mesh --nodes 3000 --out "$1/m.msh"' _ "$tmp/fm" "$bin"
  absent "$tmp/fm/m.msh"
  small_tmpfs "$tmp/full1" 8k || return 0
  case_ full_timeseries 3 "$tmp/full1/r/timeseries.csv: cannot write: No space left on device" "$tmp/full1/r" -- run "$T/tiny.json" --out "$tmp/full1/r" --set /loop/duration_s=1
  small_tmpfs "$tmp/full2" 16k
  case_ full_mesh_msh 3 "$tmp/full2/m.msh: cannot write: No space left on device" "$tmp/full2" -- "$bin" mesh --nodes 3000 --out "$tmp/full2/m.msh"
  case_ full_mesh_vtu 3 "$tmp/full2/m.vtu: cannot write: No space left on device" "$tmp/full2" -- "$bin" mesh --nodes 3000 --out "$tmp/full2/m.vtu"
  case_ full_mesh_cache 3 "cannot write: No space left on device" "$tmp/full2" -- "$bin" mesh --nodes 3000 --cache "$tmp/full2/cache" --out "$tmp/m3.msh"
  absent "$tmp/full2/m.msh"; absent "$tmp/full2/m.vtu"; absent "$tmp/full2/cache/half-ellipsoid-100x70x60mm-3000.msh"
  case_ full_run_cache 3 "cannot write: No space left on device" "$tmp/full2" -- run "$T/tiny.json" --out "$tmp/o-run-cache" --cache "$tmp/full2/cache2" --set /truth/nodes=3000
  small_tmpfs "$tmp/full3" 24k
  cp "$T/tiny.json" "$T/sw-tiny.json"
  file sw.json '{"base": "sw-tiny.json", "axes": [{"name": "gp", "path": "/controller/gp", "values": [0.3, 0.4, 0.5, 0.6]}]}'
  case_ full_sweep 3 "No space left on device" "$tmp/full3/s" -- "$bin" sweep "$T/sw.json" --out "$tmp/full3/s" --jobs 1
}

cache() {
  local c="$tmp/cc"; "$bin" mesh --nodes 600 --cache "$c" --out "$tmp/c0.msh" >/dev/null 2>&1
  local e="$c/half-ellipsoid-100x70x60mm-600.msh"
  flip() { /usr/bin/python3 -c "import sys; p=sys.argv[1]; b=bytearray(open(p,'rb').read()); b[len(b)//2]^=0x10; open(p,'wb').write(b)" "$1"; }
  # every corruption is reported and the entry made again: the same mesh as before
  corrupt_case() { # NAME ACTION MESSAGE
    cp "$e" "$tmp/good.msh"; eval "$2"
    case_ "$1" 0 "$3" "$c" -- "$bin" mesh --nodes 600 --cache "$c" --out "$tmp/c1.msh"
    if ! cmp -s "$e" "$tmp/good.msh"; then junk=$((junk + 1)); failures+="  cache/$1: the entry made again differs"$'\n'; fi
  }
  corrupt_case flipped_bit 'flip "$e"' "its content does not match its checksum"
  corrupt_case moved_node '"$bin" mesh --in "$e" --out "$tmp/ascii.msh" >/dev/null && /usr/bin/python3 -c "
import sys; p=sys.argv[1]; t=open(p).read().split(\"\\n\"); i=t.index(\"\$Nodes\")+3
while len(t[i].split())!=3: i+=1
x=t[i].split(); x[0]=repr(float(x[0])+0.002); t[i]=\" \".join(x); open(sys.argv[2],\"w\").write(\"\\n\".join(t))" "$tmp/ascii.msh" "$e"' "its content does not match its checksum"
  corrupt_case truncated 'truncate -s 2000 "$e"' "its content does not match its checksum"
  corrupt_case empty ': > "$e"' "its content does not match its checksum"
  corrupt_case no_checksum 'rm -f "$e.sha256"' "it has no checksum"
  corrupt_case bad_checksum 'echo zz > "$e.sha256"' "its content does not match its checksum"
}

# SIGNAL at the first log line matching PATTERN: exit 128 + signal, summary.json saying so
signal_case() { # NAME SIGNAL PATTERN
  local out; out="$(o "$1")"; rm -rf "$tmp/sigcache"
  tried=$((tried + 1))
  SOFTSERVO_CACHE="$tmp/sigcache" "$bin" run "$T/tiny.json" --out "$out" --set /truth/nodes=4000 --set /loop/duration_s=20 >/dev/null 2>"$tmp/sig.log" &
  local p=$! i
  for i in $(seq 600); do grep -q "$3" "$tmp/sig.log" && break; sleep 0.1; done
  sleep 0.3; kill -"$2" $p; local t0=$SECONDS; wait $p; local code=$? why=""
  local want=$((128 + $(kill -l "$2")))
  if [[ $((SECONDS - t0)) -gt 30 ]]; then hung=$((hung + 1)); why="took $((SECONDS - t0)) s to stop"; fi
  [[ $code -eq $want ]] || why+="exit $code, expected $want; "
  grep -q "\"reason\": \"interrupted by SIG$2" "$out/summary.json" 2>/dev/null || why+="no summary saying interrupted; "
  if junk_in "$out" || find "$tmp/sigcache" -name '.*.tmp*' 2>/dev/null | grep -q .; then junk=$((junk + 1)); why+="junk; "; fi
  if [[ -z "$why" ]]; then clean=$((clean + 1)); else failures+="  signals/$1: $why $(tail -2 "$tmp/sig.log")"$'\n'; fi
}

signals() {
  signal_case int_meshing INT "meshing truth"
  signal_case term_meshing TERM "meshing coarse"
  signal_case int_settling INT "settling"
  signal_case term_settling TERM "settling"
  signal_case term_loop TERM "running"
  # --overwrite, then SIGKILL during setup: the folder no longer counts as a finished run
  local out; out="$(o overwrite)"
  "$bin" run "$T/tiny.json" -q --out "$out" >/dev/null 2>&1
  tried=$((tried + 1)); rm -rf "$tmp/sigcache"
  SOFTSERVO_CACHE="$tmp/sigcache" "$bin" run "$T/tiny.json" --out "$out" --overwrite --set /truth/nodes=4000 >/dev/null 2>"$tmp/sig.log" &
  local p=$! i
  for i in $(seq 600); do grep -q "meshing" "$tmp/sig.log" && break; sleep 0.1; done
  kill -KILL $p; wait $p 2>/dev/null
  if [[ -e "$out/summary.json" ]]; then junk=$((junk + 1)); failures+="  signals/overwrite_kill: the old summary.json is still there"$'\n'; else clean=$((clean + 1)); fi
}

for cat in "${cats[@]}"; do
  before=("$tried" "$clean" "$crashed" "$hung" "$junk")
  "$cat"
  printf '%-8s tried %3d  rejected cleanly %3d  crashed %d  hung %d  junk written %d\n' "$cat" $((tried - before[0])) \
    $((clean - before[1])) $((crashed - before[2])) $((hung - before[3])) $((junk - before[4]))
done
printf 'all      tried %3d  rejected cleanly %3d  crashed %d  hung %d  junk written %d\n' $tried $clean $crashed $hung $junk
[[ -z "$failures" ]] || { printf 'FAILED:\n%s' "$failures"; exit 1; }

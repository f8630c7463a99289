#!/usr/bin/env bash
# The hand servo's work per cycle in a deterministic unit: instructions per
# call of the servo step (read inputs -> primitives -> safety -> desired
# angles), counted by valgrind's callgrind while the servo-loop benchmark
# (hand_ctl/benches/loop_rate.rs: fingertip trajectories on all four
# fingers, IK every cycle) runs. Unlike wall or CPU time, the count does not
# depend on what else the machine (or its hypervisor) is doing, so a change
# of the loop's cost shows as a change of this number.
#
#   scripts/callgrind_servo.sh [SECONDS]      (default 2 s per rate)
#
# Needs valgrind (apt-get install valgrind). Prints the totals and the
# instructions per servo cycle; the callgrind profile is kept for
# callgrind_annotate (its path is printed).
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-2}"
fn="${CALLGRIND_FN:-hand_ctl::servo::step::<impl hand_ctl::servo::Servo>::step}"

if ! command -v valgrind >/dev/null 2>&1; then
  echo "callgrind_servo: valgrind is not installed (apt-get install valgrind)" >&2
  exit 1
fi

bench=$(cargo bench -p hand_ctl --bench loop_rate --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("target", {}).get("name") == "loop_rate" and m.get("executable"):
        print(m["executable"])')
if [ -z "$bench" ]; then
  echo "callgrind_servo: could not build the loop_rate benchmark (cargo bench -p hand_ctl --bench loop_rate --no-run)" >&2
  exit 1
fi

out="${CALLGRIND_OUT:-$(mktemp -d)/callgrind.servo.out}"
echo "running $bench under callgrind (${secs} s per rate; collecting inside $fn)" >&2
valgrind --tool=callgrind --callgrind-out-file="$out" \
  --toggle-collect="$fn" --dump-instr=no \
  "$bench" --seconds "$secs" --no-cpu-time >"$out.bench.log" 2>"$out.valgrind.log" || {
  echo "callgrind_servo: valgrind failed; see $out.valgrind.log" >&2
  exit 1
}

python3 - "$out" "$fn" <<'PY'
import re, sys
path, fn = sys.argv[1], sys.argv[2]
names, total, calls, target = {}, None, 0, None
events = ["Ir"]
for line in open(path, errors="replace"):
    line = line.rstrip("\n")
    if line.startswith("events:"):
        events = line.split()[1:]
    elif line.startswith("totals:") or line.startswith("summary:"):
        total = int(line.split()[1])
    m = re.match(r"c?fn=\((\d+)\)(?: (.*))?", line)
    if m:
        ident, name = m.group(1), m.group(2)
        if name is not None:
            names[ident] = name
        if line.startswith("cfn="):
            target = names.get(ident)
        continue
    if line.startswith("calls=") and target is not None:
        if target == fn or target.startswith(fn + "::") or target.startswith(fn + "<"):
            calls += int(line.split("=")[1].split()[0])
        target = None
if total is None or calls == 0:
    sys.exit(f"callgrind_servo: no call of {fn} in {path} (inlined? set CALLGRIND_FN to the function that runs one cycle)")
print(f"servo cycles (calls of {fn}): {calls}")
print(f"instructions in them: {total}")
print(f"instructions per servo cycle: {total / calls:.0f}")
print(f"profile: {path} (callgrind_annotate {path})")
PY

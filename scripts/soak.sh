#!/usr/bin/env bash
# Soak run of the emulated set: `dexctl up` with the web front end
# (--web), a [teleop] table and a 60 Hz TUIO tracker (a finger circling on
# the surface, lifted and put down again every 10 s), for MINUTES minutes.
# Every INTERVAL seconds it samples the resident memory (VmRSS) of each
# process of the set, prints a table, and at the end the growth per
# process: last minus first sample (taken after a minute of warm-up) and
# the least-squares slope in kB per minute. Stops the set and removes its
# files on exit, also on Ctrl-C.
#
#   scripts/soak.sh MINUTES [INTERVAL_S]      (binaries: target/debug, or $DEX_BIN)
#
# Not a test: it takes as long as it is asked to. The README's figures
# come from `scripts/soak.sh 30`.
set -euo pipefail

minutes=${1:?usage: scripts/soak.sh MINUTES [INTERVAL_S]}
interval=${2:-10}
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${DEX_BIN:-$root/target/debug}
warmup_s=${DEX_SOAK_WARMUP_S:-60}
for b in dexctl hw_emu hand_ctl tactile_ctl arm_bridge; do
  [ -x "$bin/$b" ] || { echo "soak: $bin/$b not built (cargo build --workspace --bins)" >&2; exit 2; }
done

prefix="soak$$"
work=$(mktemp -d)
port() { python3 -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_'"$1"'); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
tuio_port=$(port DGRAM)
web_port=$(port STREAM)
up_pid=""
tracker_pid=""

cleanup() {
  set +e
  [ -n "$tracker_pid" ] && kill "$tracker_pid" 2>/dev/null && wait "$tracker_pid" 2>/dev/null
  if [ -n "$up_pid" ] && kill -0 "$up_pid" 2>/dev/null; then
    kill -INT "$up_pid"
    for _ in $(seq 100); do kill -0 "$up_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$up_pid" 2>/dev/null
    wait "$up_pid" 2>/dev/null
  fi
  DEX_PREFIX="$prefix" "$bin/dexctl" clean >/dev/null 2>&1
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

cat >"$work/set.toml" <<EOF
[hw_emu]
world = "$root/models/worlds/default.toml"
model = "$root/models/dexhand_puma560.urdf"
val2_dir = "$root/models/val2"
[hand_ctl]
model = "$root/models/dexhand_puma560.urdf"
poses = "$root/models/poses.toml"
[teleop]
tuio = "127.0.0.1:$tuio_port"
EOF

DEX_PREFIX="$prefix" "$bin/dexctl" up --config "$work/set.toml" --web "127.0.0.1:$web_port" \
  >"$work/up.out" 2>"$work/up.err" &
up_pid=$!

# Wait until the set (with teleop and web) is up: its pids file lists them.
pids_file="/tmp/dex-$prefix/pids"
for _ in $(seq 600); do
  if grep -q '^web ' "$pids_file" 2>/dev/null && grep -q 'watching' "$work/up.out" 2>/dev/null; then break; fi
  kill -0 "$up_pid" 2>/dev/null || { echo "soak: dexctl up ended:" >&2; tail -20 "$work/up.err" >&2; exit 1; }
  sleep 0.1
done
grep -q 'watching' "$work/up.out" || { echo "soak: the set did not come up" >&2; tail -20 "$work/up.err" >&2; exit 1; }

# The tracker: TUIO 1.1 /tuio/2Dcur bundles at 60 Hz.
python3 - "$tuio_port" >/dev/null 2>"$work/tracker.err" <<'EOF' &
import math, socket, struct, sys, time
port = int(sys.argv[1])
def s(x):
    b = x.encode() + b"\0"
    return b + b"\0" * ((4 - len(b) % 4) % 4)
def msg(*args):
    tags, data = ",", b""
    for a in args[1:]:
        if isinstance(a, str): tags += "s"; data += s(a)
        elif isinstance(a, int): tags += "i"; data += struct.pack(">i", a)
        else: tags += "f"; data += struct.pack(">f", a)
    return s(args[0]) + s(tags) + data
def bundle(*msgs):
    out = s("#bundle") + struct.pack(">Q", 1)
    for m in msgs: out += struct.pack(">i", len(m)) + m
    return out
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
period, fseq, sid, t0 = 1 / 60, 0, 1, time.monotonic()
next_t = t0
while True:
    t = time.monotonic() - t0
    fseq += 1
    down = (t % 10) < 8  # lifted for 2 s of every 10: a new session each time
    if not down and (t % 10) < 8 + period:
        sid += 1
    src = msg("/tuio/2Dcur", "source", "soak@tracker")
    if down:
        a = 2 * math.pi * t / 5
        x, y = 0.5 + 0.15 * math.cos(a), 0.5 + 0.15 * math.sin(a)
        body = [msg("/tuio/2Dcur", "alive", sid), msg("/tuio/2Dcur", "set", sid, x, y, 0.0, 0.0, 0.0)]
    else:
        body = [msg("/tuio/2Dcur", "alive")]
    try:
        sock.sendto(bundle(src, *body, msg("/tuio/2Dcur", "fseq", fseq)), ("127.0.0.1", port))
    except OSError:
        pass
    next_t += period
    time.sleep(max(0.0, next_t - time.monotonic()))
EOF
tracker_pid=$!

names=$(awk '{print $1}' "$pids_file")
rss_of() { awk '/^VmRSS:/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }
pid_of() { awk -v n="$1" '$1 == n {print $2}' "$pids_file"; }

echo "soak: $minutes min, a sample every $interval s after $warmup_s s of warm-up; VmRSS in kB (prefix $prefix, binaries $bin)"
sleep "$warmup_s"
samples="$work/samples"
{ printf '%8s' "t_s"; for n in $names; do printf ' %12s' "$n"; done; echo; } | tee "$work/header"
start=$(date +%s)
end=$((start + minutes * 60))
while :; do
  now=$(date +%s)
  kill -0 "$up_pid" 2>/dev/null || { echo "soak: dexctl up ended early:" >&2; tail -20 "$work/up.err" >&2; exit 1; }
  line=$(printf '%8d' $((now - start)))
  for n in $names; do line+=$(printf ' %12s' "$(rss_of "$(pid_of "$n")")"); done
  echo "$line" | tee -a "$samples"
  [ "$now" -ge "$end" ] && break
  sleep "$interval"
done

echo
echo "growth per process over $minutes min (kB; slope by least squares):"
printf '%-12s %10s %10s %10s %10s %12s\n' process first last max growth "kB/min"
i=2
for n in $names; do
  awk -v c="$i" -v n="$n" '
    { t = $1 / 60; v = $c; if (NR == 1) first = v; last = v; if (v > max) max = v
      k++; st += t; sv += v; stt += t * t; stv += t * v }
    END { d = k * stt - st * st; slope = d > 0 ? (k * stv - st * sv) / d : 0
          printf "%-12s %10d %10d %10d %10d %12.1f\n", n, first, last, max, last - first, slope }' "$samples"
  i=$((i + 1))
done
restarts=$(grep -c 'restarting in' "$work/up.err" || true)
echo "restarts during the run: $restarts"

#!/usr/bin/env bash
# Round trip of the C API bridges against omm-controller, beside omm-plant's
# and the raw iceoryx2 ping-pong's, measured in one run on this machine:
#
#   pingpong    omm-pingpong --period-us 1000   (raw IPC floor, 1 kHz pings)
#   plant-rt    omm-plant      realtime  + omm-controller realtime
#   plant-paced omm-plant      paced     + omm-controller paced
#   c-rt        omm-c-bridge   realtime  + omm-controller realtime (runtime API)
#   c-paced     omm-c-bridge   paced     + omm-controller paced    (runtime API)
#   cpp-paced   omm-cpp-bridge paced     + omm-controller paced    (port API)
#
# Round trip = state published -> its first command received, the same
# definition everywhere (plant/summary.json, pingpong/summary.json).
# Realtime includes the phase between the two 1 kHz clocks (up to a period);
# paced and the ping-pong wake on the state event.
#
#   bench/c-bridge-rtt.sh [SECONDS] [OUT_DIR]     (defaults: 10, out/c-bridge-rtt)
#
# Needs: cargo build --release --workspace && make -C examples/c-bridge.
# Controller: --cpu 1 --priority 80; plant / bridge: --cpu 0 --priority 70
# (best effort: without root they run SCHED_OTHER and say so on stderr).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
SECS=${1:-10}
OUT=${2:-out/c-bridge-rtt}
BIN=target/release
EX=examples/c-bridge
mkdir -p "$OUT"
export OMM_IOX_PREFIX="omm_rtt_$$_"

pct() { # summary.json -> "p50 p90 p99 p99.9 max n" in us
  python3 -c 'import json,sys
r=json.load(open(sys.argv[1]))["latency_ns"]["round_trip"]
print(" ".join("%9.1f" % (r[k]/1e3) for k in ("p50","p90","p99","p999","max")), "%8d" % r["count"])' "$1"
}

pair() { # name controller-mode bridge-cmd...
  local name=$1 cmode=$2; shift 2
  local d="$OUT/$name"; rm -rf "$d"; mkdir -p "$d"
  "$BIN/omm-controller" --robot "rtt-$name" --mode "$cmode" --out "$d" --cpu 1 --priority 80 \
    >"$d/controller.log" 2>&1 &
  local c=$!
  "$@" --robot "rtt-$name" --duration "$SECS" --out "$d" >"$d/bridge.log" 2>&1 || {
    echo "$name: the bridge failed:"; cat "$d/bridge.log"; kill -TERM $c; wait $c || true; return 0; }
  kill -TERM $c; wait $c || true
  printf '%-11s %s\n' "$name" "$(pct "$d/plant/summary.json")"
}

echo "round trip [us]    p50       p90       p99     p99.9       max        n   ($SECS s each)"
"$BIN/omm-pingpong" --period-us 1000 --duration "$SECS" --out "$OUT/pingpong" --robot rtt-pp \
  >"$OUT/pingpong.log" 2>&1
printf '%-11s %s\n' pingpong "$(pct "$OUT/pingpong/pingpong/summary.json")"
pair plant-rt realtime "$BIN/omm-plant" --mode realtime --cpu 0 --priority 70
pair plant-paced paced "$BIN/omm-plant" --mode paced --cpu 0 --priority 70
pair c-rt realtime "$EX/omm-c-bridge" --mode realtime --cpu 0 --priority 70
pair c-paced paced "$EX/omm-c-bridge" --mode paced --cpu 0 --priority 70
pair cpp-paced paced "$EX/omm-cpp-bridge" --mode paced

#!/usr/bin/env bash
# Paced round trip with and without the ROS 2 bridge, in interleaved runs
# (docs/ros2.md, "What it costs the loop"). Each run: omm-plant and
# omm-controller in paced mode (their default real-time settings) for 12 s;
# in the "on" runs `omm ros2` (read-only) attaches 0.5 s in and stays to the
# end. Prints the plant's round trip (state published → its command
# received) of each run from DIR/plant/summary.json.
#
# Usage: examples/ros2/latency-check.sh [PAIRS] [OUT_DIR]   (default 3, /tmp/omm-ros2-latency)
# Needs: cargo build --release; bash .ci/ros2-venv.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
pairs="${1:-3}"
out="${2:-/tmp/omm-ros2-latency}"
bin=target/release
py=target/ros2-venv/bin/python
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
for k in $(seq "$pairs"); do
  for mode in off on; do
    d="$out/$k-$mode"
    rm -rf "$d"; mkdir -p "$d"
    export OMM_IOX_PREFIX="omm_lat_${k}_${mode}_"
    "$bin/omm-plant" --robot lat --mode paced --out "$d" >"$d/plant.log" 2>&1 & pp=$!
    "$bin/omm-controller" --robot lat --mode paced --out "$d" --duration 12 >"$d/controller.log" 2>&1 & cp=$!
    bp=
    if [ "$mode" = on ]; then
      sleep 0.5
      "$bin/omm" ros2 --robot lat --python "$py" >"$d/bridge.log" 2>&1 & bp=$!
    fi
    wait "$cp"
    if [ -n "$bp" ]; then kill -TERM "$bp"; wait "$bp" || true; fi
    kill -TERM "$pp"; wait "$pp" || true
    python3 - "$d" "$k" "$mode" <<'PY'
import json, sys
d, k, mode = sys.argv[1:]
r = json.load(open(f"{d}/plant/summary.json"))["latency_ns"]["round_trip"]
print(f"pair {k} bridge {mode:3}: round trip p50 {r['p50']/1e3:6.1f} p90 {r['p90']/1e3:6.1f} "
      f"p99 {r['p99']/1e3:6.1f} µs ({r['count']} states)")
PY
  done
done

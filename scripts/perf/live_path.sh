#!/usr/bin/env bash
# Issue 32.3's live path from outside the service (docs/latency.md, "From the datagram's send
# to the TRANSFORM's receipt"): the emulated lab with its send log, `navtwin live` for
# 110 s (11 000 frames at 100 Hz), and the live_probe example as the Slicer peer; then the
# pairing of the two logs on CLOCK_MONOTONIC. Uses the release build in target/ (builds
# the probe if needed) and the configuration's own ports (1510/1511, 7000/7001, 18944).
#
# Usage: scripts/perf/live_path.sh [OUT_DIR]   (default target/live-path; the logs stay there)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-target/live-path}
mkdir -p "$out"
cargo build --release --quiet -p navtwin -p navtwin-devices --example live_probe
bin=target/release
echo "load before: $(uptime)" | tee "$out/load.txt"
"$bin/navtwin" emulate lab config/lab-in-a-box.toml --send-log "$out/sends.log" --duration 125 \
  2>"$out/emulate.err" &
emulator=$!
sleep 2
"$bin/navtwin" live config/lab-in-a-box.toml --duration 110 >"$out/live.out" 2>"$out/live.err" &
service=$!
"$bin/examples/live_probe" record --connect 127.0.0.1:18944 --out "$out/receipts.log"
wait "$service"
wait "$emulator"
echo "load after: $(uptime)" | tee -a "$out/load.txt"
grep -h "µs" "$out/live.out" "$out/live.err" || true
"$bin/examples/live_probe" pair "$out/sends.log" "$out/receipts.log" | tee "$out/pairing.txt"

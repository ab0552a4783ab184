#!/usr/bin/env bash
# Issue 32.3's live path from outside the service (docs/latency.md, "From the datagram's send
# to the TRANSFORM's receipt"): the emulated lab with its send log, `navtwin live` for
# 110 s (11 000 frames at 100 Hz), and the live_probe example as the Slicer peer; then the
# pairing of the logs on CLOCK_MONOTONIC. Uses the release build in target/ (builds what is
# missing) and the configuration's own ports (1510/1511, 7000/7001, 18944).
#
# With TARGETS_EVERY=S the probe also sends a Target every S seconds and KukaVarProxy logs
# each motion command's COM_ACTION as it arrives: the command path too.
#
# CONFIG=FILE runs `navtwin live` on another configuration of the same lab (e.g. a copy
# with `[tracker] poll_window_us = 0`, no polling); the emulators keep config/lab-in-a-box.toml.
#
# Usage: [TARGETS_EVERY=2.4] [CONFIG=FILE] scripts/perf/live_path.sh [OUT_DIR]   (default target/live-path)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-target/live-path}
mkdir -p "$out"
cargo build --release --quiet -p navtwin -p navtwin-devices --example live_probe
bin=target/release
emulate=(--duration 125)
probe=(--connect 127.0.0.1:18944 --out "$out/receipts.log")
commands=()
if [[ -n "${TARGETS_EVERY:-}" ]]; then
  emulate+=(--command-log "$out/commands.log")
  probe+=(--targets-every "$TARGETS_EVERY")
  commands=("$out/commands.log")
fi
echo "load before: $(uptime)" | tee "$out/load.txt"
"$bin/navtwin" emulate lab config/lab-in-a-box.toml --send-log "$out/sends.log" "${emulate[@]}" \
  2>"$out/emulate.err" &
emulator=$!
sleep 2
# The probe waits for the service's OpenIGTLink server itself.
"$bin/examples/live_probe" record "${probe[@]}" >"$out/probe.out" &
probe_pid=$!
sleep 0.5
# Its CPU time too: what polling the data socket (`poll_window_us`) costs.
/usr/bin/time -f "navtwin live CPU: user %U s, system %S s over %e s" -o "$out/live.time" \
  "$bin/navtwin" live "${CONFIG:-config/lab-in-a-box.toml}" --duration 110 >"$out/live.out" 2>"$out/live.err"
wait "$probe_pid"
wait "$emulator"
echo "load after: $(uptime)" | tee -a "$out/load.txt"
cat "$out/probe.out"
grep -h "µs" "$out/live.out" "$out/live.err" || true
cat "$out/live.time"
"$bin/examples/live_probe" pair "$out/sends.log" "$out/receipts.log" "${commands[@]}" \
  | tee "$out/pairing.txt"
